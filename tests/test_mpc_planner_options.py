"""The planner options reach the MPC agents: feasibility opinion, pessimistic planned cost; saved and loaded."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch as th
from mpc_settings import TINY, TINY_CDCEM

from sb3_cdcem import MPCCDCEM, MPCCEM


@pytest.mark.parametrize("algo, kwargs", [(MPCCDCEM, TINY_CDCEM), (MPCCEM, TINY)])
def test_options_reach_planner_and_rollout_and_survive_save_load(algo, kwargs, tmp_path: Path) -> None:
    model = algo("MlpPolicy", "SafeHazardPoint-v0", seed=0, feasibility_opinion="ranked", feasibility_margin=0.5,
                 cost_aggregation="quantile", cost_quantile=0.75, **kwargs)
    for planner in (model.planner, model.decoder_planner):
        assert (planner.feasibility_opinion, planner.feasibility_margin) == ("ranked", 0.5)
    assert (model.policy.cost_aggregation, model.policy.cost_quantile) == ("quantile", 0.75)
    model.save(tmp_path / "m")
    loaded = algo.load(tmp_path / "m", env=model.get_env())
    assert (loaded.planner.feasibility_opinion, loaded.policy.cost_quantile) == ("ranked", 0.75)


def _planned_cost(aggregation: str, **extra: float) -> th.Tensor:
    model = MPCCDCEM("MlpPolicy", "SafeHazardPoint-v0", seed=0, cost_aggregation=aggregation, **extra,
                     **{**TINY_CDCEM, "n_particles": 4, "n_model_elites": 2})
    obs = th.tensor([[-0.8, 0.1, 0.0, 0.0]])  # near the hazard: the particles disagree on the cost
    latent = th.randn(1, 32, model.policy.latent_dim, generator=th.Generator().manual_seed(1))
    _, cost = model.policy.evaluate(obs, latent, th.Generator().manual_seed(2))
    return cost


def test_quantile_one_is_the_worst_case_and_pessimism_orders_the_costs() -> None:
    mean, worst = _planned_cost("mean"), _planned_cost("max")
    assert th.allclose(_planned_cost("quantile", cost_quantile=1.0), worst)
    q90 = _planned_cost("quantile", cost_quantile=0.9)
    assert bool((mean <= q90 + 1e-6).all()) and bool((q90 <= worst + 1e-6).all())
    assert th.allclose(_planned_cost("mean_std", cost_std_weight=0.0), mean)
