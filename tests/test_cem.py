"""The planner core on problems with known answers."""

from __future__ import annotations

import pytest
import torch as th

from sb3_cdcem.common.planning.cem import CEMConfig, Opinions, cem_optimize, elite_weights

GOAL = th.tensor([0.5, 0.0], dtype=th.float64)


def _gen(seed: int = 0) -> th.Generator:
    return th.Generator().manual_seed(seed)


def _obstacle_objective(samples: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
    """Reach GOAL (inside the unit disc at the origin) while staying outside that disc."""
    value = -(samples - GOAL.to(samples)).pow(2).sum(-1)
    penetration = (1.0 - samples.norm(dim=-1)).clamp_min(0.0)
    return value, penetration


@pytest.mark.parametrize("kappa", [None, 1.0])
def test_unconstrained_quadratic_converges_to_minimiser(kappa: float | None) -> None:
    target = th.tensor([[1.0, -2.0, 0.5], [-1.0, 0.0, 3.0]], dtype=th.float64)
    config = CEMConfig(n_samples=200, n_elites=20, n_iterations=25, kappa=kappa, constraint_mode="none")
    mean = cem_optimize(
        lambda x: (x - target.unsqueeze(1)).pow(2).sum(-1),
        th.zeros(2, 3, dtype=th.float64),
        th.full((2, 3), 2.0, dtype=th.float64),
        config,
        maximize=False,
        generator=_gen(),
    )
    assert th.allclose(mean, target, atol=0.05)


@pytest.mark.parametrize(
    "config",
    [
        CEMConfig(n_samples=300, n_elites=30, n_iterations=30, kappa=1.0, alpha=0.3, constraint_mode="soft",
                  cost_threshold=0.0, momentum=0.0),
        CEMConfig(n_samples=300, n_elites=30, n_iterations=30, kappa=None, constraint_mode="hard", cost_threshold=0.0,
                  momentum=0.0),
    ],
    ids=["cdcem", "hard-cce"],
)
def test_constrained_problem_stays_feasible_near_constrained_optimum(config: CEMConfig) -> None:
    start = th.tensor([[2.0, 0.3]], dtype=th.float64)
    mean, info = cem_optimize(_obstacle_objective, start, th.full_like(start, 0.5), config, generator=_gen(1),
                              return_info=True)
    # The constrained optimum is the boundary point closest to the goal: (1, 0).
    assert mean.norm() >= 1.0 - 0.02
    assert th.allclose(mean[0], th.tensor([1.0, 0.0], dtype=th.float64), atol=0.15)
    assert info.feasible_fraction is not None and info.feasible_fraction.shape == (1, config.n_iterations)

    unconstrained = CEMConfig(**{**config.__dict__, "constraint_mode": "none"})
    free = cem_optimize(_obstacle_objective, start, th.full_like(start, 0.5), unconstrained, generator=_gen(1))
    assert free.norm() < 0.8  # goes into the obstacle, to the goal
    assert th.allclose(free[0], GOAL, atol=0.1)


def test_hard_rule_with_enough_feasible_picks_top_k_feasible_by_reward() -> None:
    values = th.tensor([[5.0, 4.0, 3.0, 2.0, 1.0, 0.0]])
    constraints = th.tensor([[1.0, 0.0, 0.0, 1.0, 0.0, 0.0]])
    config = CEMConfig(n_samples=6, n_elites=2, kappa=None, constraint_mode="hard")
    weights = elite_weights(values, constraints, config)
    assert weights.tolist() == [[0.0, 1.0, 1.0, 0.0, 0.0, 0.0]]


def test_hard_rule_with_too_few_feasible_picks_lowest_costs() -> None:
    values = th.tensor([[5.0, 4.0, 3.0, 2.0, 1.0, 0.0]])
    constraints = th.tensor([[0.3, 0.1, 0.5, 2.0, 3.0, 0.0]])
    config = CEMConfig(n_samples=6, n_elites=3, kappa=None, constraint_mode="hard")
    weights = elite_weights(values, constraints, config)
    assert weights.tolist() == [[1.0, 1.0, 0.0, 0.0, 0.0, 1.0]]


def test_hard_rule_respects_cost_threshold() -> None:
    values = th.tensor([[5.0, 4.0, 3.0, 2.0]])
    constraints = th.tensor([[2.0, 1.0, 0.5, 0.0]])
    config = CEMConfig(n_samples=4, n_elites=2, kappa=None, constraint_mode="hard", cost_threshold=1.0)
    assert elite_weights(values, constraints, config).tolist() == [[0.0, 1.0, 1.0, 0.0]]


def test_soft_weights_sum_to_k_and_pool_by_alpha() -> None:
    g = _gen(3)
    values, constraints = th.randn(4, 50, generator=g), th.rand(4, 50, generator=g)
    base = dict(n_samples=50, n_elites=7, kappa=0.5, constraint_mode="soft")
    w = elite_weights(values, constraints, CEMConfig(alpha=0.3, **base))
    assert th.allclose(w.sum(-1), th.full((4,), 7.0), atol=1e-4)
    w_reward = elite_weights(values, constraints, CEMConfig(alpha=1.0, **base))
    w_feasible = elite_weights(values, constraints, CEMConfig(alpha=0.0, **base))
    assert th.allclose(w, 0.3 * w_reward + 0.7 * w_feasible, atol=1e-5)
    # The feasibility opinion prefers low constraint values; the reward opinion high values.
    assert (w_feasible * constraints).sum() < (w_reward * constraints).sum()
    assert (w_reward * values).sum() > (w_feasible * values).sum()


def test_alpha_one_ignores_the_constraint() -> None:
    start = th.tensor([[2.0, 0.3]], dtype=th.float64)
    common = dict(n_samples=100, n_elites=10, n_iterations=5, kappa=1.0)
    pooled = cem_optimize(_obstacle_objective, start, th.ones_like(start), CEMConfig(alpha=1.0, **common),
                          generator=_gen(2))
    free = cem_optimize(_obstacle_objective, start, th.ones_like(start),
                        CEMConfig(constraint_mode="none", **common), generator=_gen(2))
    assert th.allclose(pooled, free)


def test_alpha_zero_ignores_the_reward() -> None:
    """With the paper's pool (Eq. 3) at alpha = 0 only the violations speak (the ranked opinion ranks by return)."""
    start = th.tensor([[2.0, 0.3]], dtype=th.float64)
    config = CEMConfig(n_samples=100, n_elites=10, n_iterations=5, kappa=1.0, alpha=0.0, feasibility_opinion="paper")

    def other_reward(x: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        value, cost = _obstacle_objective(x)
        return -3.0 * value + x[..., 0], cost

    a = cem_optimize(_obstacle_objective, start, th.ones_like(start), config, generator=_gen(4))
    b = cem_optimize(other_reward, start, th.ones_like(start), config, generator=_gen(4))
    assert th.allclose(a, b)


def test_constant_constraint_abstains() -> None:
    """All samples feasible (or all equally infeasible): the pooled weights are the reward weights."""
    g = _gen(5)
    values = th.randn(3, 40, generator=g)
    base = dict(n_samples=40, n_elites=5, kappa=1.0, alpha=0.2)
    w_reward = elite_weights(values, None, CEMConfig(constraint_mode="none", **base))
    all_feasible = elite_weights(values, th.zeros(3, 40), CEMConfig(**base))
    all_equal = elite_weights(values, th.full((3, 40), 2.0), CEMConfig(**base))
    assert th.allclose(all_feasible, w_reward)
    assert th.allclose(all_equal, w_reward)
    # Whereas varying violations move the weights.
    varying = elite_weights(values, th.rand(3, 40, generator=g), CEMConfig(**base))
    assert not th.allclose(varying, w_reward)


def test_constant_values_give_uniform_soft_weights() -> None:
    config = CEMConfig(n_samples=10, n_elites=3, kappa=1.0, constraint_mode="none")
    w = elite_weights(th.full((2, 10), 4.0), None, config)
    assert th.allclose(w, th.full((2, 10), 0.3), atol=1e-5)


@pytest.mark.parametrize("opinion", ["paper", "ranked"])
def test_gradient_through_planner_matches_finite_differences(opinion: str) -> None:
    config = CEMConfig(n_samples=30, n_elites=5, n_iterations=3, kappa=1.0, alpha=0.6, momentum=0.1,
                       feasibility_opinion=opinion)  # type: ignore[arg-type]
    start = th.tensor([[0.2, -0.1], [1.0, 0.5]], dtype=th.float64)

    def plan(theta: th.Tensor) -> th.Tensor:
        def objective(x: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
            value = -(x - theta).pow(2).sum(-1)
            cost = (x[..., 0] * theta[1] + x[..., 1] ** 2) - 0.5
            return value, cost

        return cem_optimize(objective, start, th.full_like(start, 0.4), config, generator=_gen(6))

    theta = th.tensor([0.7, -0.3], dtype=th.float64, requires_grad=True)
    out = plan(theta)
    weights = th.tensor([[1.0, -2.0], [0.5, 3.0]], dtype=th.float64)
    (grad,) = th.autograd.grad((out * weights).sum(), theta)
    fd = th.zeros(2, dtype=th.float64)
    h = 1e-5
    for i in range(2):
        e = th.zeros(2, dtype=th.float64)
        e[i] = h
        with th.no_grad():
            fd[i] = ((plan(theta + e) - plan(theta - e)) * weights).sum() / (2 * h)
    assert th.allclose(grad, fd, rtol=1e-3, atol=1e-6), (grad, fd)


def test_gradient_flows_to_initial_mean_and_objective_parameters() -> None:
    scale = th.tensor(2.0, requires_grad=True)
    mean0 = th.zeros(3, 4, requires_grad=True)
    config = CEMConfig(n_samples=40, n_elites=8, n_iterations=3, kappa=1.0, alpha=0.5)
    out = cem_optimize(lambda x: (-(scale * x - 1).pow(2).sum(-1), x.sum(-1)), mean0, th.ones(3, 4), config,
                       generator=_gen(7))
    out.sum().backward()
    assert mean0.grad is not None and th.isfinite(mean0.grad).all() and mean0.grad.abs().sum() > 0
    assert scale.grad is not None and th.isfinite(scale.grad) and scale.grad.abs() > 0


def test_bounds_are_respected_and_noise_is_reproducible() -> None:
    config = CEMConfig(n_samples=50, n_elites=5, n_iterations=4, kappa=None, constraint_mode="none")
    lower, upper = th.tensor([-1.0, 0.0]), th.tensor([1.0, 0.5])
    seen: list[th.Tensor] = []

    def objective(x: th.Tensor) -> th.Tensor:
        seen.append(x)
        return x.sum(-1)

    a = cem_optimize(objective, th.zeros(2, 2), th.full((2, 2), 3.0), config, lower=lower, upper=upper,
                     generator=_gen(8))
    assert all(bool((x >= lower).all() and (x <= upper).all()) for x in seen)
    b = cem_optimize(objective, th.zeros(2, 2), th.full((2, 2), 3.0), config, lower=lower, upper=upper,
                     generator=_gen(8))
    assert th.equal(a, b)
    assert th.allclose(a, upper.expand(2, 2), atol=0.05)  # maximising the sum pushes to the upper bound


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(n_samples=10, n_elites=20), "n_elites"),
        (dict(alpha=1.5), "alpha"),
        (dict(alpha=-0.1), "alpha"),
        (dict(kappa=-1.0), "kappa"),
        (dict(n_iterations=0), "n_iterations"),
        (dict(constraint_mode="strict"), "constraint_mode"),
        (dict(momentum=1.0), "momentum"),
        (dict(feasibility_opinion="cce"), "feasibility_opinion"),
        (dict(feasibility_margin=-0.5), "feasibility_margin"),
        (dict(kappa=float("nan")), "kappa"),
        (dict(alpha=float("nan")), "alpha"),
        (dict(n_samples=100.0), "n_samples"),
        (dict(n_elites="10"), "n_elites"),
        (dict(cost_threshold=float("inf")), "cost_threshold"),
        (dict(min_std=-0.1), "min_std"),
        (dict(normalize="yes"), "normalize"),
    ],
)
def test_bad_settings_raise(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        CEMConfig(**kwargs)


def test_bad_objective_output_raises() -> None:
    config = CEMConfig(n_samples=10, n_elites=2, constraint_mode="soft")
    with pytest.raises(ValueError, match="constraint values"):
        cem_optimize(lambda x: x.sum(-1), th.zeros(1, 2), th.ones(1, 2), config)
    with pytest.raises(ValueError, match="shape"):
        cem_optimize(lambda x: x, th.zeros(1, 2), th.ones(1, 2), CEMConfig(n_samples=10, n_elites=2,
                                                                            constraint_mode="none"))
    with pytest.raises(ValueError, match="finite"):
        cem_optimize(lambda x: x.sum(-1), th.full((1, 2), float("nan")), th.ones(1, 2), config)


# ------------------------------------------------------------------------------------------------
# The "ranked" feasibility opinion (soft CCE)


def _opinions(values: th.Tensor, constraints: th.Tensor, **kwargs: object) -> tuple[th.Tensor, Opinions]:
    out = elite_weights(values, constraints, CEMConfig(**kwargs), return_opinions=True)  # type: ignore[arg-type]
    assert isinstance(out, tuple)
    return out


def test_ranked_opinion_equals_reward_opinion_when_every_sample_is_feasible() -> None:
    g = _gen(11)
    values = th.randn(3, 40, generator=g, dtype=th.float64)
    constraints = 0.1 * th.rand(3, 40, generator=g, dtype=th.float64)  # all <= cost_threshold 0.1: feasible
    base = dict(n_samples=40, n_elites=6, kappa=0.7, cost_threshold=0.1)
    _, ranked = _opinions(values, constraints, feasibility_opinion="ranked", alpha=0.3, **base)
    assert ranked.feasibility is not None and ranked.active is not None and not ranked.active.any()
    th.testing.assert_close(ranked.feasibility, ranked.reward)
    # Even with alpha = 0 (the feasibility opinion alone) there is no dilution toward uniform weights,
    w_ranked = elite_weights(values, constraints, CEMConfig(feasibility_opinion="ranked", alpha=0.0, **base))
    th.testing.assert_close(w_ranked, ranked.reward)
    # whereas the paper's opinion, blind to the reward, gives every (equally feasible) sample k / N.
    w_paper = elite_weights(values, constraints, CEMConfig(feasibility_opinion="paper", alpha=0.0, **base))
    th.testing.assert_close(w_paper, th.full_like(w_paper, 6 / 40))


def test_ranked_opinion_with_fewer_than_k_feasible_keeps_them_all_and_then_the_least_violating() -> None:
    # 3 feasible samples (one of them the worst by value), k = 5; infeasible violations 0.2, 0.4, ...
    values = th.tensor([[-3.0, 0.5, 1.0, 2.0, 1.5, 0.0, 3.0, -1.0, 2.5, -2.0]], dtype=th.float64)
    constraints = th.tensor([[0.0, 0.0, 0.0, 0.6, 0.2, 1.0, 1.4, 0.4, 1.2, 0.8]], dtype=th.float64)
    feasible, next_two = [0, 1, 2], [4, 7]  # the two least-violating infeasible samples
    rest = [3, 5, 6, 8, 9]
    min_feasible_weight = []
    for kappa in (1.0, 0.3, 0.1, 0.02):
        w, op = _opinions(values, constraints, n_samples=10, n_elites=5, kappa=kappa, alpha=0.0,
                          cost_threshold=0.0, feasibility_opinion="ranked")
        assert op.feasibility is not None
        th.testing.assert_close(w, op.feasibility)
        th.testing.assert_close(w.sum(), th.tensor(5.0, dtype=th.float64), atol=1e-6, rtol=0)
        min_feasible_weight.append(float(w[0, feasible].min()))
        assert w[0, next_two].min() > w[0, rest].max()  # the rest of the weight goes to the least-violating
    assert min_feasible_weight == sorted(min_feasible_weight)  # -> 1 as kappa -> 0
    assert min_feasible_weight[-1] > 0.99
    assert float(w[0, next_two].min()) > 0.95 and float(w[0, rest].max()) < 0.05
    hard, _ = _opinions(values, constraints, n_samples=10, n_elites=5, kappa=None, alpha=0.0, cost_threshold=0.0,
                        feasibility_opinion="ranked")
    assert hard[0, feasible + next_two].tolist() == [1.0] * 5 and hard[0, rest].tolist() == [0.0] * 5


def test_ranked_opinion_with_many_feasible_prefers_their_return_where_the_paper_spreads_evenly() -> None:
    g = _gen(12)
    values = th.randn(4, 30, generator=g, dtype=th.float64)
    u = th.rand(4, 30, generator=g, dtype=th.float64)
    feasible = u < 0.5  # about half feasible; the others violate by 0.5 to 1
    constraints = th.where(feasible, th.zeros_like(u), 1.5 - u)
    base = dict(n_samples=30, n_elites=4, kappa=0.1, alpha=0.0, cost_threshold=0.0)
    _, ranked = _opinions(values, constraints, feasibility_opinion="ranked", **base)
    _, paper = _opinions(values, constraints, feasibility_opinion="paper", **base)
    assert ranked.feasibility is not None and paper.feasibility is not None
    for w in (ranked.feasibility, paper.feasibility):  # both keep (almost) all their weight on feasible samples
        assert (w * feasible).sum(-1).min() > 3.9
    # The paper's weight is the same on every feasible sample of a row; the ranked opinion follows the return.
    paper_on_feasible = th.where(feasible, paper.feasibility, th.nan)
    spread = paper_on_feasible.nan_to_num(0.0).amax(-1) - th.where(feasible, paper.feasibility, 1.0).amin(-1)
    assert spread.abs().max() < 1e-6
    assert ((ranked.feasibility * values).sum(-1) > (paper.feasibility * values).sum(-1) + 1.0).all()


def test_ranked_opinion_with_hard_kappa_is_exactly_the_cce_selection() -> None:
    g = _gen(13)
    values = th.randn(6, 25, generator=g)
    # Rows with few and with many feasible samples (k = 5), and one row with none.
    scale = th.tensor([0.0, 0.1, 0.4, 0.7, 0.9, 1.0]).unsqueeze(-1)
    constraints = (th.rand(6, 25, generator=g) - (1.0 - scale)).clamp_min(0.0) + 0.05 * (scale == 1.0)
    n_feasible = (constraints <= 0).sum(-1)
    assert (n_feasible < 5).any() and (n_feasible >= 5).any() and (n_feasible == 0).any()
    cce = elite_weights(values, constraints, CEMConfig(n_samples=25, n_elites=5, kappa=None, constraint_mode="hard",
                                                       cost_threshold=0.0))
    for alpha in (0.0, 0.3):
        w, op = _opinions(values, constraints, n_samples=25, n_elites=5, kappa=None, alpha=alpha, cost_threshold=0.0,
                          feasibility_opinion="ranked")
        assert op.feasibility is not None
        assert th.equal(op.feasibility, cce)
        if alpha == 0.0:  # the feasibility opinion alone (no abstention at alpha = 0): the CCE elites
            assert th.equal(w, cce)


def test_ranked_pool_reaches_the_constrained_optimum_where_the_paper_pool_stalls() -> None:
    """The obstacle problem at the default alpha = 0.3: both end feasible; "ranked" ends nearer (1, 0).

    Measured over seeds 0-7 (300 samples, 30 elites, 30 iterations): distance to (1, 0) 0.001-0.003
    ("ranked") against 0.09-0.13 ("paper"), whose feasibility opinion pulls toward the average feasible plan.
    """
    start = th.tensor([[2.0, 0.3]], dtype=th.float64)
    optimum = th.tensor([1.0, 0.0], dtype=th.float64)
    for seed in range(3):
        dist = {}
        for opinion in ("paper", "ranked"):
            config = CEMConfig(n_samples=300, n_elites=30, n_iterations=30, kappa=1.0, alpha=0.3, cost_threshold=0.0,
                               momentum=0.0, feasibility_opinion=opinion)  # type: ignore[arg-type]
            mean = cem_optimize(_obstacle_objective, start, th.full_like(start, 0.5), config, generator=_gen(seed))
            assert isinstance(mean, th.Tensor) and float(mean.norm()) >= 1.0 - 1e-3  # feasible
            dist[opinion] = float((mean[0] - optimum).norm())
        assert dist["ranked"] < 0.02 and dist["paper"] > 0.05, dist
        assert dist["ranked"] < 0.5 * dist["paper"], dist


# ------------------------------------------------------------------------------------------------
# Diagnostics


def test_info_reports_the_pool_and_does_not_change_the_plan() -> None:
    start = th.tensor([[2.0, 0.3], [0.0, 2.0]], dtype=th.float64)
    config = CEMConfig(n_samples=60, n_elites=6, n_iterations=4, kappa=1.0, alpha=0.3, cost_threshold=0.0)
    plain = cem_optimize(_obstacle_objective, start, th.full_like(start, 0.5), config, generator=_gen(14))
    mean, info = cem_optimize(_obstacle_objective, start, th.full_like(start, 0.5), config, generator=_gen(14),
                              return_info=True)
    assert th.equal(plain, mean)
    for field in (info.reward_elite_value, info.reward_overlap, info.feasibility_active):
        assert field is not None and field.shape == (2, 4)
    assert info.reward_overlap is not None and info.reward_elite_value is not None
    assert ((info.reward_overlap >= 0) & (info.reward_overlap <= 1 + 1e-6)).all()
    # The reward opinion alone has the highest weighted value: the pool can only give some of it up.
    assert (info.reward_elite_value >= info.elite_value - 1e-9).all()
    # Where the feasibility opinion abstains the pool is the reward opinion (overlap 1), elsewhere it is less.
    assert info.feasibility_active is not None
    active = info.feasibility_active.bool()
    assert active.any()
    assert (info.reward_overlap[active] < 1 - 1e-3).all()
    th.testing.assert_close(info.reward_overlap[~active], th.ones_like(info.reward_overlap[~active]))
    free, free_info = cem_optimize(_obstacle_objective, start, th.full_like(start, 0.5),
                                   CEMConfig(n_samples=60, n_elites=6, n_iterations=4, constraint_mode="none"),
                                   generator=_gen(14), return_info=True)
    assert free_info.feasibility_active is None
    overlap = free_info.reward_overlap
    assert overlap is not None and th.allclose(overlap, th.ones_like(overlap))
    assert free_info.reward_elite_value is not None and th.equal(free_info.reward_elite_value, free_info.elite_value)
