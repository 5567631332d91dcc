"""Tests of the PETS-style probabilistic ensemble."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th

from sb3_cdcem.common.models.ensemble import EnsembleLinear, Normalizer, ProbabilisticEnsemble

A_MAT = th.tensor([[0.9, 0.1, 0.0], [0.0, 0.8, 0.2], [-0.1, 0.0, 0.95]])
B_MAT = th.tensor([[0.5, 0.0], [0.0, 0.3], [0.2, -0.4]])


def _linear_data(n: int, seed: int = 0, noise: float = 0.01) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
    g = th.Generator().manual_seed(seed)
    obs = th.randn(n, 3, generator=g) * 2.0 + 1.0
    act = th.rand(n, 2, generator=g) * 2 - 1
    nxt = obs @ A_MAT.T + act @ B_MAT.T + noise * th.randn(n, 3, generator=g)
    return obs, act, nxt


@pytest.fixture(scope="module")
def fitted() -> tuple[ProbabilisticEnsemble, dict[str, float]]:
    th.manual_seed(0)
    model = ProbabilisticEnsemble(3, 2, ensemble_size=7, n_elites=5)
    obs, act, nxt = _linear_data(2000)
    opt = th.optim.Adam(model.parameters(), lr=3e-3)
    info = model.fit(obs, act, nxt, epochs=40, batch_size=128, optimizer=opt, generator=th.Generator().manual_seed(1))
    return model, info


def test_fit_linear_system(fitted: tuple[ProbabilisticEnsemble, dict[str, float]]) -> None:
    model, info = fitted
    assert set(info) >= {"train_loss", "val_mse", "epochs"} and info["epochs"] == 40
    assert info["val_mse"] < 0.02  # z-scored: 1.0 would be predicting the mean delta
    obs, act, nxt = _linear_data(500, seed=7)
    with th.no_grad():
        mean, logvar = model(obs, act)
    assert mean.shape == (7, 500, 3) and logvar.shape == (7, 500, 3)
    err = ((obs + mean[model.elite_idx] - nxt) ** 2).mean()
    assert err < 0.02 * ((nxt - obs - (nxt - obs).mean(0)) ** 2).mean()
    # The learned log-variance stays inside its (learned) bounds; the noise level is found roughly.
    z_logvar = logvar - 2 * th.log(model.target_normalizer.std)  # the bounds apply in z-scored units
    assert th.all(z_logvar >= model.min_logvar - 1e-5) and th.all(z_logvar <= model.max_logvar + 1e-5)
    assert th.exp(0.5 * logvar[model.elite_idx]).median() < 0.1
    # Normaliser statistics are in the state dict.
    state = model.state_dict()
    assert "input_normalizer.mean" in state and "target_normalizer.std" in state and "elite_idx" in state
    clone = ProbabilisticEnsemble(3, 2)
    clone.load_state_dict(state)
    with th.no_grad():
        th.testing.assert_close(clone(obs, act)[0], mean)


def test_elites_are_the_best_members() -> None:
    th.manual_seed(0)
    model = ProbabilisticEnsemble(3, 2, ensemble_size=6, n_elites=3, hidden_sizes=(32,))
    with th.no_grad():  # make members 0, 2 and 4 terrible: their output weights are huge
        model.output.weight[[0, 2, 4]] *= 100.0
    obs, act, nxt = _linear_data(300)
    opt = th.optim.SGD(model.parameters(), lr=0.0)  # no learning: elites depend on the weights above
    model.fit(obs, act, nxt, epochs=1, batch_size=64, optimizer=opt)
    assert model.elite_idx.tolist() == [1, 3, 5]
    assert th.equal(model.elite_idx, th.sort(th.argsort(model.member_val_mse)[:3]).values)


def test_best_weights_restored_and_early_stopping() -> None:
    th.manual_seed(0)
    model = ProbabilisticEnsemble(3, 2, ensemble_size=3, n_elites=2, hidden_sizes=(32,))
    obs, act, nxt = _linear_data(400)
    opt = th.optim.Adam(model.parameters(), lr=1e-2)
    model.fit(obs, act, nxt, epochs=10, batch_size=64, optimizer=opt)
    good = {k: v.clone() for k, v in model.state_dict().items()}
    best = model.member_val_mse.clone()
    # A huge learning rate destroys the weights; the best epoch's weights must come back, early stop after 2.
    for group in opt.param_groups:
        group["lr"] = 1e3
    info = model.fit(obs, act, nxt, epochs=50, batch_size=64, optimizer=opt, max_epochs_since_update=2,
                     improvement_threshold=0.0)
    assert info["epochs"] < 50
    assert model.member_val_mse.max() < 1.0 and th.isfinite(model.member_val_mse).all()
    assert model.member_val_mse.max() <= best.max() * 5  # not the diverged weights
    assert set(good) == set(model.state_dict())


def test_batched_members_match_reference() -> None:
    th.manual_seed(0)
    model = ProbabilisticEnsemble(3, 2, ensemble_size=4, n_elites=2, hidden_sizes=(16, 8))
    model.input_normalizer.update(th.randn(50, 5) * 3 + 1)
    model.target_normalizer.update(th.randn(50, 3) * 0.5)
    obs, act = th.randn(4, 10, 3), th.randn(4, 10, 2)
    mean, logvar = model(obs, act)
    for e in range(4):  # reference: one member at a time, with plain matmuls
        h = model.input_normalizer.normalize(th.cat([obs[e], act[e]], -1))
        for layer in model.hidden:
            h = th.relu(h @ layer.weight[e] + layer.bias[e])
        out = h @ model.output.weight[e] + model.output.bias[e]
        raw = out[:, 3:]
        lv = model.max_logvar - th.nn.functional.softplus(model.max_logvar - raw)
        lv = model.min_logvar + th.nn.functional.softplus(lv - model.min_logvar)
        std = model.target_normalizer.std
        th.testing.assert_close(mean[e], out[:, :3] * std + model.target_normalizer.mean)
        th.testing.assert_close(logvar[e], lv + 2 * th.log(std))
    layer = EnsembleLinear(3, 4, 2)
    x = th.randn(2, 5, 4)
    th.testing.assert_close(layer(x, th.tensor([2, 0])), th.stack([x[0] @ layer.weight[2] + layer.bias[2],
                                                                 x[1] @ layer.weight[0] + layer.bias[0]]))


def _member_outputs(model: ProbabilisticEnsemble, obs: th.Tensor, act: th.Tensor) -> th.Tensor:
    """Deterministic next state under each elite: ``n_elites x M x O``."""
    mean, _ = model(obs, act)
    return obs + mean[model.elite_idx]


def test_propagation_modes(fitted: tuple[ProbabilisticEnsemble, dict[str, float]]) -> None:
    model, _ = fitted
    m = 20
    obs = th.randn(m, 3)
    act = th.rand(m, 2) * 2 - 1
    per_member = _member_outputs(model, obs, act).detach()  # 5 x M x O
    g = th.Generator().manual_seed(0)
    # tsinf, member-major blocks: particle m uses elite m // 4.
    out = model.step(obs, act, "tsinf", deterministic=True)
    assert out.shape == (m, 3)
    th.testing.assert_close(out, per_member[th.arange(m) // 4, th.arange(m)])
    # tsinf with explicit (arbitrary, unequal) member assignment uses the grouped path.
    idx = th.tensor([4, 0, 0, 1, 3, 3, 3, 2, 0, 4, 1, 1, 1, 1, 0, 2, 2, 3, 4, 0])
    out = model.step(obs, act, "tsinf", member_idx=idx, deterministic=True)
    th.testing.assert_close(out, per_member[idx, th.arange(m)])
    # ts1: every particle matches one elite's prediction; the choice changes between calls.
    choices = []
    for mm in (m, 19):  # divisible (permutation) and not (uniform draws)
        for _ in range(2):
            out = model.step(obs[:mm], act[:mm], "ts1", generator=g, deterministic=True)
            dist = (out.unsqueeze(0) - per_member[:, :mm]).abs().amax(-1)  # 5 x mm
            assert (dist.min(0).values < 1e-5).all()
            choices.append(dist.argmin(0))
    assert not th.equal(choices[0], choices[1]) and not th.equal(choices[2], choices[3])
    assert th.bincount(choices[0], minlength=5).tolist() == [4] * 5  # equal groups by permutation
    # expectation: mean of the elites' means.
    out = model.step(obs, act, "expectation", deterministic=True)
    th.testing.assert_close(out, per_member.mean(0))
    # Stochastic steps: noise with the predicted std, reproducible with a generator.
    big_obs, big_act = obs[:1].expand(5000, 3), act[:1].expand(5000, 2)
    s1 = model.step(big_obs, big_act, "tsinf", generator=th.Generator().manual_seed(3))
    s2 = model.step(big_obs, big_act, "tsinf", generator=th.Generator().manual_seed(3))
    th.testing.assert_close(s1, s2)
    mean, logvar = model(obs[:1], act[:1])
    std = th.exp(0.5 * logvar[model.elite_idx[0], 0]).detach()
    th.testing.assert_close(s1[:1000].std(0), std, rtol=0.15, atol=0)


def test_step_gradients_and_errors(fitted: tuple[ProbabilisticEnsemble, dict[str, float]]) -> None:
    model, _ = fitted
    obs = th.randn(10, 3, requires_grad=True)
    act = th.zeros(10, 2, requires_grad=True)
    for prop in ("ts1", "tsinf", "expectation"):
        obs.grad, act.grad = None, None
        out = model.step(obs, act, prop, generator=th.Generator().manual_seed(0))
        out.sum().backward()
        assert act.grad is not None and th.isfinite(act.grad).all() and act.grad.abs().sum() > 0
        assert obs.grad is not None and obs.grad.abs().sum() > 0
    # The grouped path passes gradients too; and for the linear system d next / d action ~ B.
    act2 = th.zeros(53, 2, requires_grad=True)
    obs2 = th.randn(53, 3, generator=th.Generator().manual_seed(5)) * 2 + 1
    out = model.step(obs2, act2, "tsinf", member_idx=th.arange(53) % 5, deterministic=True)
    out[:, 0].sum().backward()
    th.testing.assert_close(act2.grad.mean(0), B_MAT[0], atol=0.05, rtol=0)
    with pytest.raises(ValueError, match="divisible"):
        model.step(obs[:7], act[:7], "tsinf")
    with pytest.raises(ValueError, match="propagation"):
        model.step(obs, act, "ts2")
    with pytest.raises(ValueError, match="member_idx"):
        model.step(obs, act, "tsinf", member_idx=th.zeros(3, dtype=th.long))
    with pytest.raises(ValueError, match="n_elites"):
        ProbabilisticEnsemble(3, 2, ensemble_size=3, n_elites=4)
    with pytest.raises(ValueError, match="fit needs"):
        model.fit(th.zeros(5, 4), th.zeros(5, 2), th.zeros(5, 3), 1, 2, th.optim.SGD(model.parameters(), lr=0))


def test_normalizer() -> None:
    norm = Normalizer(2)
    data = th.tensor([[1.0, 5.0], [3.0, 5.0]])
    norm.update(data)
    th.testing.assert_close(norm.mean, th.tensor([2.0, 5.0]))
    th.testing.assert_close(norm.std, th.tensor([1.0, 1.0]))  # constant feature -> std 1
    x = th.randn(4, 3, 2)
    th.testing.assert_close(norm.denormalize(norm.normalize(x)), x)
    with pytest.raises(ValueError, match="Normalizer"):
        norm.update(th.zeros(3, 5))


def test_numpy_inputs_and_no_holdout() -> None:
    model = ProbabilisticEnsemble(3, 2, ensemble_size=2, n_elites=1, hidden_sizes=(8,))
    obs, act, nxt = (x.numpy() for x in _linear_data(50))
    info = model.fit(obs, act, nxt, epochs=2, batch_size=16, holdout_ratio=0.0,
                     optimizer=th.optim.Adam(model.parameters(), lr=1e-3))
    assert np.isfinite(info["train_loss"]) and np.isfinite(info["val_mse"])


@pytest.mark.parametrize("hidden", [(16, 16), ()])
def test_folded_forward_matches_reference(hidden: tuple[int, ...]) -> None:
    """The planner's fast path (normalisers folded into the weights) computes the same function."""
    th.manual_seed(3)
    model = ProbabilisticEnsemble(3, 2, ensemble_size=4, n_elites=2, hidden_sizes=hidden).double()
    obs, act, nxt = (t.double() for t in _linear_data(300))
    model.input_normalizer.update(th.cat([obs, act], dim=-1))
    model.target_normalizer.update(nxt - obs)
    members = th.tensor([3, 1])
    model.elite_idx.copy_(members)  # fold_weights() folds the elites
    o, a = obs[:100].reshape(2, 50, 3), act[:100].reshape(2, 50, 2)
    ref_mean, ref_logvar = model._to_original(*model.forward_normalized(model._inputs(o, a), members))
    mean, std = model._forward_folded(o, a, model.fold_weights())
    assert th.allclose(mean, ref_mean, atol=1e-10)
    assert th.allclose(std, th.exp(0.5 * ref_logvar), atol=1e-10)
    with th.no_grad():  # the in-place variant
        mean, std = model._forward_folded(o, a, model.fold_weights())
    assert th.allclose(mean, ref_mean, atol=1e-10)
    assert th.allclose(std, th.exp(0.5 * ref_logvar), atol=1e-10)
    # Saturated raw log-variances stay finite, with finite gradients.
    model.output.bias.data[..., 3:] = -1e4
    mean, std = model._forward_folded(o, a, model.fold_weights())
    std.sum().backward()
    assert th.isfinite(std).all() and th.isfinite(model.output.bias.grad).all()
    assert th.allclose(std, th.exp(0.5 * model.min_logvar.detach()) * model.target_normalizer.std, rtol=1e-6)
