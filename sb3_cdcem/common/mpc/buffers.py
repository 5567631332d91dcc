"""A replay buffer that also stores the per-step constraint cost (``info["cost"]``)."""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.vec_env import VecNormalize

from sb3_cdcem.common.cost_signal import costs_from_infos


class CostReplayBufferSamples(NamedTuple):
    """A batch of transitions with their constraint costs (torch tensors on the buffer's device).

    From :meth:`CostReplayBuffer.sample` and :meth:`CostReplayBuffer.all_transitions`: ``observations``
    ``B x O``, ``actions`` ``B x A``, ``next_observations`` ``B x O``, ``dones``, ``rewards``, ``costs``
    ``B x 1``. From :meth:`CostReplayBuffer.sample_windows`: the same with a time axis, ``B x L x ...``.
    ``dones`` are the terminations only (time-limit truncations are masked out when
    ``handle_timeout_termination`` is on, as in stable-baselines3).
    """

    observations: th.Tensor
    actions: th.Tensor
    next_observations: th.Tensor
    dones: th.Tensor
    rewards: th.Tensor
    costs: th.Tensor


class CostReplayBuffer(ReplayBuffer):
    """Replay buffer of stable-baselines3 that also stores ``info["cost"]`` of every step.

    Besides uniform sampling (:meth:`sample`, costs included), it samples contiguous windows of
    transitions for multi-step losses (:meth:`sample_windows`) and returns every stored transition
    for model fitting (:meth:`all_transitions`). It pickles like its parent, so
    ``save_replay_buffer`` / ``load_replay_buffer`` work.

    :param buffer_size: maximum number of transitions (over all envs)
    :param observation_space: observation space
    :param action_space: action space
    :param device: PyTorch device of the returned tensors
    :param n_envs: number of parallel environments
    :param optimize_memory_usage: must be ``False`` (the memory-saving layout is not supported)
    :param handle_timeout_termination: mask time-limit truncations out of ``dones`` (as the parent does)
    """

    costs: np.ndarray

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        device: th.device | str = "auto",
        n_envs: int = 1,
        optimize_memory_usage: bool = False,
        handle_timeout_termination: bool = True,
    ) -> None:
        if optimize_memory_usage:
            raise ValueError(
                "CostReplayBuffer does not support optimize_memory_usage=True. "
                "Pass replay_buffer_kwargs=dict(optimize_memory_usage=False) (the default)."
            )
        super().__init__(
            buffer_size,
            observation_space,
            action_space,
            device=device,
            n_envs=n_envs,
            optimize_memory_usage=False,
            handle_timeout_termination=handle_timeout_termination,
        )
        self.costs = np.zeros((self.buffer_size, self.n_envs), dtype=np.float32)

    def add(
        self,
        obs: np.ndarray,
        next_obs: np.ndarray,
        action: np.ndarray,
        reward: np.ndarray,
        done: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        """Store one VecEnv step; the cost of env ``i`` is read from ``infos[i]["cost"]``.

        :param obs: observations ``n_envs x O``
        :param next_obs: next observations ``n_envs x O``
        :param action: actions ``n_envs x A``
        :param reward: rewards ``n_envs``
        :param done: dones ``n_envs`` (terminated or truncated)
        :param infos: one info dict per env, each with a ``"cost"`` key
        :raises ValueError: when an info dict has no ``"cost"`` or it is not finite
        """
        costs = costs_from_infos(infos)
        if costs.shape[0] != self.n_envs:
            raise ValueError(f"Got {costs.shape[0]} info dicts for a buffer of n_envs={self.n_envs}.")
        # Write the cost first: the parent advances the write pointer.
        self.costs[self.pos] = costs
        super().add(obs, next_obs, action, reward, done, infos)

    def extend(
        self,
        obs: np.ndarray,
        next_obs: np.ndarray,
        action: np.ndarray,
        reward: np.ndarray,
        done: np.ndarray,
        cost: np.ndarray,
        timeout: np.ndarray,
    ) -> None:
        """Store ``R`` VecEnv steps at once, as ``R`` calls of :meth:`add` would (checked by the caller).

        When ``R`` exceeds the capacity only the last ``buffer_size`` steps stay, as with :meth:`add`.

        :param obs: observations ``R x n_envs x O``
        :param next_obs: next observations ``R x n_envs x O``
        :param action: actions ``R x n_envs x A``
        :param reward: rewards ``R x n_envs``
        :param done: dones ``R x n_envs`` (terminated or truncated)
        :param cost: costs ``R x n_envs``
        :param timeout: time-limit truncations ``R x n_envs`` (what :meth:`add` reads from
            ``info["TimeLimit.truncated"]``)
        """
        rows = int(obs.shape[0])
        if rows == 0:
            return
        keep = min(rows, self.buffer_size)
        first = rows - keep  # rows that a full pass of the ring would overwrite anyway
        idx = (self.pos + first + np.arange(keep)) % self.buffer_size
        self.observations[idx] = obs[first:].reshape((keep, self.n_envs, *self.obs_shape))
        self.next_observations[idx] = next_obs[first:].reshape((keep, self.n_envs, *self.obs_shape))
        self.actions[idx] = action[first:].reshape((keep, self.n_envs, self.action_dim))
        self.rewards[idx] = reward[first:]
        self.dones[idx] = done[first:]
        self.costs[idx] = cost[first:]
        if self.handle_timeout_termination:
            self.timeouts[idx] = timeout[first:]
        self.full = self.full or self.pos + rows >= self.buffer_size
        self.pos = (self.pos + rows) % self.buffer_size

    def sample(self, batch_size: int, env: VecNormalize | None = None) -> CostReplayBufferSamples:  # type: ignore[override]
        """Sample transitions uniformly (with their costs).

        :param batch_size: number of transitions ``B``
        :param env: VecNormalize used to normalise observations and rewards, or ``None``
        :return: samples with ``B x ...`` fields (``B x 1`` for dones, rewards and costs)
        """
        return super().sample(batch_size, env=env)  # type: ignore[return-value]

    def _get_samples(  # type: ignore[override]
        self, batch_inds: np.ndarray, env: VecNormalize | None = None
    ) -> CostReplayBufferSamples:
        """Gather transitions at ``batch_inds`` (time indices) from random envs.

        :param batch_inds: time indices ``B``
        :param env: VecNormalize used to normalise observations and rewards, or ``None``
        :return: samples with ``B x ...`` fields
        """
        env_indices = np.random.randint(0, high=self.n_envs, size=(len(batch_inds),))
        return self._gather(batch_inds, env_indices, env)

    def _gather(
        self, time_inds: np.ndarray, env_inds: np.ndarray, env: VecNormalize | None
    ) -> CostReplayBufferSamples:
        """Gather transitions at paired (time, env) indices of any (same) shape ``S``.

        :param time_inds: time indices, shape ``S``
        :param env_inds: env indices, shape ``S``
        :param env: VecNormalize used to normalise observations and rewards, or ``None``
        :return: samples with ``S x ...`` fields (``S x 1`` for dones, rewards and costs)
        """
        dones = self.dones[time_inds, env_inds] * (1.0 - self.timeouts[time_inds, env_inds])
        data = (
            self._normalize_obs(self.observations[time_inds, env_inds], env),
            self.actions[time_inds, env_inds],
            self._normalize_obs(self.next_observations[time_inds, env_inds], env),
            dones[..., None],
            self._normalize_reward(self.rewards[time_inds, env_inds][..., None], env),
            self.costs[time_inds, env_inds][..., None],
        )
        return CostReplayBufferSamples(*(self.to_torch(np.asarray(x)) for x in data))

    def _n_stored(self) -> int:
        """:return: number of stored time steps (per env)"""
        return self.buffer_size if self.full else self.pos

    def _chronological_indices(self) -> np.ndarray:
        """:return: the stored time indices, oldest first, shape ``n_stored``"""
        start = self.pos if self.full else 0
        return (start + np.arange(self._n_stored())) % self.buffer_size

    def valid_window_starts(self, length: int) -> np.ndarray:
        """Find the windows of ``length`` contiguous steps that stay inside one episode.

        A window may end with a done but holds none before its last step, and it never spans the
        write pointer (the seam between the newest and the oldest data of a full buffer).

        :param length: window length ``L >= 1``
        :return: int array ``K x 2`` of valid ``(chronological start, env index)`` pairs
        """
        if length < 1:
            raise ValueError(f"Window length must be >= 1, got {length}.")
        n = self._n_stored()
        if n < length:
            return np.zeros((0, 2), dtype=np.int64)
        ends = self.dones[self._chronological_indices()] > 0  # n x n_envs: an episode ends at this step
        # Number of episode ends in steps [s, s + L - 2] (all but the window's last step), per env.
        csum = np.concatenate([np.zeros((1, self.n_envs)), np.cumsum(ends, axis=0)], axis=0)
        starts = np.arange(n - length + 1)
        inner_ends = csum[starts + length - 1] - csum[starts]
        return np.argwhere(inner_ends == 0)

    def sample_windows(
        self, batch_size: int, length: int, env: VecNormalize | None = None
    ) -> CostReplayBufferSamples:
        """Sample contiguous windows of transitions, each within one env's episode.

        :param batch_size: number of windows ``B``
        :param length: window length ``L``
        :param env: VecNormalize used to normalise observations and rewards, or ``None``
        :return: samples with ``B x L x ...`` fields (``B x L x 1`` for dones, rewards and costs)
        :raises ValueError: when no valid window of that length exists
        """
        if batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}.")
        valid = self.valid_window_starts(length)
        if len(valid) == 0:
            raise ValueError(
                f"No window of {length} contiguous steps inside one episode is stored yet "
                f"({self._n_stored()} steps per env). Collect more data or use a shorter window."
            )
        picks = valid[np.random.randint(0, len(valid), size=batch_size)]
        chrono = picks[:, :1] + np.arange(length)[None, :]  # B x L
        time_inds = self._chronological_indices()[chrono]
        env_inds = np.broadcast_to(picks[:, 1:], (batch_size, length))
        return self._gather(time_inds, env_inds, env)

    def all_transitions(self) -> CostReplayBufferSamples:
        """Return every stored transition, unnormalised, flattened over time and envs.

        Ordered oldest first, time-major (index ``t * n_envs + e``).

        :return: samples with ``(n_stored * n_envs) x ...`` fields
        """
        chrono = self._chronological_indices()
        time_inds = np.repeat(chrono, self.n_envs)
        env_inds = np.tile(np.arange(self.n_envs), len(chrono))
        return self._gather(time_inds, env_inds, None)
