"""The diagnostic benchmark scripts run end to end and print their tables (slow: ``pytest -m slow``)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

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
