"""Tests of the settings checks shared by every algorithm."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sb3_cdcem.common.validation import check_bool, check_choice, check_float, check_int, check_positive


def test_check_int() -> None:
    assert check_int("n", np.int64(3), 1) == 3
    for bad in (2.0, "3", True, None):
        with pytest.raises(ValueError, match=r"n must be an integer >= 1, got"):
            check_int("n", bad, 1)
    with pytest.raises(ValueError, match=r"n must be an integer in \[1, 4\], got 5\. lower it"):
        check_int("n", 5, 1, 4, fix="lower it")


def test_check_float_refuses_nan_inf_and_out_of_range() -> None:
    assert check_float("gamma", 1, 0.0, 1.0) == 1.0
    for bad in (math.nan, math.inf, -math.inf, "0.9", None, True):
        with pytest.raises(ValueError, match=r"gamma must be a finite number in \[0.0, 1.0\]"):
            check_float("gamma", bad, 0.0, 1.0)
    with pytest.raises(ValueError, match=r"got 1.5"):
        check_float("gamma", 1.5, 0.0, 1.0)
    with pytest.raises(ValueError, match=r"momentum must be a finite number in \[0.0, 1.0\)"):
        check_float("momentum", 1.0, 0.0, 1.0, max_inclusive=False)
    with pytest.raises(ValueError, match=r"lr must be a finite number > 0.0, got 0.0"):
        check_positive("lr", 0.0)
    with pytest.raises(ValueError, match=r"max_grad_norm must be a finite number > 0.0, got -1.0"):
        check_positive("max_grad_norm", -1.0)


def test_check_choice_and_bool() -> None:
    assert check_choice("mode", "soft", ("none", "soft")) == "soft"
    with pytest.raises(ValueError, match=r"mode must be one of \('none', 'soft'\), got 'sfot'"):
        check_choice("mode", "sfot", ("none", "soft"))
    assert check_bool("flag", np.bool_(True)) is True
    with pytest.raises(ValueError, match=r"flag must be True or False, got 1"):
        check_bool("flag", 1)


def test_cost_from_info_names_info_cost() -> None:
    from sb3_cdcem.common.cost_signal import cost_from_info, costs_from_infos

    assert cost_from_info({"cost": np.float32(1.5)}) == 1.5
    assert cost_from_info({"cost": np.array([2.0])}) == 2.0
    with pytest.raises(ValueError, match=r"no info\['cost'\].*SafetyGymnasiumAdapter"):
        cost_from_info({"reward": 1.0})
    with pytest.raises(ValueError, match=r"info\['cost'\] \(env index 1\) must be one number per step, got 'high'"):
        costs_from_infos([{"cost": 0.0}, {"cost": "high"}])
    with pytest.raises(ValueError, match=r"info\['cost'\] must be one number per step.*shape \(3,\)"):
        cost_from_info({"cost": np.zeros(3)})
    with pytest.raises(ValueError, match=r"info\['cost'\] must be finite, got nan"):
        cost_from_info({"cost": math.nan})
    with pytest.raises(ValueError, match=r"info\['cost'\] must be a number, got None"):
        cost_from_info({"cost": None})


def test_explain_step_errors_names_the_adapter() -> None:
    from sb3_cdcem.common.cost_signal import explain_step_errors

    def six_tuple() -> tuple:
        return (0, 1.0, 0.5, False, False, {})

    with pytest.raises(ValueError, match=r"MPCCDCEM: .*6-tuple.*SafetyGymnasiumAdapter"):
        with explain_step_errors("MPCCDCEM"):
            _obs, _reward, _terminated, _truncated, _info = six_tuple()  # type: ignore[misc]
    with pytest.raises(ValueError, match="unrelated"):
        with explain_step_errors("MPCCDCEM"):
            raise ValueError("unrelated")
