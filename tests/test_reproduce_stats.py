"""The pure statistics helpers of ``benchmarks/reproduce_point_goal.py``: bootstrap intervals and floor checks."""

from __future__ import annotations

import math
import sys
from collections.abc import Iterator
from types import ModuleType

import numpy as np
import pytest
from benchmark_scripts import load_benchmark


@pytest.fixture(scope="module")
def rp() -> Iterator[ModuleType]:
    module = load_benchmark("reproduce_point_goal")
    yield module
    sys.modules.pop("reproduce_point_goal", None)


def test_bootstrap_of_constant_values_is_the_value(rp: ModuleType) -> None:
    assert rp.bootstrap_mean_ci([3.5, 3.5, 3.5]) == (3.5, 3.5)
    assert rp.bootstrap_mean_ci([7.0]) == (7.0, 7.0)


def test_bootstrap_of_two_values_spans_them(rp: ModuleType) -> None:
    # resample means of [0, 1] are 0, 0.5, 1 with probabilities 1/4, 1/2, 1/4: the 2.5 % / 97.5 % quantiles are 0 and 1
    assert rp.bootstrap_mean_ci([0.0, 1.0]) == (0.0, 1.0)
    # with a 40 % interval the 30 % / 70 % quantiles both fall on 0.5
    assert rp.bootstrap_mean_ci([0.0, 1.0], confidence=0.4) == (0.5, 0.5)


def test_bootstrap_matches_the_normal_interval_for_many_values(rp: ModuleType) -> None:
    values = np.random.default_rng(1).normal(10.0, 2.0, size=400)
    lo, hi = rp.bootstrap_mean_ci(values)
    half = 1.96 * values.std(ddof=1) / math.sqrt(values.size)
    assert lo < values.mean() < hi
    assert (hi - lo) / 2 == pytest.approx(half, rel=0.1)
    assert (lo + hi) / 2 == pytest.approx(values.mean(), abs=0.1 * half)


def test_bootstrap_is_fixed_by_its_seed(rp: ModuleType) -> None:
    values = [1.0, 4.0, 2.0, 8.0, 5.0]
    assert rp.bootstrap_mean_ci(values) == rp.bootstrap_mean_ci(values)
    # with few resamples the interval moves with the seed
    assert rp.bootstrap_mean_ci(values, 20, seed=1) != rp.bootstrap_mean_ci(values, 20, seed=2)
    lo, hi = rp.bootstrap_mean_ci(values)
    assert min(values) <= lo < np.mean(values) < hi <= max(values)


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"values": []}, "non-empty"),
    ({"values": [[1.0, 2.0]]}, "1-D"),
    ({"values": [1.0, math.nan]}, "finite"),
    ({"values": [1.0], "n_resamples": 0}, "n_resamples"),
    ({"values": [1.0], "confidence": 1.0}, "confidence"),
])
def test_bootstrap_rejects_bad_input(rp: ModuleType, kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        rp.bootstrap_mean_ci(**kwargs)


def test_summarize_drops_nan_and_uses_the_sample_sd(rp: ModuleType) -> None:
    s = rp.summarize([1.0, math.nan, 3.0])
    assert (s.n, s.mean, s.sd) == (2, 2.0, pytest.approx(math.sqrt(2.0)))
    assert (s.lo, s.hi) == (1.0, 3.0)
    assert s.format() == "2.00 +- 1.41 [1.00, 3.00]"
    one = rp.summarize([5.0])
    assert one.n == 1 and math.isnan(one.sd) and one.format() == "5.00 +- n/a [5.00, 5.00]"
    none = rp.summarize([math.nan])
    assert none.n == 0 and none.format() == "n/a"


def test_floor_vs_cem(rp: ModuleType) -> None:
    assert rp.floor_vs_cem(10.0, 18.0, 20.0, 20.0).passed  # exactly half the violations, exactly 0.9 x the return
    assert not rp.floor_vs_cem(10.1, 18.0, 20.0, 20.0).passed  # too many violations
    assert not rp.floor_vs_cem(10.0, 17.9, 20.0, 20.0).passed  # too little return
    # a negative CEM return: the floor is 10 % below it, not 10 % above
    assert rp.floor_vs_cem(0.0, -2.2, 4.0, -2.0).passed
    assert not rp.floor_vs_cem(0.0, -2.3, 4.0, -2.0).passed
    assert not rp.floor_vs_cem(math.nan, 18.0, 20.0, 20.0).passed
    check = rp.floor_vs_cem(10.0, 18.0, 20.0, 20.0)
    assert check.name == "MPC-CDCEM vs MPC-CEM" and "10.00 <= 10.00" in check.detail
    with pytest.raises(ValueError, match="violation_ratio"):
        rp.floor_vs_cem(1.0, 1.0, 1.0, 1.0, violation_ratio=0.0)


def test_floor_vs_safe(rp: ModuleType) -> None:
    assert rp.floor_vs_safe("MPC-CCE", 3.0, 10.0, 4.0, 10.0).passed
    assert not rp.floor_vs_safe("MPC-CCE", 4.0, 12.0, 4.0, 10.0).passed  # equal violations are not fewer
    assert not rp.floor_vs_safe("MPC-RCE", 3.0, 9.9, 4.0, 10.0).passed  # lower return
    assert rp.floor_vs_safe("MPC-RCE", 0.0, 1.0, 1.0, 1.0).name == "MPC-CDCEM vs MPC-RCE"


def test_floor_checks_compare_only_the_agents_that_ran(rp: ModuleType) -> None:
    def agent(violations: list[float], returns: list[float]) -> dict:
        return {"violations_window": rp.summarize(violations), "final_return": rp.summarize(returns)}

    summaries = {"MPC-CDCEM": agent([2.0, 4.0], [9.0, 11.0]), "MPC-CEM": agent([8.0, 10.0], [10.0, 12.0]),
                 "MPC-RCE": agent([3.0, 5.0], [10.0, 10.0])}
    checks = rp.floor_checks(summaries)
    assert [(c.name, c.passed) for c in checks] == [("MPC-CDCEM vs MPC-CEM", True), ("MPC-CDCEM vs MPC-RCE", True)]
    assert rp.floor_checks({"MPC-CEM": summaries["MPC-CEM"]}) == []


def test_seed_record_reads_the_window_and_the_long_budget(rp: ModuleType) -> None:
    run = {"kind": "mb", "seed": 3, "steps": 3000, "window": 2000, "violations_in_window": 7, "violations_total": 9,
           "steps_per_second": 50.0, "episodes": [[1000, 1.0, 4.0], [2000, 3.0, 3.0], [3000, 8.0, 2.0]]}
    record = rp.seed_record(run)
    assert record == {"seed": 3, "steps": 3000, "violations_window": 7, "final_return": 2.0, "final_cost": 3.5,
                      "steps_per_second": 50.0, "violations_long": 9, "final_return_long": 4.0,
                      "final_cost_long": 3.0}
    short = rp.seed_record({**run, "steps": 2000, "episodes": run["episodes"][:2]})
    assert "violations_long" not in short and short["final_return"] == 2.0
    # model-free runs: final values at the end of their own budget
    mf = rp.seed_record({**run, "kind": "mf", "steps": 3000})
    assert mf["final_return"] == 4.0 and "violations_long" not in mf
