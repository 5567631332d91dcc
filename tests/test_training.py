"""Tests of the one mini-batch training loop (``sb3_cdcem.common.models.training``)."""

from __future__ import annotations

import pytest
import torch as th
from torch import nn

from sb3_cdcem.common.models.ensemble import ProbabilisticEnsemble
from sb3_cdcem.common.models.training import (
    BestWeights,
    bootstrap_rows,
    holdout_split,
    member_batches,
    shuffled_batches,
    train_minibatches,
)

W_TRUE = th.tensor([1.5, -2.0, 0.5])
B_TRUE = 0.3


def _regression(n: int, seed: int = 0, noise: float = 0.01) -> tuple[th.Tensor, th.Tensor]:
    """``n`` rows of ``y = x @ W_TRUE + B_TRUE + noise``: ``n x 3`` and ``n``."""
    g = th.Generator().manual_seed(seed)
    x = th.randn(n, 3, generator=g)
    return x, x @ W_TRUE + B_TRUE + noise * th.randn(n, generator=g)


def test_loop_fits_a_linear_regression() -> None:
    th.manual_seed(0)
    x, y = _regression(512)
    train_idx, val_idx = holdout_split(512, 0.25, th.Generator().manual_seed(1))
    model = nn.Linear(3, 1)
    g = th.Generator().manual_seed(2)
    batch_sizes: list[list[int]] = []

    def batches() -> list[th.Tensor]:
        out = shuffled_batches(train_idx, 50, g)
        batch_sizes.append([len(b) for b in out])
        return out

    result = train_minibatches(
        lambda rows: ((model(x[rows]).squeeze(-1) - y[rows]) ** 2).mean(),
        batches,
        th.optim.SGD(model.parameters(), lr=0.1),
        epochs=25,
    )
    assert result.epochs == 25 and not result.stopped_early and len(result.epoch_losses) == 25
    assert result.train_loss == result.epoch_losses[-1]
    assert batch_sizes[0] == [50] * 7 + [34]  # 384 training rows
    assert result.epoch_losses[-1] < 1e-3 < result.epoch_losses[0]  # noise variance 1e-4
    # The least-squares answer, within the noise.
    lstsq = th.linalg.lstsq(th.cat([x[train_idx], th.ones(384, 1)], dim=1), y[train_idx, None]).solution.squeeze(-1)
    th.testing.assert_close(model.weight.detach().squeeze(0), lstsq[:3], atol=5e-3, rtol=0)
    th.testing.assert_close(model.bias.detach(), lstsq[3:], atol=5e-3, rtol=0)
    th.testing.assert_close(lstsq, th.cat([W_TRUE, th.tensor([B_TRUE])]), atol=5e-3, rtol=0)
    with th.no_grad():
        val_mse = ((model(x[val_idx]).squeeze(-1) - y[val_idx]) ** 2).mean()
    assert val_mse < 1e-3


def test_members_fit_their_own_regressions() -> None:
    """``member_batches`` gives member ``e`` only its own rows: each member recovers its own line."""
    n, ens = 300, 3
    g = th.Generator().manual_seed(0)
    x = th.randn(ens, n, 1, generator=g)
    slopes = th.tensor([1.0, -2.0, 3.0])
    y = slopes.view(ens, 1, 1) * x  # E x n x 1
    weight = nn.Parameter(th.zeros(ens, 1, 1))
    rows = th.arange(n).expand(ens, n).clone()
    members = th.arange(ens)[:, None]

    def loss(batch: th.Tensor) -> th.Tensor:  # batch: E x b
        xb, yb = x[members, batch], y[members, batch]  # E x b x 1
        return ((th.bmm(xb, weight) - yb) ** 2).mean(dim=(1, 2)).sum()

    train_minibatches(loss, lambda: member_batches(rows, 32, g), th.optim.SGD([weight], lr=0.2), epochs=10)
    th.testing.assert_close(weight.detach().view(-1), slopes, atol=1e-3, rtol=0)


def test_batches_partition_the_rows() -> None:
    g = th.Generator().manual_seed(0)
    rows = th.arange(10, 33)
    batches = shuffled_batches(rows, 5, g)
    assert [len(b) for b in batches] == [5, 5, 5, 5, 3]
    assert th.equal(th.sort(th.cat(batches)).values, rows)
    assert not th.equal(th.cat(batches), rows)  # shuffled
    boot = bootstrap_rows(20, 4, g)
    assert boot.shape == (4, 20) and boot.min() >= 0 and boot.max() < 20
    assert not th.equal(boot[0], boot[1])
    per_member = member_batches(boot, 6, g)
    assert [tuple(b.shape) for b in per_member] == [(4, 6), (4, 6), (4, 6), (4, 2)]
    joined = th.cat(per_member, dim=1)
    assert th.equal(th.sort(joined, dim=1).values, th.sort(boot, dim=1).values)  # each member: its own rows
    assert not th.equal(joined, boot)


def test_holdout_split() -> None:
    train, val = holdout_split(100, 0.2, th.Generator().manual_seed(0))
    assert len(train) == 80 and len(val) == 20
    assert th.equal(th.sort(th.cat([train, val])).values, th.arange(100))
    train, val = holdout_split(3, 0.01)  # at least one held out
    assert len(val) == 1 and len(train) == 2
    train, val = holdout_split(2, 0.9)  # at least one left to train on
    assert len(val) == 1 and len(train) == 1
    train, val = holdout_split(5, 0.0)  # validate on the training rows
    assert th.equal(train, val) and len(train) == 5
    with pytest.raises(ValueError, match="at least 2 transitions"):
        holdout_split(1, 0.1, what="transitions")
    with pytest.raises(ValueError, match="holdout_ratio"):
        holdout_split(10, 1.0)
    with pytest.raises(ValueError, match="batch_size"):
        shuffled_batches(th.arange(4), 0)


class _Scores:
    """A validation score that reads a list of values, one per call (the baseline first)."""

    def __init__(self, values: list[list[float]]) -> None:
        self.values, self.calls = [th.tensor(v) for v in values], 0

    def __call__(self) -> th.Tensor:
        self.calls += 1
        return self.values[self.calls - 1]


def _count_epochs(best: BestWeights, epochs: int) -> int:
    """Run ``epochs`` no-op epochs (a zero loss) with ``best`` as ``after_epoch``; return the epochs run."""
    p = nn.Parameter(th.zeros(()))
    result = train_minibatches(lambda _: p * 0.0, lambda: [0], th.optim.SGD([p], lr=0.0), epochs, after_epoch=best)
    assert result.stopped_early == (result.epochs < epochs)
    return result.epochs


def test_early_stopping_after_patience() -> None:
    # Epochs 1 and 2 improve, 3 by less than the 10 % threshold, then nothing: stop after epoch 2 + 3.
    scores = _Scores([[10.0], [5.0], [4.0], [3.9], [4.0], [3.8], [9.0], [1.0]])
    best = BestWeights([th.zeros(1, 2)], scores, improvement_threshold=0.1, patience=3)
    assert _count_epochs(best, epochs=7) == 5 and scores.calls == 6
    assert best.best_score.tolist() == [4.0]
    # Without patience every epoch runs; one improving group out of two resets the count.
    scores = _Scores([[10.0, 10.0], [9.0, 11.0], [9.0, 11.0], [9.0, 5.0], [9.0, 5.0], [9.0, 5.0], [9.0, 5.0]])
    best = BestWeights([th.zeros(2, 3)], scores, patience=2)
    assert _count_epochs(best, epochs=6) == 5
    assert best.best_score.tolist() == [9.0, 5.0]
    assert _count_epochs(BestWeights([th.zeros(1)], _Scores([[1.0]] * 5)), epochs=4) == 4


def test_non_finite_scores() -> None:
    """A NaN score never improves; the first finite score after an infinite one does."""
    scores = _Scores([[float("inf"), 1.0], [float("nan"), float("nan")], [2.0, 0.5]])
    best = BestWeights([th.zeros(2)], scores, improvement_threshold=0.01)
    _count_epochs(best, epochs=2)
    assert best.best_score.tolist() == [2.0, 0.5] and best.epochs_since_update == 0


def test_best_epoch_weights_are_kept() -> None:
    """Members whose best epochs differ each get their own best weights back; the loss of the best is kept."""
    th.manual_seed(0)
    x, y = _regression(200)
    ens = 3
    weight = nn.Parameter(th.zeros(ens, 3))  # member e: a linear model without bias
    lrs = th.tensor([0.05, 0.3, 0.3])  # member 0 converges slowly; member 2 diverges after epoch 3 (below)
    optimizer = th.optim.SGD([weight], lr=1.0)

    def member_mse() -> th.Tensor:
        return ((x @ weight.T - y[:, None]) ** 2).mean(dim=0)  # E

    def loss(rows: th.Tensor) -> th.Tensor:  # each member's gradient scaled by its own learning rate
        return (lrs * ((x[rows] @ weight.T - y[rows, None]) ** 2).mean(dim=0)).sum()

    best = BestWeights([weight], member_mse)
    snapshots, scores = [weight.detach().clone()], [best.best_score.clone()]

    def after_epoch(epoch: int, train_loss: float) -> bool:
        stop = best(epoch, train_loss)
        snapshots.append(weight.detach().clone())
        scores.append(member_mse().detach())
        if epoch == 3:
            lrs[2] = 1.4  # too large: member 2's error grows from now on
        return stop

    g = th.Generator().manual_seed(0)
    train_minibatches(loss, lambda: shuffled_batches(th.arange(200), 200, g), optimizer, 12, after_epoch)
    all_scores = th.stack(scores)  # (epochs + 1) x E
    best_epoch = all_scores.argmin(dim=0)
    assert best_epoch.tolist()[0] == 12 and best_epoch.tolist()[2] == 3  # member 0 kept improving, member 2 did not
    assert member_mse()[2] > 10 * all_scores[best_epoch[2], 2]  # diverged
    best.restore()
    for e in range(ens):
        th.testing.assert_close(weight.detach()[e], snapshots[int(best_epoch[e])][e], rtol=0, atol=0)
    th.testing.assert_close(best.best_score, all_scores.min(dim=0).values, rtol=0, atol=0)


def test_loop_and_keeper_errors() -> None:
    p = nn.Parameter(th.zeros(2))
    opt = th.optim.SGD([p], lr=0.1)
    with pytest.raises(ValueError, match="no mini-batch"):
        train_minibatches(lambda b: p.sum(), lambda: [], opt, 1)
    with pytest.raises(ValueError, match="epochs"):
        train_minibatches(lambda b: p.sum(), lambda: [0], opt, 0)
    with pytest.raises(ValueError, match="K scores"):
        BestWeights([th.zeros(3, 2)], lambda: th.zeros(2))
    with pytest.raises(ValueError, match="max_epochs_since_update"):
        BestWeights([p], lambda: th.zeros(()), patience=0)
    with pytest.raises(ValueError, match="improvement_threshold"):
        BestWeights([p], lambda: th.zeros(()), improvement_threshold=-0.1)


def test_ensemble_fit_draws_in_the_documented_order() -> None:
    """The fit's random draws are the split, the bootstrap and one shuffle per epoch: seeded results stay put."""
    th.manual_seed(0)
    model = ProbabilisticEnsemble(2, 1, ensemble_size=3, n_elites=2, hidden_sizes=(8,))
    g = th.Generator().manual_seed(4)
    x = th.randn(50, 3, generator=g)
    g.manual_seed(7)
    info = model.fit(x[:, :2], x[:, 2:], x[:, :2] * 0.5, epochs=3, batch_size=16,
                     optimizer=th.optim.Adam(model.parameters(), lr=1e-3), generator=g)
    assert info["epochs"] == 3
    ref = th.Generator().manual_seed(7)
    train_idx, _ = holdout_split(50, 0.1, ref)
    rows = bootstrap_rows(len(train_idx), 3, ref)
    for _ in range(3):
        member_batches(rows, 16, ref)
    assert th.equal(g.get_state(), ref.get_state())
