"""The one mini-batch training loop of the learned models (pure torch).

The dynamics ensemble, the cost model and the reward model are all fitted the same way:

1. :func:`holdout_split` draws a random train / held-out split of the ``N`` rows;
2. every epoch, the training rows are shuffled into mini-batches of row indices: :func:`shuffled_batches`
   (``b`` indices per batch), or :func:`member_batches` for an ensemble whose ``E`` members each train on
   their own resample (:func:`bootstrap_rows`; ``E x b`` indices per batch, one step for all members);
3. :func:`train_minibatches` steps the optimizer on each mini-batch's loss and, after each epoch, calls
   ``after_epoch``: for instance a :class:`BestWeights`, which validates, keeps the weights of the best
   epoch (per member of an ensemble) and asks to stop after ``patience`` epochs without improvement.

Random draws: one ``randperm(N)`` for the split, one ``randint`` for the bootstrap, then one draw per
epoch (``randperm`` of the training rows, or ``E`` uniform rows whose ``argsort`` shuffles each member's
resample), all from ``generator`` (the global generator when ``None``), in that order.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from typing import NamedTuple, TypeVar

import torch as th

from sb3_cdcem.common.validation import check_float, check_int

__all__ = [
    "BestWeights",
    "TrainResult",
    "bootstrap_rows",
    "holdout_split",
    "member_batches",
    "rand_device",
    "shuffled_batches",
    "train_minibatches",
]

BatchT = TypeVar("BatchT")


def rand_device(generator: th.Generator | None, device: th.device | str) -> th.device:
    """The device random numbers are drawn on: the generator's, else ``device`` (for the global generator).

    :param generator: random generator, or ``None`` for the global one
    :param device: device of the data
    :return: the device to pass to ``th.rand*``; move the draw to ``device`` afterwards
    """
    return generator.device if generator is not None else th.device(device)


def holdout_split(
    n: int,
    holdout_ratio: float,
    generator: th.Generator | None = None,
    device: th.device | str = "cpu",
    what: str = "samples",
) -> tuple[th.Tensor, th.Tensor]:
    """Random train / held-out split of ``n`` rows (one ``randperm(n)`` draw).

    ``round(n * holdout_ratio)`` rows are held out, at least one when ``holdout_ratio > 0`` and at most
    ``n - 1`` (so at least one row is left to train on).

    :param n: number of rows ``N`` (at least 2)
    :param holdout_ratio: fraction of the rows held out, in ``[0, 1)``; 0 validates on the training rows
    :param generator: random generator (``None``: the global one)
    :param device: device of the returned indices
    :param what: what a row is, for the error message (``"transitions"``)
    :return: train indices ``N - V`` and held-out indices ``V`` (the train indices when ``holdout_ratio`` is 0)
    """
    if n < 2:
        raise ValueError(f"Fitting needs at least 2 {what}, got {n}. Collect more data first.")
    check_float("holdout_ratio", holdout_ratio, 0.0, 1.0, max_inclusive=False,
                fix="Use 0 to validate on the training data.")
    n_val = min(max(int(round(n * holdout_ratio)), 1 if holdout_ratio > 0 else 0), n - 1)
    perm = th.randperm(n, generator=generator, device=rand_device(generator, device)).to(device)
    return perm[n_val:], (perm[:n_val] if n_val > 0 else perm[n_val:])


def shuffled_batches(rows: th.Tensor, batch_size: int, generator: th.Generator | None = None) -> list[th.Tensor]:
    """One epoch's mini-batches: ``rows`` in a random order (one ``randperm`` draw), cut into ``batch_size``.

    :param rows: row indices ``n`` (LongTensor) to train on
    :param batch_size: rows per mini-batch ``b`` (the last batch may be smaller)
    :param generator: random generator (``None``: the global one)
    :return: the mini-batches, each ``b`` row indices; together a permutation of ``rows``
    """
    check_int("batch_size", batch_size, minimum=1)
    order = th.randperm(rows.shape[0], generator=generator, device=rand_device(generator, rows.device))
    return list(rows[order.to(rows.device)].split(batch_size))


def bootstrap_rows(
    n: int, ensemble_size: int, generator: th.Generator | None = None, device: th.device | str = "cpu"
) -> th.Tensor:
    """A bootstrap resample of ``range(n)`` for each member of an ensemble (one ``randint`` draw).

    :param n: number of training rows ``n``
    :param ensemble_size: number of members ``E``
    :param generator: random generator (``None``: the global one)
    :param device: device of the returned indices
    :return: row indices ``E x n``, drawn uniformly with replacement
    """
    check_int("ensemble_size", ensemble_size, minimum=1)
    return th.randint(n, (ensemble_size, n), generator=generator, device=rand_device(generator, device)).to(device)


def member_batches(rows: th.Tensor, batch_size: int, generator: th.Generator | None = None) -> list[th.Tensor]:
    """One epoch's mini-batches for an ensemble: each member's rows shuffled independently (one ``E x n``
    uniform draw, argsorted), then cut along the rows into ``batch_size``.

    :param rows: each member's row indices ``E x n`` (LongTensor; e.g. :func:`bootstrap_rows`)
    :param batch_size: rows per member and mini-batch ``b`` (the last batch may be smaller)
    :param generator: random generator (``None``: the global one)
    :return: the mini-batches, each ``E x b`` (row ``e``: member ``e``'s indices)
    """
    check_int("batch_size", batch_size, minimum=1)
    if rows.ndim != 2:
        raise ValueError(f"member_batches needs E x n row indices, got shape {tuple(rows.shape)}.")
    noise = th.rand(rows.shape, generator=generator, device=rand_device(generator, rows.device))
    order = th.argsort(noise, dim=1).to(rows.device)
    return list(th.gather(rows, 1, order).split(batch_size, dim=1))


class TrainResult(NamedTuple):
    """What :func:`train_minibatches` did.

    :ivar train_loss: mean mini-batch loss of the last epoch run
    :ivar epoch_losses: mean mini-batch loss of every epoch run, in order
    :ivar epochs: number of epochs run
    :ivar stopped_early: ``after_epoch`` asked to stop before ``epochs`` were run
    """

    train_loss: float
    epoch_losses: list[float]
    epochs: int
    stopped_early: bool


def train_minibatches(
    loss_of_batch: Callable[[BatchT], th.Tensor],
    batches_of_epoch: Callable[[], Iterable[BatchT]],
    optimizer: th.optim.Optimizer,
    epochs: int,
    after_epoch: Callable[[int, float], bool] | None = None,
) -> TrainResult:
    """Mini-batch gradient descent: for each epoch, one optimizer step per mini-batch, then ``after_epoch``.

    The caller puts its module in train mode (and back in eval mode) around the call.

    :param loss_of_batch: scalar loss of one mini-batch (e.g. of row indices ``b``, or ``E x b`` for an ensemble)
    :param batches_of_epoch: called once per epoch, before its first step: that epoch's mini-batches (at least one)
    :param optimizer: optimizer over the parameters the loss depends on
    :param epochs: maximum number of epochs (``>= 1``)
    :param after_epoch: called after every epoch with the epoch (counted from 1) and its mean loss; returns
        ``True`` to stop training (e.g. a :class:`BestWeights`). ``None``: run all ``epochs``
    :return: the losses and number of epochs run
    """
    check_int("epochs", epochs, minimum=1)
    epoch_losses: list[float] = []
    stopped = False
    for epoch in range(1, epochs + 1):
        total: th.Tensor | None = None
        n_batches = 0
        for batch in batches_of_epoch():
            loss = loss_of_batch(batch)
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            total = loss.detach() if total is None else total + loss.detach()
            n_batches += 1
        if total is None:
            raise ValueError("batches_of_epoch returned no mini-batch: train_minibatches needs at least one per epoch.")
        epoch_losses.append(float(total / n_batches))
        if after_epoch is not None and after_epoch(epoch, epoch_losses[-1]):
            stopped = epoch < epochs
            break
    return TrainResult(epoch_losses[-1], epoch_losses, len(epoch_losses), stopped)


class BestWeights:
    """An ``after_epoch`` for :func:`train_minibatches`: validation, best weights and early stopping.

    ``score()`` is the validation error of the current weights (lower is better), either one scalar or one
    value per group ``K`` (the members of an ensemble: group ``k`` is slice ``k`` along the first dimension of
    every tracked tensor). It is measured once at construction (the weights before training are the
    baseline to beat) and after every epoch. A group improves when its score drops by more than
    ``improvement_threshold`` times its best score so far (or its first finite score after non-finite ones;
    a NaN score never improves); its weights are then copied into :attr:`best_params`. After ``patience``
    epochs in a row without any group improving, the call returns ``True`` (stop). :meth:`restore` copies
    the best weights back.

    :param params: the tensors to keep (trained in place), each ``K x ...`` with a per-group score
    :param score: the validation error, a scalar or ``K`` (called without gradients)
    :param improvement_threshold: relative decrease that counts as an improvement (``>= 0``)
    :param patience: epochs without improvement before asking to stop (``None``: never ask)
    :ivar best_score: the best score of each group so far, scalar or ``K``
    :ivar best_params: copies of ``params`` at each group's best epoch
    :ivar epochs_since_update: epochs since some group last improved
    """

    def __init__(
        self,
        params: Sequence[th.Tensor],
        score: Callable[[], th.Tensor],
        improvement_threshold: float = 0.0,
        patience: int | None = None,
    ) -> None:
        self.improvement_threshold = check_float("improvement_threshold", improvement_threshold, minimum=0.0)
        self.patience = None if patience is None else check_int(
            "max_epochs_since_update", patience, minimum=1, fix="Use None to train all epochs."
        )
        self.params, self.score = list(params), score
        self.best_params = [p.detach().clone() for p in self.params]
        with th.no_grad():
            self.best_score = score()
        if self.best_score.ndim > 1 or any(
            self.best_score.ndim == 1 and (p.ndim == 0 or p.shape[0] != self.best_score.shape[0]) for p in self.params
        ):
            raise ValueError(
                f"BestWeights needs a scalar score, or K scores with every tensor K x ...; got a score of shape "
                f"{tuple(self.best_score.shape)} and tensors of shapes {[tuple(p.shape) for p in self.params]}."
            )
        self.epochs_since_update = 0

    def _per_group(self, mask: th.Tensor, like: th.Tensor) -> th.Tensor:
        """:return: ``mask`` (scalar or ``K``) viewed to broadcast against ``like`` (``K x ...``)"""
        return mask.reshape(mask.shape + (1,) * (like.ndim - mask.ndim))

    def __call__(self, epoch: int, train_loss: float) -> bool:
        """Validate the current weights, keep each group's best, and say whether to stop.

        :param epoch: the epoch just run (unused)
        :param train_loss: its mean training loss (unused)
        :return: ``True`` after ``patience`` epochs without any group improving
        """
        with th.no_grad():
            score = self.score()
            improved = (self.best_score - score) > self.improvement_threshold * self.best_score
            improved |= ~th.isfinite(self.best_score) & th.isfinite(score)
            for best, param in zip(self.best_params, self.params):
                best.copy_(th.where(self._per_group(improved, param), param, best))
            self.best_score = th.where(improved, score, self.best_score)
        self.epochs_since_update = 0 if bool(improved.any()) else self.epochs_since_update + 1
        return self.patience is not None and self.epochs_since_update >= self.patience

    def restore(self) -> None:
        """Copy each group's best weights back into the tracked tensors."""
        with th.no_grad():
            for best, param in zip(self.best_params, self.params):
                param.copy_(best)
