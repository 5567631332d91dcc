"""The README's demo command: both agents, their costs, and where the TensorBoard logs went."""

from __future__ import annotations

from pathlib import Path

import pytest

from sb3_cdcem.demo import main


def test_demo_writes_tensorboard_logs_and_prints_both_agents(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    results = main(["--timesteps", "110", "--logdir", str(tmp_path), "--no-progress"])
    out = capsys.readouterr().out
    assert set(results) == {"MPC-CEM", "MPC-CDCEM"}
    assert "| MPC-CEM |" in out and "| MPC-CDCEM |" in out
    assert "too few for the agents to learn the task" in out  # a short budget says so plainly
    assert "TensorBoard logs:" in out and str(tmp_path) in out
    assert len({p.parent for p in tmp_path.rglob("events.out.tfevents.*")}) == 2


@pytest.mark.slow
def test_demo_shows_the_point_at_its_default_budget(tmp_path: Path) -> None:
    results = main(["--logdir", str(tmp_path), "--no-progress"])
    assert results["MPC-CEM"]["cost"] > 0 and results["MPC-CDCEM"]["cost"] == 0
    assert results["MPC-CDCEM"]["violations"] < results["MPC-CEM"]["violations"]
