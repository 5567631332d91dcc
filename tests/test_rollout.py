"""Tests of the differentiable model rollout."""

from __future__ import annotations

import pytest
import torch as th

from sb3_cdcem.common.models.ensemble import ProbabilisticEnsemble
from sb3_cdcem.common.planning.rollout import aggregate_cost, model_rollout

OBS, ACT, ENS = 2, 1, 3


def _linear_ensemble(dtype: th.dtype = th.float32, logvar: float = -4.0) -> tuple[ProbabilisticEnsemble, list]:
    """An ensemble without hidden layers whose member e predicts delta = A_e s + B_e a (identity normalisers)."""
    model = ProbabilisticEnsemble(OBS, ACT, ensemble_size=ENS, n_elites=ENS, hidden_sizes=(),
                                  learn_logvar_bounds=False).to(dtype)
    g = th.Generator().manual_seed(0)
    mats = []
    with th.no_grad():
        for e in range(ENS):  # building the fixture, not library code
            a_mat = 0.1 * th.randn(OBS, OBS, generator=g, dtype=dtype)
            b_mat = 0.5 * th.randn(OBS, ACT, generator=g, dtype=dtype)
            model.output.weight[e].zero_()
            model.output.weight[e, :OBS, :OBS] = a_mat.T
            model.output.weight[e, OBS:, :OBS] = b_mat.T
            model.output.bias[e].zero_()
            model.output.bias[e, 0, OBS:] = logvar
            mats.append((a_mat, b_mat))
    return model, mats


def reward_fn(obs: th.Tensor, action: th.Tensor, next_obs: th.Tensor) -> th.Tensor:
    return -(next_obs**2).sum(-1) - 0.1 * (action**2).sum(-1) + 0.05 * obs[..., 0]


def cost_fn(obs: th.Tensor, action: th.Tensor, next_obs: th.Tensor) -> th.Tensor:
    return th.sigmoid(4.0 * (next_obs[..., 0] - 0.2))


def test_return_matches_hand_computation() -> None:
    model, mats = _linear_ensemble()
    g = th.Generator().manual_seed(1)
    obs0 = th.randn(2, OBS, generator=g)
    actions = th.rand(2, 4, 5, ACT, generator=g) * 2 - 1
    gamma = 0.9
    for n_particles in (3, 6, 4):  # one per elite; blocks of 2 per elite; round robin (4 % 3 != 0)
        ret, cost = model_rollout(model, obs0, actions, reward_fn, cost_fn, gamma=gamma, n_particles=n_particles,
                                  propagation="tsinf", deterministic=True)
        assert ret.shape == (2, 4) and cost.shape == (2, 4)
        exp_ret, exp_cost = th.zeros(2, 4), th.zeros(2, 4)
        for b in range(2):
            for n in range(4):
                for p in range(n_particles):
                    e = p // (n_particles // 3) if n_particles % 3 == 0 else p % 3
                    a_mat, b_mat = mats[e]
                    s = obs0[b]
                    for t in range(5):
                        a = actions[b, n, t]
                        s2 = s + a_mat @ s + b_mat @ a
                        exp_ret[b, n] += gamma**t * reward_fn(s, a, s2) / n_particles
                        exp_cost[b, n] += cost_fn(s, a, s2) / n_particles
                        s = s2
        th.testing.assert_close(ret, exp_ret, rtol=1e-5, atol=1e-5)
        th.testing.assert_close(cost, exp_cost, rtol=1e-5, atol=1e-5)
    # Expectation propagation with one step equals the mean of the members' one-step predictions.
    ret, _ = model_rollout(model, obs0, actions[:, :, :1], reward_fn, cost_fn, propagation="expectation",
                           deterministic=True, n_particles=1)
    s2 = obs0[:, None] + sum((obs0 @ a.T)[:, None] + actions[:, :, 0] @ bm.T for a, bm in mats) / 3
    th.testing.assert_close(ret, reward_fn(obs0[:, None], actions[:, :, 0], s2), rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("propagation", ["tsinf", "ts1", "expectation"])
def test_gradient_matches_finite_differences(propagation: str) -> None:
    model, _ = _linear_ensemble(th.float64, logvar=-2.0)
    g = th.Generator().manual_seed(2)
    obs0 = th.randn(1, OBS, generator=g, dtype=th.float64).requires_grad_(True)
    actions = (th.rand(1, 2, 3, ACT, generator=g, dtype=th.float64) - 0.5).requires_grad_(True)

    def objective(o: th.Tensor, a: th.Tensor) -> th.Tensor:
        # Re-seeded generator: the same members and noise in every call (reparameterised sampling).
        ret, cost = model_rollout(model, o, a, reward_fn, cost_fn, gamma=0.95, n_particles=3,
                                  propagation=propagation, generator=th.Generator().manual_seed(7))
        return (ret - 2.0 * cost).sum()

    objective(obs0, actions).backward()
    assert actions.grad is not None and obs0.grad is not None
    eps = 1e-6
    fd = th.zeros_like(actions)
    flat = fd.view(-1)
    with th.no_grad():
        for i in range(actions.numel()):  # finite differences of the reference, not library code
            d = th.zeros_like(actions).view(-1)
            d[i] = eps
            d = d.view_as(actions)
            flat[i] = (objective(obs0, actions + d) - objective(obs0, actions - d)) / (2 * eps)
    th.testing.assert_close(actions.grad, fd, rtol=1e-5, atol=1e-7)
    assert actions.grad.abs().sum() > 0 and obs0.grad.abs().sum() > 0
    assert th.autograd.gradcheck(lambda o: objective(o, actions.detach()), (obs0.detach().requires_grad_(True),))


def test_max_aggregation_and_noise() -> None:
    model, _ = _linear_ensemble(logvar=-1.0)
    g = th.Generator().manual_seed(3)
    obs0 = th.randn(3, OBS, generator=g)
    actions = th.rand(3, 8, 6, ACT, generator=g) * 2 - 1
    kwargs = dict(n_particles=9, propagation="ts1")
    r_mean, c_mean = model_rollout(model, obs0, actions, reward_fn, cost_fn, generator=th.Generator().manual_seed(0),
                                   cost_aggregation="mean", **kwargs)
    r_max, c_max = model_rollout(model, obs0, actions, reward_fn, cost_fn, generator=th.Generator().manual_seed(0),
                                 cost_aggregation="max", **kwargs)
    th.testing.assert_close(r_mean, r_max)  # same particles
    assert (c_max >= c_mean - 1e-6).all() and (c_max > c_mean + 1e-3).any()
    # Noise makes different seeds differ; deterministic rollouts ignore the generator.
    r_other, _ = model_rollout(model, obs0, actions, reward_fn, cost_fn, generator=th.Generator().manual_seed(1),
                               **kwargs)
    assert not th.allclose(r_mean, r_other)
    d1 = model_rollout(model, obs0, actions, reward_fn, cost_fn, propagation="tsinf", deterministic=True,
                       generator=th.Generator().manual_seed(0))
    d2 = model_rollout(model, obs0, actions, reward_fn, cost_fn, propagation="tsinf", deterministic=True,
                       generator=th.Generator().manual_seed(1))
    th.testing.assert_close(d1, d2)


@pytest.mark.parametrize("propagation", ["tsinf", "ts1"])
def test_noise_shared_by_candidates_equals_its_expanded_layout(propagation: str) -> None:
    """``H x P x 1 x T`` noise is the same as that draw repeated for every sequence in the particle layout."""
    model, _ = _linear_ensemble(logvar=-1.0)
    g = th.Generator().manual_seed(4)
    b, n, h, p = 2, 5, 6, 2 * ENS
    obs0 = th.randn(b, OBS, generator=g)
    actions = th.rand(b, n, h, ACT, generator=g) * 2 - 1
    shared = th.randn(h, p, 1, OBS, generator=g)
    full = shared.expand(h, p, b * n, OBS).reshape(h, p * b * n, OBS)
    out = [model_rollout(model, obs0, actions, reward_fn, cost_fn, n_particles=p, propagation=propagation,
                         generator=th.Generator().manual_seed(0), noise=z) for z in (shared, full)]
    th.testing.assert_close(out[0], out[1])
    # Every candidate sees the same noise paths: identical sequences score identically.
    same = actions[:, :1].expand(b, n, h, ACT)
    ret, _ = model_rollout(model, obs0, same, reward_fn, cost_fn, n_particles=p, propagation="tsinf", noise=shared)
    th.testing.assert_close(ret, ret[:, :1].expand(b, n))
    with pytest.raises(ValueError, match="H x P x 1 x T"):
        model_rollout(model, obs0, actions, reward_fn, cost_fn, n_particles=p, noise=shared[:, :1])


def test_bad_arguments() -> None:
    model, _ = _linear_ensemble()
    obs0, actions = th.zeros(2, OBS), th.zeros(2, 3, 4, ACT)
    with pytest.raises(ValueError, match="B x N x H x A"):
        model_rollout(model, obs0, actions[0], reward_fn, cost_fn)
    with pytest.raises(ValueError, match="obs_dim"):
        model_rollout(model, th.zeros(2, 5), actions, reward_fn, cost_fn)
    with pytest.raises(ValueError, match="propagation"):
        model_rollout(model, obs0, actions, reward_fn, cost_fn, propagation="bad")
    with pytest.raises(ValueError, match="cost_aggregation"):
        model_rollout(model, obs0, actions, reward_fn, cost_fn, cost_aggregation="sum")
    with pytest.raises(ValueError, match="n_particles"):
        model_rollout(model, obs0, actions, reward_fn, cost_fn, n_particles=0)


def _noise_ensemble() -> ProbabilisticEnsemble:
    """An ensemble whose members all predict delta = sigma * noise (no dependence on state or action)."""
    model, _ = _linear_ensemble(logvar=-1.0)
    with th.no_grad():
        for e in range(1, ENS):
            model.output.weight[e] = model.output.weight[0]
            model.output.bias[e] = model.output.bias[0]
        model.output.weight.zero_()
    return model


def _particle_costs(model: ProbabilisticEnsemble, obs0: th.Tensor, actions: th.Tensor, noise: th.Tensor) -> th.Tensor:
    """The cost of every particle ``P x B x N``, each from its own one-particle rollout (the reference)."""
    return th.stack([
        model_rollout(model, obs0, actions, reward_fn, cost_fn, n_particles=1, propagation="tsinf",
                      noise=noise[:, p:p + 1])[1]
        for p in range(noise.shape[1])  # one rollout per particle: the reference, not library code
    ])


def _linear_quantile(x: th.Tensor, q: float) -> th.Tensor:
    """Linear interpolation between order statistics over the first dim, written out."""
    s = x.sort(dim=0).values
    r = (x.shape[0] - 1) * q
    lo, hi = int(r), min(int(r) + 1, x.shape[0] - 1)
    return s[lo] + (r - lo) * (s[hi] - s[lo])


@pytest.mark.parametrize("q", [0.9, 0.5, 0.25])
def test_quantile_and_mean_std_aggregation_on_known_particle_costs(q: float) -> None:
    model = _noise_ensemble()
    g = th.Generator().manual_seed(5)
    b, n, h, p = 2, 4, 3, 7
    obs0 = th.randn(b, OBS, generator=g)
    actions = th.rand(b, n, h, ACT, generator=g) * 2 - 1
    noise = th.randn(h, p, 1, OBS, generator=g)
    per_particle = _particle_costs(model, obs0, actions, noise)  # P x B x N
    assert per_particle.std(dim=0).min() > 1e-3  # the particles really differ

    def planned(aggregation: str, **kw: float) -> th.Tensor:
        return model_rollout(model, obs0, actions, reward_fn, cost_fn, n_particles=p, propagation="tsinf",
                             noise=noise, cost_aggregation=aggregation, **kw)[1]

    th.testing.assert_close(planned("mean"), per_particle.mean(dim=0))
    th.testing.assert_close(planned("quantile", cost_quantile=q), _linear_quantile(per_particle, q))
    th.testing.assert_close(planned("quantile", cost_quantile=1.0), planned("max"))
    th.testing.assert_close(planned("max"), per_particle.amax(dim=0))
    expected = per_particle.mean(dim=0) + 1.5 * per_particle.std(dim=0, unbiased=False)
    th.testing.assert_close(planned("mean_std", cost_std_weight=1.5), expected)
    th.testing.assert_close(planned("mean_std", cost_std_weight=0.0), planned("mean"))
    # An upper quantile lies between the mean (here) and the worst case.
    upper = planned("quantile", cost_quantile=0.9)
    assert (upper <= planned("max") + 1e-6).all() and (upper >= _linear_quantile(per_particle, 0.5) - 1e-6).all()


def test_aggregation_known_values_and_finite_gradients() -> None:
    costs = th.tensor([[0.0, 2.0], [1.0, 2.0], [2.0, 2.0], [3.0, 2.0], [4.0, 2.0]], requires_grad=True)  # P=5 x 2
    assert aggregate_cost(costs, "quantile", cost_quantile=0.9).tolist() == pytest.approx([3.6, 2.0])
    assert aggregate_cost(costs, "mean_std", cost_std_weight=1.0).tolist() == pytest.approx([2.0 + 2.0**0.5, 2.0])
    aggregate_cost(costs, "mean_std").sum().backward()  # the second column has no spread: sqrt'(0) must not leak
    assert costs.grad is not None and th.isfinite(costs.grad).all()
    th.testing.assert_close(costs.grad[:, 1], th.full((5,), 0.2))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(cost_aggregation="quantile", cost_quantile=0.0), "cost_quantile"),
        (dict(cost_aggregation="quantile", cost_quantile=1.5), "cost_quantile"),
        (dict(cost_aggregation="mean_std", cost_std_weight=-1.0), "cost_std_weight"),
        (dict(cost_aggregation="median"), "cost_aggregation"),
    ],
)
def test_bad_cost_aggregation_settings(kwargs: dict, match: str) -> None:
    model, _ = _linear_ensemble()
    with pytest.raises(ValueError, match=match):
        model_rollout(model, th.zeros(1, OBS), th.zeros(1, 2, 3, ACT), reward_fn, cost_fn, **kwargs)


@pytest.mark.parametrize("n_particles", [2 * ENS, ENS + 1])  # member-major blocks, and the generic layout
@pytest.mark.parametrize("shared_noise", [True, False])
def test_cost_on_the_members_mean_paths_keeps_the_return(n_particles: int, shared_noise: bool) -> None:
    """Known answers of ``cost_particles="members"``: the return is the sampled particles' (the same noise gives the
    same return as ``"sampled"``); the cost is that of one noise-free particle per member (a deterministic
    ``"tsinf"`` rollout with ``P = n_elites``), aggregated over the members."""
    model, _ = _linear_ensemble(logvar=-1.0)
    g = th.Generator().manual_seed(5)
    b, n, h = 2, 4, 6
    obs0 = th.randn(b, OBS, generator=g)
    actions = th.rand(b, n, h, ACT, generator=g) * 2 - 1
    shape = (h, n_particles, 1, OBS) if shared_noise else (h, n_particles * b * n, OBS)
    noise = th.randn(*shape, generator=g)
    for aggregation in ("mean", "max"):
        kwargs = dict(n_particles=n_particles, propagation="tsinf", noise=noise, cost_aggregation=aggregation)
        r_members, c_members = model_rollout(model, obs0, actions, reward_fn, cost_fn, cost_particles="members",
                                             **kwargs)
        r_sampled, c_sampled = model_rollout(model, obs0, actions, reward_fn, cost_fn, **kwargs)
        _, c_means = model_rollout(model, obs0, actions, reward_fn, cost_fn, n_particles=ENS, propagation="tsinf",
                                   deterministic=True, cost_aggregation=aggregation)
        th.testing.assert_close(r_members, r_sampled)
        th.testing.assert_close(c_members, c_means)
        assert not th.allclose(c_members, c_sampled)  # the sampled particles' cost carries the noise


def test_cost_on_the_members_mean_paths_without_given_noise_and_its_errors() -> None:
    model, _ = _linear_ensemble(logvar=-1.0)
    obs0, actions = th.zeros(1, OBS), th.full((1, 3, 4, ACT), 0.5)
    out = [model_rollout(model, obs0, actions, reward_fn, cost_fn, n_particles=ENS, cost_particles="members",
                         generator=th.Generator().manual_seed(s)) for s in (0, 1)]
    assert not th.allclose(out[0][0], out[1][0])  # the return's noise is drawn
    th.testing.assert_close(out[0][1], out[1][1])  # the cost's particles have none
    with pytest.raises(ValueError, match="needs propagation='tsinf'"):
        model_rollout(model, obs0, actions, reward_fn, cost_fn, propagation="ts1", cost_particles="members")
    with pytest.raises(ValueError, match="Unknown cost_particles"):
        model_rollout(model, obs0, actions, reward_fn, cost_fn, cost_particles="worst")
