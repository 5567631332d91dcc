"""Every example runs with a tiny budget (the cheap ones by default, the rest with -m slow)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
ENV = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "MPLBACKEND": "Agg"}


def run_example(name: str, args: list[str], cwd: Path) -> str:
    proc = subprocess.run([sys.executable, str(EXAMPLES / name), *args], cwd=cwd, env=ENV, capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, f"{name} failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    return proc.stdout


def test_custom_env_example(tmp_path: Path) -> None:
    out = run_example("custom_env.py", ["--timesteps", "256"], tmp_path)
    assert "Pendulum-v1 + CostFunctionWrapper: return" in out
    assert "LineWorld + SafetyGymnasiumAdapter: return" in out


def test_compare_example(tmp_path: Path) -> None:
    out = run_example("compare_hazard_point.py", ["--quick", "--logdir", "runs"], tmp_path)  # --quick: 300 steps
    for name in ("MPCCDCEM", "MPCCEM", "PPOLagrangian", "CPO"):
        assert name in out
    assert "Quick mode: a smoke test (300 steps" in out  # the quick budget says it shows nothing
    assert (tmp_path / "runs" / "curves.png").stat().st_size > 10_000


@pytest.mark.slow
def test_point_goal_example(tmp_path: Path) -> None:
    out = run_example("mpc_cdcem_point_goal.py", ["--timesteps", "100", "--episode-steps", "50", "--quick",
                                                  "--logdir", "runs"], tmp_path)
    assert "MPC-CDCEM on SafePointGoal1-v0: return" in out
    assert (tmp_path / "runs" / "mpc_cdcem_point_goal1.zip").is_file()
    assert "Quick mode: a smoke test" in out


@pytest.mark.slow
def test_building_example(tmp_path: Path) -> None:
    out = run_example("building_vs_nsu.py", ["--timesteps", "150", "--episode-days", "1", "--quick"], tmp_path)
    assert "NSU" in out and "MPC-CDCEM" in out and "comfort violations" in out
    assert "Quick mode: a smoke test" in out

