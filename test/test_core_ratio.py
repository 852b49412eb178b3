"""scripts/core_ratio.py (the core ratio of docs/benchmarks.md) on a few steps."""

import importlib.util
from pathlib import Path
import re

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / 'scripts' / 'core_ratio.py'


@pytest.mark.parametrize('mode', [[], ['--interleave']], ids=['runs', 'interleaved'])
def test_the_core_ratio_script_prints_both_steps_and_their_ratio(capsys, mode) -> None:
    spec = importlib.util.spec_from_file_location('core_ratio', SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    line = module.main(['before', '--plain-steps', '4', '--obstacle-steps', '6', '--repeats',
                        '2', *mode])
    found = re.fullmatch(r'before: plain ([\d.]+) ms  obstacles ([\d.]+) ms  ratio ([\d.]+)', line)
    assert found and all(float(value) > 0.0 for value in found.groups())
    assert capsys.readouterr().out == line + '\n'
