"""The planner options reach the MPC agents: feasibility opinion, pessimistic planned cost, transition noise;
saved and loaded."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
import torch as th
from mpc_settings import TINY, TINY_CDCEM

from sb3_cdcem import MPCCDCEM, MPCCEM


@pytest.mark.parametrize("algo, kwargs", [(MPCCDCEM, TINY_CDCEM), (MPCCEM, TINY)])
def test_options_reach_planner_and_rollout_and_survive_save_load(algo, kwargs, tmp_path: Path) -> None:
    model = algo("MlpPolicy", "SafeHazardPoint-v0", seed=0, feasibility_opinion="ranked", feasibility_margin=0.5,
                 cost_aggregation="quantile", cost_quantile=0.75, transition_noise=False, cost_particles="members",
                 **kwargs)
    for planner in (model.planner, model.decoder_planner):
        assert (planner.feasibility_opinion, planner.feasibility_margin) == ("ranked", 0.5)
    assert (model.policy.cost_aggregation, model.policy.cost_quantile) == ("quantile", 0.75)
    assert model.transition_noise is False and model.policy.transition_noise is False
    assert model.cost_particles == model.policy.cost_particles == "members"
    model.save(tmp_path / "m")
    loaded = algo.load(tmp_path / "m", env=model.get_env())
    assert (loaded.planner.feasibility_opinion, loaded.policy.cost_quantile) == ("ranked", 0.75)
    assert loaded.transition_noise is False and loaded.policy.transition_noise is False
    assert loaded.policy.cost_particles == "members"


def _planned(aggregation: str, seed: int = 2, start: tuple[float, ...] = (-0.8, 0.1, 0.0, 0.0),
             **extra: Any) -> tuple[th.Tensor, th.Tensor]:
    settings = {**TINY_CDCEM, "n_particles": 4, "n_model_elites": 2, **extra}
    model = MPCCDCEM("MlpPolicy", "SafeHazardPoint-v0", seed=0, cost_aggregation=aggregation, **settings)
    obs = th.tensor([start])  # by default near the hazard: the particles disagree on the cost
    latent = th.randn(1, 32, model.policy.latent_dim, generator=th.Generator().manual_seed(1))
    return model.policy.evaluate(obs, latent, th.Generator().manual_seed(seed))


def _planned_cost(aggregation: str, **extra: Any) -> th.Tensor:
    return _planned(aggregation, **extra)[1]


def test_quantile_one_is_the_worst_case_and_pessimism_orders_the_costs() -> None:
    mean, worst = _planned_cost("mean"), _planned_cost("max")
    assert th.allclose(_planned_cost("quantile", cost_quantile=1.0), worst)
    q90 = _planned_cost("quantile", cost_quantile=0.9)
    assert bool((mean <= q90 + 1e-6).all()) and bool((q90 <= worst + 1e-6).all())
    assert th.allclose(_planned_cost("mean_std", cost_std_weight=0.0), mean)


def test_without_transition_noise_the_particles_are_the_members_mean_paths() -> None:
    """Known answers: no noise is drawn, so the plan's scores do not depend on the generator; the 4 particles are
    2 copies of each of the 2 members' mean paths (the worst of 4 is the worst of 2); one member: no spread."""
    ret_a, cost_a = _planned("max", seed=2, transition_noise=False)
    ret_b, cost_b = _planned("max", seed=3, transition_noise=False)
    assert th.equal(ret_a, ret_b) and th.equal(cost_a, cost_b)
    noisy_a, noisy_b = _planned("max", seed=2), _planned("max", seed=3)
    assert not th.allclose(noisy_a[1], noisy_b[1])  # with noise the draws matter
    ret_2, cost_2 = _planned("max", transition_noise=False, n_particles=2)
    assert th.allclose(ret_a, ret_2) and th.allclose(cost_a, cost_2)
    # from the hazard's edge, where one member's mean paths of some plans enter it
    one = dict(transition_noise=False, ensemble_size=1, n_model_elites=1, n_particles=3, start=(-0.5, 0.0, 0.0, 0.0))
    mean, worst = _planned_cost("mean", **one), _planned_cost("max", **one)
    assert th.allclose(mean, worst) and bool((worst > 0).any())
    noisy_mean = _planned_cost("mean", **{**one, "transition_noise": True})
    noisy_worst = _planned_cost("max", **{**one, "transition_noise": True})
    assert bool((noisy_worst > noisy_mean + 1e-6).any())  # the noise alone spreads one member's particles


def test_cost_on_the_members_mean_paths_keeps_the_sampled_return() -> None:
    """``cost_particles="members"``: the return is the default's (same noise, same particles); the cost is that of
    the members' mean paths (``transition_noise=False`` with one particle per member)."""
    ret, cost = _planned("max")
    ret_m, cost_m = _planned("max", cost_particles="members")
    _, cost_means = _planned("max", transition_noise=False, n_particles=2)
    assert th.allclose(ret_m, ret, atol=1e-5) and th.allclose(cost_m, cost_means, atol=1e-5)
    assert not th.allclose(cost_m, cost)
