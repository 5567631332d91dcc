"""The reproduction scripts under ``benchmarks/`` run end to end (slow: ``pytest -m slow``)."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _load(name: str):
    spec = importlib.util.spec_from_file_location(name, ROOT / "benchmarks" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    assert spec.loader is not None
    spec.loader.exec_module(module)
    return module


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_reproduce_building_quick(tmp_path: Path) -> None:
    module = _load("reproduce_building")
    run = module.main(["--quick", "--out", str(tmp_path)])
    for name in ("results.md", "meta.json", "results.json", "fig7_comfort_weekday.png", "fig8_chiller_weekday.png",
                 "fig9_alpha_sweep.png"):
        assert (tmp_path / name).stat().st_size > 0, name
    meta = json.loads((tmp_path / "meta.json").read_text())
    assert meta["quick"] and meta["seeds"] == [0]
    assert len(meta["commit"]) >= 7 and meta["machine"]["torch"]
    results = json.loads((tmp_path / "results.json").read_text())
    assert results["test_date"] == "Thursday 1 June"
    for exp in ("comfort", "chiller"):
        rows = results["experiments"][exp]
        assert set(rows) == {"NSU", "MPC-CEM", "MPC-CDCEM", "CPO"}
        for r in rows.values():
            # a weekday of the large office uses several MWh of HVAC electricity; the week more than the day
            assert 1_000 < r["kwh_day"] < r["kwh_week"]
            assert r["reward_day"] < 0 and r["comfort_day"] >= 0 and r["chiller_week"] >= 0
    assert [r["alpha"] for r in results["sweep"]] == [0.0, 1.0]
    text = (tmp_path / "results.md").read_text()
    assert "Table 2" in text and "Table 3" in text and meta["commit"] in text
    assert len(results["floors"]) == 3 and all(("PASS" in f) != ("FAIL" in f) for f in results["floors"])
    assert run["out"] == str(tmp_path)
