"""The Point-Goal reproduction script runs end to end in its quick mode, two runs at a time (slow)."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MB = ("MPC-CEM", "MPC-CDCEM", "MPC-CDCEM-paper", "MPC-CCE", "MPC-RCE")
MF = ("CPO", "PPO-Lagrangian")
CELL = r"-?\d+\.\d\d \+- (?:\d+\.\d\d|n/a) \[-?\d+\.\d\d, -?\d+\.\d\d\]"  # mean +- SD [bootstrap interval]


@pytest.mark.slow
@pytest.mark.timeout(1500)
def test_reproduce_point_goal_quick(tmp_path: Path) -> None:
    out = tmp_path / "pg"
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}
    subprocess.run([sys.executable, str(ROOT / "benchmarks" / "reproduce_point_goal.py"), "--quick", "--jobs", "2",
                    "--mb-long-steps", "1100", "--out", str(out)], check=True, cwd=ROOT, env=env, timeout=1400)
    table = (out / "table1.md").read_text()
    rows: dict[str, list[str]] = {}
    for line in table.splitlines():
        if line.startswith("| "):  # the first table's row of each agent (the long-budget table follows)
            cells = [c.strip() for c in line.strip("|").split("|")]
            rows.setdefault(cells[0], cells)
    for name in MB + MF:
        assert name in rows, name
        # violations in the window and env steps/s: mean +- SD [95 % bootstrap interval] of the one quick seed
        assert re.fullmatch(CELL, rows[name][3]) and re.fullmatch(CELL, rows[name][7]), rows[name]
    assert "percentile-bootstrap" in table and "wall time of the runs" in table
    for floor in ("MPC-CDCEM vs MPC-CEM", "MPC-CDCEM vs MPC-CCE", "MPC-CDCEM vs MPC-RCE"):
        assert f"| {floor} | " in table
    assert (out / "alpha.md").exists() and (out / "curves.png").stat().st_size > 0
    assert len(list((out / "runs").glob("*.json"))) == len(MB) + len(MF) + 2

    results = json.loads((out / "results.json").read_text())
    assert set(results["agents"]) == set(MB + MF)
    for name, records in results["agents"].items():
        (record,) = records
        assert record["seed"] == 0 and record["steps_per_second"] > 0 and record["violations_window"] >= 0
        if name in MB:
            # 1,100 env steps: one finished 1,000-step episode in the long budget, none in the 300-step window
            assert record["steps"] == 1100 and record["final_return"] is None
            assert record["violations_long"] >= record["violations_window"]
            assert isinstance(record["final_return_long"], float) and record["final_cost_long"] >= 0
        else:
            assert record["steps"] == 4096 and "violations_long" not in record
            assert isinstance(record["final_return"], float)
    assert len(results["floors"]) == 3 and results["bootstrap"]["n_resamples"] == 10_000
    meta = json.loads((out / "meta.json").read_text())
    assert meta["jobs"] == 2 and meta["seeds"] == 1 and meta["mb_long_steps"] == 1100
    assert meta["wall_seconds"] > 0 and meta["invocations"][0]["runs"] == len(MB) + len(MF) + 2
