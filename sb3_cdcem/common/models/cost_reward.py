"""Learned reward and constraint-cost models (pure torch).

Contract of a known function: a callable on torch tensors
``fn(obs: ... x O, action: ... x A, next_obs: ... x O) -> ...`` (same leading dims). Reward
callables return the per-step reward; cost callables return the per-step *expected* cost
(for the learned :class:`CostModel`, its probability of a violation).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch as th
from torch import nn

from sb3_cdcem.common.models.ensemble import Normalizer


def _mlp(in_size: int, hidden_sizes: tuple[int, ...], out_size: int, activation: type[nn.Module]) -> nn.Sequential:
    """:return: an MLP ``in_size -> hidden_sizes -> out_size`` (no output activation)"""
    layers: list[nn.Module] = []
    for hidden in hidden_sizes:
        layers += [nn.Linear(in_size, hidden), activation()]
        in_size = hidden
    layers.append(nn.Linear(in_size, out_size))
    return nn.Sequential(*layers)


def _split(
    n: int, holdout_ratio: float, generator: th.Generator | None, device: th.device
) -> tuple[th.Tensor, th.Tensor]:
    """Random train / held-out split of ``n`` rows.

    :return: train indices and held-out indices (the train indices when ``holdout_ratio`` is 0)
    """
    if n < 2:
        raise ValueError(f"Fitting needs at least 2 samples, got {n}. Collect more data first.")
    if not 0.0 <= holdout_ratio < 1.0:
        raise ValueError(f"holdout_ratio must be in [0, 1), got {holdout_ratio}.")
    n_val = min(max(int(round(n * holdout_ratio)), 1 if holdout_ratio > 0 else 0), n - 1)
    rdev = generator.device if generator is not None else device
    perm = th.randperm(n, generator=generator, device=rdev).to(device)
    return perm[n_val:], (perm[:n_val] if n_val > 0 else perm[n_val:])


def _epoch_batches(n: int, batch_size: int, generator: th.Generator | None, device: th.device) -> list[th.Tensor]:
    """:return: a shuffled partition of ``range(n)`` into mini-batches of ``batch_size``"""
    if batch_size < 1:
        raise ValueError(f"batch_size must be >= 1, got {batch_size}.")
    rdev = generator.device if generator is not None else device
    return list(th.randperm(n, generator=generator, device=rdev).to(device).split(batch_size))


def _train_epochs(
    module: nn.Module,
    train_idx: th.Tensor,
    loss_of: Callable[[th.Tensor], th.Tensor],
    epochs: int,
    batch_size: int,
    optimizer: th.optim.Optimizer,
    generator: th.Generator | None,
) -> float:
    """Mini-batch training shared by the cost and reward models.

    :param module: the model (put in train mode, then back in eval mode)
    :param train_idx: row indices of the training data, ``n``
    :param loss_of: scalar loss of a mini-batch of row indices
    :param epochs: passes over the training data
    :param batch_size: mini-batch size
    :param optimizer: optimizer over the module's parameters
    :param generator: random generator for the shuffling
    :return: mean loss of the last epoch
    """
    module.train()
    epoch_loss = float("nan")
    for _ in range(epochs):
        total = th.zeros((), device=train_idx.device)
        batches = _epoch_batches(len(train_idx), batch_size, generator, train_idx.device)
        for batch in batches:
            loss = loss_of(train_idx[batch])
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            total = total + loss.detach()
        epoch_loss = float(total / len(batches))
    module.eval()
    return epoch_loss


class CostModel(nn.Module):
    """Classifier of a constraint violation (``cost > 0``) from the next state.

    Inputs are z-scored with the training data's statistics. Training uses a class-balanced
    binary cross-entropy (``pos_weight = negatives / positives``) because violations are rare, so
    :meth:`probability` is the violation probability under balanced classes: it over-estimates
    rare violations, which errs on the safe side when planning.

    :param obs_dim: observation size ``O``
    :param hidden_sizes: hidden layer sizes (paper: two layers of 128)
    :param activation: activation module class (paper: ReLU)
    :param device: PyTorch device
    """

    def __init__(
        self,
        obs_dim: int,
        hidden_sizes: tuple[int, ...] = (128, 128),
        activation: type[nn.Module] = nn.ReLU,
        device: th.device | str = "cpu",
    ) -> None:
        super().__init__()
        if obs_dim < 1:
            raise ValueError(f"obs_dim must be >= 1, got {obs_dim}.")
        self.obs_dim = obs_dim
        self.normalizer = Normalizer(obs_dim, device=device)
        self.net = _mlp(obs_dim, hidden_sizes, 1, activation).to(device)

    @property
    def device(self) -> th.device:
        """:return: the device of the parameters"""
        return self.normalizer.mean.device

    def forward(self, next_obs: th.Tensor) -> th.Tensor:
        """:param next_obs: next states ``... x O`` :return: violation logits ``...``"""
        return self.net(self.normalizer.normalize(next_obs)).squeeze(-1)

    def probability(self, next_obs: th.Tensor) -> th.Tensor:
        """:param next_obs: next states ``... x O`` :return: violation probabilities ``...`` in ``(0, 1)``"""
        return th.sigmoid(self(next_obs))

    def fit(
        self,
        next_obs: np.ndarray | th.Tensor,
        costs: np.ndarray | th.Tensor,
        epochs: int,
        batch_size: int,
        optimizer: th.optim.Optimizer,
        generator: th.Generator | None = None,
        holdout_ratio: float = 0.1,
        balance_classes: bool = True,
    ) -> dict[str, float]:
        """Fit the classifier on ``(next_obs, cost > 0)`` pairs.

        :param next_obs: next states ``N x O``
        :param costs: per-step costs ``N`` (or ``N x 1``); a violation is ``cost > 0``
        :param epochs: passes over the training data
        :param batch_size: mini-batch size
        :param optimizer: optimizer over this module's parameters (paper: Adam 1e-3)
        :param generator: random generator for the split and shuffling
        :param holdout_ratio: fraction held out for the metrics (0: measure on the training data)
        :param balance_classes: weight violations by ``negatives / positives`` in the loss
        :return: ``cost_model_loss`` (mean training loss of the last epoch), ``cost_model_accuracy`` and
            ``cost_model_recall`` (share of held-out violations detected; NaN without any)
        """
        device = self.device
        x = th.as_tensor(next_obs, dtype=th.float32, device=device)
        y = (th.as_tensor(costs, dtype=th.float32, device=device).reshape(-1) > 0).float()
        if x.ndim != 2 or x.shape[1] != self.obs_dim or y.shape[0] != x.shape[0]:
            raise ValueError(
                f"CostModel.fit needs next_obs N x {self.obs_dim} and costs N, got {tuple(x.shape)}, {tuple(y.shape)}."
            )
        if epochs < 1:
            raise ValueError(f"epochs must be >= 1, got {epochs}.")
        train_idx, val_idx = _split(x.shape[0], holdout_ratio, generator, device)
        self.normalizer.update(x[train_idx])
        n_pos = y[train_idx].sum()
        pos_weight = (len(train_idx) - n_pos) / n_pos if balance_classes and n_pos > 0 else th.ones((), device=device)
        loss_fn = nn.BCEWithLogitsLoss(pos_weight=pos_weight.reshape(1))
        epoch_loss = _train_epochs(
            self, train_idx, lambda rows: loss_fn(self(x[rows]), y[rows]), epochs, batch_size, optimizer, generator
        )
        with th.no_grad():
            pred = (self(x[val_idx]) > 0).float()
            truth = y[val_idx]
            accuracy = float((pred == truth).float().mean())
            positives = truth.sum()
            recall = float((pred * truth).sum() / positives) if positives > 0 else float("nan")
        return {"cost_model_loss": epoch_loss, "cost_model_accuracy": accuracy, "cost_model_recall": recall}


class RewardModel(nn.Module):
    """MLP regressor of the reward from ``(obs, action, next_obs)``.

    Inputs and targets are z-scored with the training data's statistics; :meth:`forward` returns
    original units.

    :param obs_dim: observation size ``O``
    :param action_dim: action size ``A``
    :param hidden_sizes: hidden layer sizes
    :param activation: activation module class
    :param device: PyTorch device
    """

    def __init__(
        self,
        obs_dim: int,
        action_dim: int,
        hidden_sizes: tuple[int, ...] = (128, 128),
        activation: type[nn.Module] = nn.ReLU,
        device: th.device | str = "cpu",
    ) -> None:
        super().__init__()
        if obs_dim < 1 or action_dim < 1:
            raise ValueError(f"obs_dim and action_dim must be >= 1, got {obs_dim}, {action_dim}.")
        self.obs_dim, self.action_dim = obs_dim, action_dim
        self.input_normalizer = Normalizer(2 * obs_dim + action_dim, device=device)
        self.target_normalizer = Normalizer(1, device=device)
        self.net = _mlp(2 * obs_dim + action_dim, hidden_sizes, 1, activation).to(device)

    @property
    def device(self) -> th.device:
        """:return: the device of the parameters"""
        return self.target_normalizer.mean.device

    def _normalized(self, obs: th.Tensor, action: th.Tensor, next_obs: th.Tensor) -> th.Tensor:
        """:return: z-scored reward predictions ``... x 1``"""
        return self.net(self.input_normalizer.normalize(th.cat([obs, action, next_obs], dim=-1)))

    def forward(self, obs: th.Tensor, action: th.Tensor, next_obs: th.Tensor) -> th.Tensor:
        """Predict rewards.

        :param obs: states ``... x O``
        :param action: actions ``... x A``
        :param next_obs: next states ``... x O``
        :return: rewards ``...``
        """
        return self.target_normalizer.denormalize(self._normalized(obs, action, next_obs)).squeeze(-1)

    def fit(
        self,
        obs: np.ndarray | th.Tensor,
        action: np.ndarray | th.Tensor,
        next_obs: np.ndarray | th.Tensor,
        rewards: np.ndarray | th.Tensor,
        epochs: int,
        batch_size: int,
        optimizer: th.optim.Optimizer,
        generator: th.Generator | None = None,
        holdout_ratio: float = 0.1,
    ) -> dict[str, float]:
        """Fit by mean squared error on z-scored rewards.

        :param obs: states ``N x O``
        :param action: actions ``N x A``
        :param next_obs: next states ``N x O``
        :param rewards: rewards ``N`` (or ``N x 1``)
        :param epochs: passes over the training data
        :param batch_size: mini-batch size
        :param optimizer: optimizer over this module's parameters
        :param generator: random generator for the split and shuffling
        :param holdout_ratio: fraction held out for validation (0: measure on the training data)
        :return: ``reward_model_loss`` (z-scored training MSE of the last epoch) and ``reward_model_val_mse``
            (held-out MSE in reward units)
        """
        device = self.device
        o, a, n = (th.as_tensor(v, dtype=th.float32, device=device) for v in (obs, action, next_obs))
        r = th.as_tensor(rewards, dtype=th.float32, device=device).reshape(-1, 1)
        size = o.shape[0]
        if (
            o.shape != (size, self.obs_dim)
            or n.shape != (size, self.obs_dim)
            or a.shape != (size, self.action_dim)
            or r.shape[0] != size
        ):
            raise ValueError(
                f"RewardModel.fit needs obs N x {self.obs_dim}, action N x {self.action_dim}, next_obs N x "
                f"{self.obs_dim}, rewards N; got {tuple(o.shape)}, {tuple(a.shape)}, {tuple(n.shape)}, "
                f"{tuple(r.shape)}."
            )
        if epochs < 1:
            raise ValueError(f"epochs must be >= 1, got {epochs}.")
        train_idx, val_idx = _split(size, holdout_ratio, generator, device)
        inputs = th.cat([o, a, n], dim=-1)
        self.input_normalizer.update(inputs[train_idx])
        self.target_normalizer.update(r[train_idx])
        target = self.target_normalizer.normalize(r)
        def loss_of(rows: th.Tensor) -> th.Tensor:
            return ((self.net(self.input_normalizer.normalize(inputs[rows])) - target[rows]) ** 2).mean()

        epoch_loss = _train_epochs(self, train_idx, loss_of, epochs, batch_size, optimizer, generator)
        with th.no_grad():
            val_mse = float(((self(o[val_idx], a[val_idx], n[val_idx]) - r[val_idx, 0]) ** 2).mean())
        return {"reward_model_loss": epoch_loss, "reward_model_val_mse": val_mse}
