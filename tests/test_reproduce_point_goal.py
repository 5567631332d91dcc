"""The Point-Goal reproduction script runs end to end in its quick mode (slow)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_reproduce_point_goal_quick(tmp_path: Path) -> None:
    out = tmp_path / "pg"
    subprocess.run([sys.executable, str(ROOT / "benchmarks" / "reproduce_point_goal.py"), "--quick", "--out", str(out)],
                   check=True, cwd=ROOT, timeout=1200)
    table = (out / "table1.md").read_text()
    for name in ("MPC-CEM", "MPC-CDCEM", "CPO", "PPO-Lagrangian"):
        assert f"| {name} |" in table
    assert (out / "alpha.md").exists() and (out / "curves.png").stat().st_size > 0
    assert len(list((out / "runs").glob("*.json"))) == 6
