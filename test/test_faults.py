"""The fault table's script runs, and docs/faults.md is its output for every fault it knows."""

from pathlib import Path
import subprocess
import sys

import pytest

from formation_ros.orchestrator.faults import document, FAULTS
from run_support import DomainLease, REPO

pytestmark = pytest.mark.ros


def rows(table: str) -> dict[str, list[str]]:
    """Fault name -> the other cells of its row."""
    cells = [line.strip('|').split(' | ') for line in table.splitlines()
             if line.startswith('| ') and not line.startswith('| fault ')]
    return {row[0].strip(): [cell.strip() for cell in row[1:]] for row in cells}


def test_the_script_measures_each_fault(tmp_path: Path) -> None:
    lease = DomainLease()
    try:
        done = subprocess.run(
            [sys.executable, '-m', 'formation_ros.orchestrator.faults', '--domain-id',
             str(lease.domain_id), '--out', str(tmp_path / 'faults.md'), '--only',
             'Ctrl-C mid-run', 'plant SIGKILLed mid-run'],
            capture_output=True, text=True, timeout=300, cwd=tmp_path)
    finally:
        lease.release()
    assert done.returncode == 0, done.stderr
    found = rows(done.stdout)
    assert list(found) == ['Ctrl-C mid-run', 'plant SIGKILLed mid-run']
    interrupted, killed = found['Ctrl-C mid-run'], found['plant SIGKILLed mid-run']
    assert interrupted[2] == '130' and 'stopped by SIGINT' in interrupted[1]
    assert killed[2] == '1' and '/robot2/plant exited' in killed[1]
    for row in (interrupted, killed):
        assert 'messages' in row[5] and row[6] == 'nothing'
    assert rows((tmp_path / 'faults.md').read_text()) == found


def test_docs_faults_holds_a_row_for_every_fault_under_the_scripts_own_words() -> None:
    text = (REPO / 'docs' / 'faults.md').read_text()
    assert list(rows(text)) == [fault.name for fault in FAULTS]
    assert text.split('\n\n')[:2] == document('').split('\n\n')[:2]  # title, what it counts
