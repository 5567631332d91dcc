"""The diagnostic benchmark scripts run end to end and print their tables (slow: ``pytest -m slow``)."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from benchmark_scripts import load_benchmark

ROOT = Path(__file__).resolve().parents[1]


def _run(script: str, *args: str) -> str:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    done = subprocess.run([sys.executable, str(ROOT / "benchmarks" / script), *args], capture_output=True, text=True,
                          check=True, env=env, timeout=600)
    return done.stdout


def _table_rows(text: str, first: str = r"[+-]?\d") -> list[list[str]]:
    return [[c.strip() for c in line.strip("|").split("|")] for line in text.splitlines()
            if re.match(rf"^\| (?:{first})", line)]


@pytest.mark.slow
@pytest.mark.timeout(700)
def test_cdcem_pool_diagnosis_runs() -> None:
    out = _run("cdcem_pool_diagnosis.py", "--alphas", "0.3", "--opinions", "paper,ranked", "--steps", "1100")
    rows = _table_rows(out, first="paper|ranked")
    assert [row[0] for row in rows] == ["paper", "ranked"]
    alpha, iterations, active = rows[0][1], int(rows[0][2]), float(rows[0][3].rstrip(" %"))
    # 20 planning agent steps (100 env steps) after the 1,000 random env steps, 4 CEM iterations each
    assert alpha == "0.3" and iterations == 4 * 20 and 0.0 <= active <= 100.0


@pytest.mark.slow
@pytest.mark.timeout(700)
def test_building_model_check_runs() -> None:
    rows = _table_rows(_run("building_model_check.py", "--quick", "--offsets", "0,2"))
    assert [r[0] for r in rows] == ["+0.0", "+2.0"]
    for r in rows:
        windows, violating, flagged = int(r[2]), int(r[3]), int(r[4])
        assert 0 <= flagged <= violating <= windows
    assert int(rows[1][1]) > int(rows[0][1])  # a warmer building violates more


@pytest.mark.slow
@pytest.mark.timeout(700)
def test_building_planner_check_runs() -> None:
    out = _run("building_planner_check.py", "--quick", "--offsets=-3,0,3", "--variants", "trained,members",
               "--step", "60")
    offsets = _table_rows(out)
    assert [r[0] for r in offsets] == ["-3.0", "+0.0", "+3.0"]
    for r in offsets:
        true, horizon = float(r[1]), 6  # the quick planner's horizon
        sampled, means = json.loads(r[2]), json.loads(r[5])  # per-particle lists, e.g. "[0, 2]"
        assert 0 <= true <= horizon and len(sampled) == len(means) == 2  # the quick agent's 2 particles
        assert all(0 <= c <= horizon for c in sampled + means)
    variants = _table_rows(out, first="trained|members")
    assert [r[0] for r in variants] == ["trained", "members"]
    assert variants[1][1].endswith(", member means") and not variants[0][1].endswith("member means")
    for r in variants:
        occupied = int(r[5].split("/")[1])
        assert 0 <= float(r[2]) <= occupied and 0.0 <= float(r[4]) <= 1.0


@pytest.mark.parametrize(("args", "message"), [
    (["--quick", "--variants", "trained,greedy"], "--variants must be a comma list"),
    (["--quick", "--step", "200"], "--step must be a step of the test weekday"),
    ([], "pass --model"),
    (["--model", "missing.zip"], "missing.zip does not exist"),
])
def test_building_planner_check_refuses_bad_options(args: list[str], message: str,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    check = load_benchmark("building_planner_check")
    with pytest.raises(SystemExit) as exit_info:
        check.main(args)
    assert exit_info.value.code == 2 and message in capsys.readouterr().err


def test_building_planner_check_variants_change_only_the_planner() -> None:
    check = load_benchmark("building_planner_check")
    assert set(check.VARIANTS) == {"trained", "alpha0", "mean", "paper-mean", "alpha0-paper-mean", "members",
                                   "member-cost"}
    with pytest.raises(ValueError, match="variant must be one of"):
        check.apply_variant(None, "greedy")
