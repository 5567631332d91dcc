"""Learned reward and constraint-cost models (pure torch).

Contract of a known function: a callable on torch tensors
``fn(obs: ... x O, action: ... x A, next_obs: ... x O) -> ...`` (same leading dims). Reward
callables return the per-step reward; cost callables return the per-step *expected* cost
(for the learned :class:`CostModel`, its probability of a violation).

Both models are fitted with the package's one mini-batch loop (:mod:`~sb3_cdcem.common.models.training`):
a random hold-out split, then every epoch one shuffled pass over the training rows in mini-batches.
"""

from __future__ import annotations

import numpy as np
import torch as th
from torch import nn

from sb3_cdcem.common.models.ensemble import Normalizer
from sb3_cdcem.common.models.training import holdout_split, shuffled_batches, train_minibatches
from sb3_cdcem.common.validation import check_int


def _mlp(in_size: int, hidden_sizes: tuple[int, ...], out_size: int, activation: type[nn.Module]) -> nn.Sequential:
    """An MLP ``in_size -> hidden_sizes -> out_size`` (no output activation), ``... x in_size -> ... x out_size``.

    :param in_size: input size
    :param hidden_sizes: hidden layer sizes
    :param out_size: output size
    :param activation: activation module class (after every hidden layer)
    :return: the network
    """
    layers: list[nn.Module] = []
    for hidden in hidden_sizes:
        layers += [nn.Linear(in_size, hidden), activation()]
        in_size = hidden
    layers.append(nn.Linear(in_size, out_size))
    return nn.Sequential(*layers)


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
        check_int("epochs", epochs, minimum=1)
        check_int("batch_size", batch_size, minimum=1)
        train_idx, val_idx = holdout_split(x.shape[0], holdout_ratio, generator, device)
        self.normalizer.update(x[train_idx])
        n_pos = y[train_idx].sum()
        pos_weight = (len(train_idx) - n_pos) / n_pos if balance_classes and n_pos > 0 else th.ones((), device=device)
        loss_fn = nn.BCEWithLogitsLoss(pos_weight=pos_weight.reshape(1))
        self.train()
        result = train_minibatches(
            lambda rows: loss_fn(self(x[rows]), y[rows]),  # rows: b
            lambda: shuffled_batches(train_idx, batch_size, generator),
            optimizer,
            epochs,
        )
        self.eval()
        with th.no_grad():
            pred = (self(x[val_idx]) > 0).float()
            truth = y[val_idx]
            accuracy = float((pred == truth).float().mean())
            positives = truth.sum()
            recall = float((pred * truth).sum() / positives) if positives > 0 else float("nan")
        return {"cost_model_loss": result.train_loss, "cost_model_accuracy": accuracy, "cost_model_recall": recall}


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
        """:param obs: states ``... x O``
        :param action: actions ``... x A``
        :param next_obs: next states ``... x O``
        :return: z-scored reward predictions ``... x 1``
        """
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
        check_int("epochs", epochs, minimum=1)
        check_int("batch_size", batch_size, minimum=1)
        train_idx, val_idx = holdout_split(size, holdout_ratio, generator, device)
        inputs = th.cat([o, a, n], dim=-1)  # N x (2O + A)
        self.input_normalizer.update(inputs[train_idx])
        self.target_normalizer.update(r[train_idx])
        target = self.target_normalizer.normalize(r)  # N x 1

        def loss_of(rows: th.Tensor) -> th.Tensor:
            """:param rows: row indices ``b`` :return: z-scored MSE of the mini-batch"""
            return ((self.net(self.input_normalizer.normalize(inputs[rows])) - target[rows]) ** 2).mean()

        self.train()
        result = train_minibatches(
            loss_of, lambda: shuffled_batches(train_idx, batch_size, generator), optimizer, epochs
        )
        self.eval()
        with th.no_grad():
            val_mse = float(((self(o[val_idx], a[val_idx], n[val_idx]) - r[val_idx, 0]) ** 2).mean())
        return {"reward_model_loss": result.train_loss, "reward_model_val_mse": val_mse}
