"""The two calibration checks that ``benchmarks/building_baselines.py`` prints (against the DOE benchmark)."""

from __future__ import annotations

import pytest
from benchmark_scripts import load_benchmark


@pytest.mark.parametrize(("hvac", "lights_plugs", "verdicts"), [
    (1.28, 1.01, [True, True]),  # the model today
    (1.5, 1.05, [True, True]),  # the bounds themselves pass
    (1 / 1.5, 0.95, [True, True]),
    (1.51, 1.051, [False, False]),
    (0.66, 0.949, [False, False]),  # below 1 / 1.5 fails too: "within 1.5x" goes both ways
])
def test_calibration_checks(hvac: float, lights_plugs: float, verdicts: list[bool]) -> None:
    checks = load_benchmark("building_baselines").calibration_checks(hvac, lights_plugs)
    assert [ok for _, ok in checks] == verdicts
    assert f"{hvac:.2f}" in checks[0][0] and f"{lights_plugs:.3f}" in checks[1][0]
