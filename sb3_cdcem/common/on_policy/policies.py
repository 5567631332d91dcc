"""Actor-critic policy with a second critic for the constraint cost."""

from __future__ import annotations

from functools import partial
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule
from torch import nn


class CostActorCriticPolicy(ActorCriticPolicy):
    """SB3's :class:`~stable_baselines3.common.policies.ActorCriticPolicy` with a separate cost value network.

    The cost critic ``V_c(s)`` is its own MLP (``cost_net_arch`` hidden layers, same activation) on the
    critic's features, followed by a linear output; it is part of the policy's ``state_dict`` and so is
    saved and loaded with it. Every other argument is SB3's.

    :param observation_space: observation space
    :param action_space: action space
    :param lr_schedule: learning-rate schedule of the policy optimizer
    :param cost_net_arch: hidden layer sizes of the cost critic (``None``: the reward critic's ``vf`` sizes)
    :param args: SB3 ``ActorCriticPolicy`` positional arguments
    :param kwargs: SB3 ``ActorCriticPolicy`` keyword arguments (``net_arch``, ``activation_fn``, ...)
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        lr_schedule: Schedule,
        *args: Any,
        cost_net_arch: list[int] | None = None,
        **kwargs: Any,
    ):
        self._cost_net_arch_arg = cost_net_arch
        super().__init__(observation_space, action_space, lr_schedule, *args, **kwargs)

    @property
    def cost_net_arch(self) -> list[int]:
        """Hidden layer sizes of the cost critic."""
        if self._cost_net_arch_arg is not None:
            return list(self._cost_net_arch_arg)
        if isinstance(self.net_arch, dict):
            return list(self.net_arch.get("vf", []))
        return list(self.net_arch)

    def _build(self, lr_schedule: Schedule) -> None:
        super()._build(lr_schedule)
        layers: list[nn.Module] = []
        last = self.features_dim
        for width in self.cost_net_arch:
            layers += [nn.Linear(last, width), self.activation_fn()]
            last = width
        self.cost_mlp = nn.Sequential(*layers)
        self.cost_value_net = nn.Linear(last, 1)
        if self.ortho_init:
            self.cost_mlp.apply(partial(self.init_weights, gain=np.sqrt(2)))
            self.cost_value_net.apply(partial(self.init_weights, gain=1.0))
        # Rebuild the optimizer so that it also holds the cost critic.
        self.optimizer = self.optimizer_class(self.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs)  # type: ignore[call-arg]

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data["cost_net_arch"] = self._cost_net_arch_arg
        return data

    def _critic_features(self, obs: PyTorchObs) -> th.Tensor:
        return super(ActorCriticPolicy, self).extract_features(obs, self.vf_features_extractor)

    def predict_cost_values(self, obs: PyTorchObs) -> th.Tensor:
        """Cost value estimates ``V_c(s)``.

        :param obs: observations, shape ``B x obs_shape``
        :return: shape ``B x 1``
        """
        return self.cost_value_net(self.cost_mlp(self._critic_features(obs)))

    def forward_with_cost(
        self, obs: th.Tensor, deterministic: bool = False
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor, th.Tensor]:
        """Sample actions and evaluate both critics.

        :param obs: observations, shape ``B x obs_shape``
        :param deterministic: use the distribution's mode instead of sampling
        :return: actions ``B x action_shape``, values ``B x 1``, cost values ``B x 1``, log-probs ``B``
        """
        actions, values, log_prob = self.forward(obs, deterministic=deterministic)
        return actions, values, self.predict_cost_values(obs), log_prob

    def evaluate_actions_with_cost(
        self, obs: th.Tensor, actions: th.Tensor
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor, th.Tensor | None]:
        """Evaluate given actions under the current policy and both critics.

        :param obs: observations, shape ``B x obs_shape``
        :param actions: actions, shape ``B x action_shape`` (``B`` for Discrete)
        :return: values ``B x 1``, cost values ``B x 1``, log-probs ``B``, entropy ``B`` (or ``None``)
        """
        values, log_prob, entropy = self.evaluate_actions(obs, actions)
        return values, self.predict_cost_values(obs), log_prob, entropy

    def actor_parameters(self) -> list[nn.Parameter]:
        """The parameters of the action distribution (what CPO's natural-gradient step moves).

        With a shared features extractor its parameters (none for ``MlpPolicy``) belong to the critics.

        :return: list of parameters
        """
        params = list(self.mlp_extractor.policy_net.parameters()) + list(self.action_net.parameters())
        if isinstance(getattr(self, "log_std", None), nn.Parameter):
            params.append(self.log_std)
        if not self.share_features_extractor:
            params += list(self.pi_features_extractor.parameters())
        return params

    def critic_parameters(self) -> list[nn.Parameter]:
        """Every parameter that is not in :meth:`actor_parameters` (both critics, shared features).

        :return: list of parameters
        """
        actor_ids = {id(p) for p in self.actor_parameters()}
        return [p for p in self.parameters() if id(p) not in actor_ids]


MlpPolicy = CostActorCriticPolicy
