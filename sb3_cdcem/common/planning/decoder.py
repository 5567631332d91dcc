"""Decoders from a (latent) plan to an action sequence inside the action bounds.

:class:`ActionDecoder` maps a latent plan of ``H_l`` steps to ``H`` actions (the learned
embedding of MPC-CDCEM); :class:`IdentityDecoder` plans in the full action space (plain CEM).
Both map ``z: ... x latent_dim`` to actions ``... x H x A``.
"""

from __future__ import annotations

import numpy as np
import torch as th
from torch import nn

# Squash slightly inside (-1, 1) so that float32 outputs never land exactly on a bound.
_SQUASH = 1.0 - 1e-6


def _bounds(
    action_low: np.ndarray | th.Tensor, action_high: np.ndarray | th.Tensor, action_dim: int
) -> tuple[th.Tensor, th.Tensor]:
    """Check and convert action bounds.

    :return: float32 ``low`` and ``high`` tensors of shape ``A``
    """
    low = th.as_tensor(np.asarray(action_low, dtype=np.float32)).reshape(-1)
    high = th.as_tensor(np.asarray(action_high, dtype=np.float32)).reshape(-1)
    if low.shape != (action_dim,) or high.shape != (action_dim,):
        raise ValueError(
            f"action_low and action_high must have {action_dim} entries (action_dim), got {tuple(low.shape)} "
            f"and {tuple(high.shape)}."
        )
    if not (th.isfinite(low).all() and th.isfinite(high).all() and (low < high).all()):
        raise ValueError(
            f"Action bounds must be finite with low < high, got low={low.tolist()}, high={high.tolist()}. "
            "Rescale the action space, e.g. with gymnasium.wrappers.RescaleAction."
        )
    return low, high


class ActionDecoder(nn.Module):
    """MLP decoder ``z (H_l * A) -> actions (H x A)`` squashed strictly inside the action bounds.

    ``a = center + half_range * (1 - 1e-6) * tanh(hold_gain * hold(z) + mlp(z))``, where ``hold(z)``
    holds latent step ``i`` over actions ``floor(i * H_l / H)`` (a zero-order hold of the latent plan
    read as coarse actions) and the MLP's last layer starts at zero. An untrained decoder is thus the
    coarse plan itself, every action sequence of that coarse family is reachable from the first step
    of training, and the MLP learns a residual embedding on top (with ``hold_gain=0`` it is a plain MLP,
    whose random initial image of the latent cube is a narrow set of action sequences).

    :param latent_horizon: latent plan length ``H_l``
    :param action_dim: action size ``A``
    :param horizon: planning horizon ``H`` of the decoded action sequence
    :param action_low: lower action bounds ``A``
    :param action_high: upper action bounds ``A``
    :param hidden_sizes: hidden layer sizes (paper: two layers of 256)
    :param activation: activation module class (paper: Swish = SiLU)
    """

    center: th.Tensor
    half_range: th.Tensor
    hold_index: th.Tensor

    def __init__(
        self,
        latent_horizon: int,
        action_dim: int,
        horizon: int,
        action_low: np.ndarray | th.Tensor,
        action_high: np.ndarray | th.Tensor,
        hidden_sizes: tuple[int, ...] = (256, 256),
        activation: type[nn.Module] = nn.SiLU,
        hold_gain: float = 2.0,
    ) -> None:
        super().__init__()
        if latent_horizon < 1 or action_dim < 1 or horizon < 1:
            raise ValueError(
                f"latent_horizon, action_dim and horizon must be >= 1, got {latent_horizon}, {action_dim}, {horizon}."
            )
        self.latent_horizon, self.action_dim, self.horizon = latent_horizon, action_dim, horizon
        low, high = _bounds(action_low, action_high, action_dim)
        self.register_buffer("center", (high + low) / 2)
        self.register_buffer("half_range", (high - low) / 2)
        layers: list[nn.Module] = []
        size = self.latent_dim
        for hidden in hidden_sizes:
            layers += [nn.Linear(size, hidden), activation()]
            size = hidden
        last = nn.Linear(size, horizon * action_dim)
        layers.append(last)
        self.net = nn.Sequential(*layers)
        self.hold_gain = float(hold_gain)
        if self.hold_gain:
            nn.init.zeros_(last.weight)
            nn.init.zeros_(last.bias)
        # Latent step of each action step: floor(t * H_l / H).
        self.register_buffer("hold_index", (th.arange(horizon) * latent_horizon) // horizon)

    @property
    def latent_dim(self) -> int:
        """:return: size of the flattened latent plan, ``H_l * A``"""
        return self.latent_horizon * self.action_dim

    def forward(self, z: th.Tensor) -> th.Tensor:
        """Decode latent plans.

        :param z: latent plans ``... x (H_l * A)``
        :return: actions ``... x H x A`` strictly inside the bounds
        """
        if z.shape[-1] != self.latent_dim:
            raise ValueError(f"Latent plans must end with latent_dim={self.latent_dim}, got shape {tuple(z.shape)}.")
        pre = self.net(z).reshape(*z.shape[:-1], self.horizon, self.action_dim)
        if self.hold_gain:
            coarse = z.reshape(*z.shape[:-1], self.latent_horizon, self.action_dim)
            pre = pre + self.hold_gain * coarse.index_select(-2, self.hold_index)
        return self.center + self.half_range * (_SQUASH * th.tanh(pre))


class IdentityDecoder(nn.Module):
    """Plan in the full action space: ``z (H * A) -> actions (H x A)`` clamped into the bounds.

    A straight clamp, so CEM over ``z`` behaves as plain CEM over action sequences. It has no
    parameters.

    :param latent_horizon: must be ``None`` or equal to ``horizon`` (there is no embedding)
    :param action_dim: action size ``A``
    :param horizon: planning horizon ``H``
    :param action_low: lower action bounds ``A``
    :param action_high: upper action bounds ``A``
    """

    low: th.Tensor
    high: th.Tensor

    def __init__(
        self,
        latent_horizon: int | None,
        action_dim: int,
        horizon: int,
        action_low: np.ndarray | th.Tensor,
        action_high: np.ndarray | th.Tensor,
    ) -> None:
        super().__init__()
        if action_dim < 1 or horizon < 1:
            raise ValueError(f"action_dim and horizon must be >= 1, got {action_dim}, {horizon}.")
        if latent_horizon is not None and latent_horizon != horizon:
            raise ValueError(
                f"IdentityDecoder plans the full action sequence: latent_horizon ({latent_horizon}) must equal "
                f"horizon ({horizon}) or be None. Use ActionDecoder for a shorter latent plan."
            )
        self.latent_horizon, self.action_dim, self.horizon = horizon, action_dim, horizon
        low, high = _bounds(action_low, action_high, action_dim)
        self.register_buffer("low", low)
        self.register_buffer("high", high)

    @property
    def latent_dim(self) -> int:
        """:return: ``H * A``"""
        return self.horizon * self.action_dim

    def forward(self, z: th.Tensor) -> th.Tensor:
        """Reshape flat plans to action sequences and clamp them into the bounds.

        :param z: flat plans ``... x (H * A)``
        :return: actions ``... x H x A``
        """
        if z.shape[-1] != self.latent_dim:
            raise ValueError(f"Plans must end with latent_dim={self.latent_dim}, got shape {tuple(z.shape)}.")
        actions = z.reshape(*z.shape[:-1], self.horizon, self.action_dim)
        return th.clamp(actions, self.low.to(z.dtype), self.high.to(z.dtype))
