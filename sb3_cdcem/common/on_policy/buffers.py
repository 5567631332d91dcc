"""Rollout buffer that also stores constraint costs, cost values and cost advantages."""

from __future__ import annotations

from collections.abc import Generator
from typing import NamedTuple

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import RolloutBuffer


class CostRolloutBufferSamples(NamedTuple):
    """A mini-batch of ``B`` transitions of a :class:`CostRolloutBuffer` (every field has leading size ``B``)."""

    observations: th.Tensor
    actions: th.Tensor
    old_values: th.Tensor
    old_log_prob: th.Tensor
    advantages: th.Tensor
    returns: th.Tensor
    old_cost_values: th.Tensor
    cost_advantages: th.Tensor
    cost_returns: th.Tensor


def discounted_gae(
    rewards: np.ndarray,
    values: np.ndarray,
    episode_starts: np.ndarray,
    last_values: np.ndarray,
    dones: np.ndarray,
    gamma: float,
    gae_lambda: float,
) -> np.ndarray:
    """Generalized advantage estimation (Schulman et al. 2016), vectorised over environments.

    :param rewards: per-step signal, shape ``T x N`` (T steps, N envs)
    :param values: value estimates of the visited states, shape ``T x N``
    :param episode_starts: 1.0 where step ``t`` starts a new episode, shape ``T x N``
    :param last_values: value estimates of the states after the last step, shape ``N``
    :param dones: whether the last step ended an episode, shape ``N``
    :param gamma: discount factor
    :param gae_lambda: GAE trade-off between bias (0) and variance (1)
    :return: the advantages, shape ``T x N``
    """
    n_steps = rewards.shape[0]
    advantages = np.zeros_like(rewards, dtype=np.float32)
    last_gae = np.zeros(rewards.shape[1], dtype=np.float32)
    for step in reversed(range(n_steps)):  # the recursion runs over time; envs are vectorised
        if step == n_steps - 1:
            next_non_terminal = 1.0 - dones.astype(np.float32)
            next_values = last_values
        else:
            next_non_terminal = 1.0 - episode_starts[step + 1]
            next_values = values[step + 1]
        delta = rewards[step] + gamma * next_values * next_non_terminal - values[step]
        last_gae = delta + gamma * gae_lambda * next_non_terminal * last_gae
        advantages[step] = last_gae
    return advantages


class CostRolloutBuffer(RolloutBuffer):
    """SB3's :class:`~stable_baselines3.common.buffers.RolloutBuffer` plus the constraint-cost channel.

    Besides SB3's fields it stores, each of shape ``n_steps x n_envs``: ``costs`` (the per-step cost
    read from ``info["cost"]``, with the truncation bootstrap added like SB3 does for rewards),
    ``cost_values`` (the cost critic's estimates), ``cost_advantages`` (GAE with its own
    ``cost_gae_lambda``) and ``cost_returns`` (``cost_advantages + cost_values``).

    :param buffer_size: number of steps per environment (``n_steps``)
    :param observation_space: observation space
    :param action_space: action space
    :param device: PyTorch device of the sampled tensors
    :param gae_lambda: GAE lambda of the reward advantages
    :param gamma: discount factor of the rewards
    :param n_envs: number of parallel environments
    :param cost_gae_lambda: GAE lambda of the cost advantages (``None``: same as ``gae_lambda``)
    :param cost_gamma: discount factor of the costs (``None``: same as ``gamma``)
    """

    costs: np.ndarray
    cost_values: np.ndarray
    cost_advantages: np.ndarray
    cost_returns: np.ndarray

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        device: th.device | str = "auto",
        gae_lambda: float = 1,
        gamma: float = 0.99,
        n_envs: int = 1,
        cost_gae_lambda: float | None = None,
        cost_gamma: float | None = None,
    ):
        if isinstance(observation_space, spaces.Dict):
            raise ValueError(
                "CostRolloutBuffer does not support Dict observation spaces. Flatten the observation, e.g. with "
                "gymnasium.wrappers.FlattenObservation."
            )
        self.cost_gae_lambda = gae_lambda if cost_gae_lambda is None else cost_gae_lambda
        self.cost_gamma = gamma if cost_gamma is None else cost_gamma
        for name, value in (("cost_gae_lambda", self.cost_gae_lambda), ("cost_gamma", self.cost_gamma)):
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"{name} must lie in [0, 1], got {value}.")
        super().__init__(buffer_size, observation_space, action_space, device, gae_lambda, gamma, n_envs)

    def reset(self) -> None:
        """Clear the buffer (SB3's fields and the cost fields)."""
        shape = (self.buffer_size, self.n_envs)
        self.costs = np.zeros(shape, dtype=np.float32)
        self.cost_values = np.zeros(shape, dtype=np.float32)
        self.cost_advantages = np.zeros(shape, dtype=np.float32)
        self.cost_returns = np.zeros(shape, dtype=np.float32)
        super().reset()

    def add(  # type: ignore[override]
        self,
        obs: np.ndarray,
        action: np.ndarray,
        reward: np.ndarray,
        episode_start: np.ndarray,
        value: th.Tensor,
        log_prob: th.Tensor,
        cost: np.ndarray | None = None,
        cost_value: th.Tensor | None = None,
    ) -> None:
        """Store one step of every environment.

        :param obs: observations, shape ``N x obs_shape``
        :param action: actions, shape ``N x action_dim``
        :param reward: rewards, shape ``N``
        :param episode_start: episode-start flags, shape ``N``
        :param value: reward value estimates, shape ``N x 1``
        :param log_prob: log-probabilities of the actions, shape ``N``
        :param cost: costs (with any truncation bootstrap added), shape ``N``
        :param cost_value: cost value estimates, shape ``N x 1``
        """
        if cost is None or cost_value is None:
            raise ValueError("CostRolloutBuffer.add needs the step's `cost` and `cost_value` as well.")
        self.costs[self.pos] = np.asarray(cost, dtype=np.float32)
        self.cost_values[self.pos] = cost_value.detach().cpu().numpy().flatten()
        super().add(obs, action, reward, episode_start, value, log_prob)

    def compute_returns_and_advantage(  # type: ignore[override]
        self, last_values: th.Tensor, dones: np.ndarray, last_cost_values: th.Tensor | None = None
    ) -> None:
        """Compute GAE advantages and lambda-returns of both the reward and the cost.

        :param last_values: reward value estimates of the states after the last step, shape ``N x 1``
        :param dones: whether the last step ended an episode, shape ``N``
        :param last_cost_values: cost value estimates of those states, shape ``N x 1``
        """
        if last_cost_values is None:
            raise ValueError("CostRolloutBuffer.compute_returns_and_advantage needs `last_cost_values` as well.")
        super().compute_returns_and_advantage(last_values, dones)
        last_c = last_cost_values.detach().cpu().numpy().flatten()
        self.cost_advantages = discounted_gae(
            self.costs, self.cost_values, self.episode_starts, last_c, dones, self.cost_gamma, self.cost_gae_lambda
        )
        self.cost_returns = self.cost_advantages + self.cost_values

    def get(self, batch_size: int | None = None) -> Generator[CostRolloutBufferSamples, None, None]:  # type: ignore[override]
        """Yield shuffled mini-batches of the whole buffer.

        :param batch_size: mini-batch size ``B`` (``None``: the whole buffer in one batch)
        :return: generator of :class:`CostRolloutBufferSamples`
        """
        assert self.full, "The rollout buffer must be full before sampling."
        indices = np.random.permutation(self.buffer_size * self.n_envs)
        if not self.generator_ready:
            for name in ("observations", "actions", "values", "log_probs", "advantages", "returns",
                         "cost_values", "cost_advantages", "cost_returns"):
                self.__dict__[name] = self.swap_and_flatten(self.__dict__[name])
            self.generator_ready = True
        if batch_size is None:
            batch_size = self.buffer_size * self.n_envs
        start = 0
        while start < self.buffer_size * self.n_envs:
            yield self._get_samples(indices[start : start + batch_size])
            start += batch_size

    def _get_samples(self, batch_inds: np.ndarray, env: object = None) -> CostRolloutBufferSamples:  # type: ignore[override]
        data = (
            self.observations[batch_inds],
            self.actions[batch_inds].astype(np.float32, copy=False),
            self.values[batch_inds].flatten(),
            self.log_probs[batch_inds].flatten(),
            self.advantages[batch_inds].flatten(),
            self.returns[batch_inds].flatten(),
            self.cost_values[batch_inds].flatten(),
            self.cost_advantages[batch_inds].flatten(),
            self.cost_returns[batch_inds].flatten(),
        )
        return CostRolloutBufferSamples(*tuple(map(self.to_torch, data)))
