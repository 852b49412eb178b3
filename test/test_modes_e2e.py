"""End to end, through real nodes: unknown friction, learned by the NN (P2) but not by case 1."""

from pathlib import Path

import pytest
from rosbags.rosbag2 import Reader

from run_support import Isolated, isolated_environment, summary

pytestmark = pytest.mark.ros
NN_SEPARATION_BOUND = 0.05  # [m] after the 2 s learning transient (docs/theory.md)
NN_BEARING_BOUND = 2.0  # [deg]


@pytest.fixture
def iso(tmp_path: Path):
    yield from isolated_environment(tmp_path)


def run(iso: Isolated, config: str) -> tuple[dict, Path]:
    run_dir = iso.tmp / config.removesuffix('.yaml')
    result = iso.formation('run', str(iso.scenario(config)), '--composed', '--quiet',
                           '--run-dir', str(run_dir), timeout=600)
    assert result.returncode == 0, result.stderr
    return summary(run_dir)['metrics']['followers'], run_dir / 'bag'


def test_nn_holds_the_wedge_with_unknown_friction_and_case_1_does_not(iso: Isolated) -> None:
    nn, nn_bag = run(iso, 'wedge_nn.yaml')
    for name, errors in nn.items():
        assert errors['separation_m']['max'] < NN_SEPARATION_BOUND, (name, errors)
        assert errors['bearing_deg']['max'] < NN_BEARING_BOUND, (name, errors)
    case1, _ = run(iso, 'wedge_case1.yaml')
    worst = max(errors['separation_m']['max'] for errors in case1.values())
    assert worst > 10 * NN_SEPARATION_BOUND, case1
    with Reader(nn_bag) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
    steps = counts['/robot1/odom']
    assert all(counts[f'/robot{k}/formation/nn_weights'] == steps for k in range(1, 6))
