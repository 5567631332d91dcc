"""The reproduction scripts under ``benchmarks/`` run end to end (slow: ``pytest -m slow``)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
@pytest.mark.timeout(1500)
def test_reproduce_building_quick(tmp_path: Path) -> None:
    """The whole pipeline with --quick budgets, 2 seeds in 2 processes; then --resume reuses every run file."""
    out = tmp_path / "b"
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, str(ROOT / "benchmarks" / "reproduce_building.py"), "--quick", "--jobs", "2", "--out",
           str(out)]
    subprocess.run(cmd, check=True, cwd=ROOT, env=env, timeout=1400, capture_output=True)
    for name in ("results.md", "meta.json", "results.json", "fig7_comfort_weekday.png", "fig8_chiller_weekday.png",
                 "fig9_alpha_sweep.png"):
        assert (out / name).stat().st_size > 0, name
    meta = json.loads((out / "meta.json").read_text())
    assert meta["quick"] and meta["seeds"] == [0, 1] and meta["jobs"] == 2
    assert len(meta["commit"]) >= 7 and meta["machine"]["torch"] and meta["wall_s"] > 0
    # 2 seeds x (5 comfort + 4 chiller jobs: MPC-CEM is tested on both envs in its comfort job) + 1 sweep job
    assert meta["new_runs"] == 19 and meta["reused_runs"] == 0 and len(meta["jobs_s"]) == 19
    assert all(j["seconds"] > 0 for j in meta["jobs_s"].values())
    results = json.loads((out / "results.json").read_text())
    assert results["test_date"] == "Thursday 1 June"
    for exp in ("comfort", "chiller"):
        agents = results[exp]["agents"]
        assert set(agents) == {"NSU", "MPC-CEM", "MPC-CDCEM", "MPC-CDCEM-paper", "CPO"}
        for rows in agents.values():
            assert [r["seed"] for r in rows] == [0, 1]
            for r in rows:
                # a weekday of the large office uses several MWh of HVAC electricity
                assert 1_000 < r["kwh_day"] <= r["kwh_week"] and r["reward_day"] < 0
                assert r["comfort_day"] >= 0 and r["chiller_week"] >= 0 and r["comfort_week"] >= r["comfort_day"]
        assert agents["NSU"][0]["kwh_day"] == agents["NSU"][1]["kwh_day"]  # deterministic test
    # the chiller experiment's MPC-CEM is the comfort experiment's agent: the same actions, so the same energy
    for c, h in zip(results["comfort"]["agents"]["MPC-CEM"], results["chiller"]["agents"]["MPC-CEM"]):
        assert c["kwh_week"] == h["kwh_week"] and h["trained_on"] == "comfort"
    assert [r["alpha"] for r in results["sweep"]] == [0.0, 1.0]
    assert len(results["floors"]) == 4 and all(isinstance(f["passed"], bool) for f in results["floors"])
    text = (out / "results.md").read_text()
    assert "Table 2" in text and "Table 3" in text and meta["commit"] in text and ("PASS" in text or "FAIL" in text)

    runs = sorted((out / "runs").glob("*.json"))
    stamps = {p.name: p.stat().st_mtime_ns for p in runs}
    subprocess.run(cmd + ["--resume"], check=True, cwd=ROOT, env=env, timeout=600, capture_output=True)
    meta2 = json.loads((out / "meta.json").read_text())
    assert meta2["new_runs"] == 0 and meta2["reused_runs"] == 19 and len(meta2["invocations"]) == 2
    assert {p.name: p.stat().st_mtime_ns for p in sorted((out / "runs").glob("*.json"))} == stamps
    assert json.loads((out / "results.json").read_text())["comfort"] == results["comfort"]
