"""What PPO-Lagrangian and CPO share: cost-aware rollouts, episodic-cost tracking, the multiplier, saving."""

from __future__ import annotations

import math
from collections import deque
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
from stable_baselines3.common.utils import obs_as_tensor, safe_mean
from stable_baselines3.common.vec_env import VecEnv

from sb3_cdcem.common.cost_signal import costs_from_infos
from sb3_cdcem.common.on_policy.buffers import CostRolloutBuffer
from sb3_cdcem.common.on_policy.lagrange import LagrangeMultiplier
from sb3_cdcem.common.on_policy.policies import CostActorCriticPolicy


def check_cost_limit(cost_limit: float) -> float:
    """Validate a per-episode cost budget.

    :param cost_limit: the budget
    :return: the budget as a float
    """
    if not isinstance(cost_limit, (int, float)) or not math.isfinite(cost_limit) or cost_limit < 0:
        raise ValueError(
            f"cost_limit must be a finite number >= 0 (the budget on the expected episodic cost), got {cost_limit!r}."
        )
    return float(cost_limit)


class ConstrainedOnPolicyMixin:
    """Mixin for :class:`~stable_baselines3.common.on_policy_algorithm.OnPolicyAlgorithm` subclasses.

    It replaces SB3's ``collect_rollouts`` with one that reads ``info["cost"]`` (through
    :func:`sb3_cdcem.common.cost_signal.costs_from_infos`), evaluates the cost critic, bootstraps both critics
    on truncation, keeps per-env running episode costs (``ep_cost_buffer`` holds the cost sums of the last
    ``stats_window_size`` finished episodes) and logs ``rollout/ep_cost_mean``. The subclass calls
    :meth:`_init_constraint` before ``_setup_model``.
    """

    #: whether the algorithm learns a :class:`LagrangeMultiplier` (saved and loaded with it)
    uses_lagrange_multiplier: bool = True

    # Provided by OnPolicyAlgorithm:
    policy: CostActorCriticPolicy
    rollout_buffer: CostRolloutBuffer
    observation_space: spaces.Space
    action_space: spaces.Space
    n_envs: int
    n_steps: int
    gamma: float
    num_timesteps: int
    _last_obs: Any
    _last_episode_starts: Any
    _stats_window_size: int
    ep_info_buffer: deque | None
    env: VecEnv | None
    use_sde: bool
    sde_sample_freq: int
    logger: Any
    device: th.device
    rollout_buffer_class: type[RolloutBuffer] | None
    rollout_buffer_kwargs: dict[str, Any]

    def _init_constraint(
        self,
        cost_limit: float,
        cost_gamma: float | None,
        cost_gae_lambda: float | None,
        expected_episode_length: int | None,
        lagrange_kwargs: dict[str, Any] | None,
    ) -> None:
        self.cost_limit = check_cost_limit(cost_limit)
        self.cost_gamma = self.gamma if cost_gamma is None else float(cost_gamma)
        self.cost_gae_lambda = cost_gae_lambda
        if expected_episode_length is not None and expected_episode_length < 1:
            raise ValueError(f"expected_episode_length must be a positive int or None, got {expected_episode_length}.")
        self.expected_episode_length = expected_episode_length
        self.lagrange_kwargs = dict(lagrange_kwargs or {})
        if "cost_limit" in self.lagrange_kwargs:
            raise ValueError("Pass cost_limit to the algorithm, not inside lagrange_kwargs.")
        if isinstance(self.observation_space, spaces.Dict):
            raise ValueError(
                f"{type(self).__name__} does not support Dict observation spaces; flatten them with "
                "gymnasium.wrappers.FlattenObservation."
            )
        if self.rollout_buffer_class is None:
            self.rollout_buffer_class = CostRolloutBuffer
        elif not issubclass(self.rollout_buffer_class, CostRolloutBuffer):
            raise ValueError(
                f"rollout_buffer_class must be a subclass of CostRolloutBuffer, got {self.rollout_buffer_class}."
            )
        self.rollout_buffer_kwargs = {"cost_gae_lambda": cost_gae_lambda, "cost_gamma": self.cost_gamma,
                                      **self.rollout_buffer_kwargs}
        self.ep_cost_buffer: deque[float] = deque(maxlen=self._stats_window_size)
        self._episode_costs = np.zeros(getattr(self, "n_envs", 1), dtype=np.float64)
        self._rollout_episode_costs: list[float] = []
        self._rollout_step_cost_mean = 0.0

    def _setup_constraint(self) -> None:
        """Build the multiplier; call from ``_setup_model`` (also run by ``load``)."""
        if self.uses_lagrange_multiplier:
            self.lagrange = LagrangeMultiplier(self.cost_limit, **self.lagrange_kwargs)
        if not isinstance(self.policy, CostActorCriticPolicy):
            raise ValueError(
                f"{type(self).__name__} needs a CostActorCriticPolicy (a policy with a cost critic), "
                f"got {type(self.policy).__name__}; use policy='MlpPolicy'."
            )

    # ------------------------------------------------------------------ episodic cost

    def _episode_length_estimate(self) -> float:
        """Expected episode length used when no episode finished during a rollout.

        :return: ``expected_episode_length`` if given, else the mean length of the Monitor-recorded
            episodes, else the env spec's ``max_episode_steps``, else ``n_steps``
        """
        if self.expected_episode_length is not None:
            return float(self.expected_episode_length)
        if self.ep_info_buffer:
            return float(safe_mean([info["l"] for info in self.ep_info_buffer]))
        if self.env is not None:
            try:
                spec = self.env.get_attr("spec", [0])[0]
            except (AttributeError, IndexError):
                spec = None
            if spec is not None and getattr(spec, "max_episode_steps", None):
                return float(spec.max_episode_steps)
        return float(self.n_steps)

    def rollout_episode_cost(self) -> float:
        """The episodic cost ``J_c`` of the latest rollout that drives the multiplier / CPO's constraint.

        The mean cost sum of the episodes that finished during the rollout; when none finished, the rollout's
        mean per-step cost times :meth:`_episode_length_estimate`.

        :return: the estimate of ``J_c``
        """
        if self._rollout_episode_costs:
            return float(np.mean(self._rollout_episode_costs))
        return self._rollout_step_cost_mean * self._episode_length_estimate()

    # ------------------------------------------------------------------ rollouts

    def collect_rollouts(
        self,
        env: VecEnv,
        callback: BaseCallback,
        rollout_buffer: RolloutBuffer,
        n_rollout_steps: int,
    ) -> bool:
        """Collect ``n_rollout_steps`` steps per env into a :class:`CostRolloutBuffer`.

        :param env: the training VecEnv
        :param callback: SB3 callback
        :param rollout_buffer: the buffer to fill (a :class:`CostRolloutBuffer`)
        :param n_rollout_steps: steps per env
        :return: False when a callback stopped the rollout
        """
        assert self._last_obs is not None, "No previous observation was provided"
        assert isinstance(rollout_buffer, CostRolloutBuffer)
        if self._episode_costs.shape != (env.num_envs,):
            self._episode_costs = np.zeros(env.num_envs, dtype=np.float64)
        self.policy.set_training_mode(False)
        n_steps = 0
        rollout_buffer.reset()
        self._rollout_episode_costs = []
        step_cost_sum = 0.0
        if self.use_sde:
            self.policy.reset_noise(env.num_envs)
        callback.on_rollout_start()

        while n_steps < n_rollout_steps:
            if self.use_sde and self.sde_sample_freq > 0 and n_steps % self.sde_sample_freq == 0:
                self.policy.reset_noise(env.num_envs)
            with th.no_grad():
                obs_tensor = obs_as_tensor(self._last_obs, self.device)
                actions_t, values, cost_values, log_probs = self.policy.forward_with_cost(obs_tensor)  # type: ignore[arg-type]
            actions = actions_t.cpu().numpy()
            clipped_actions = actions
            if isinstance(self.action_space, spaces.Box):
                if self.policy.squash_output:
                    clipped_actions = self.policy.unscale_action(clipped_actions)
                else:
                    clipped_actions = np.clip(actions, self.action_space.low, self.action_space.high)

            new_obs, rewards, dones, infos = env.step(clipped_actions)
            costs = costs_from_infos(infos)
            self.num_timesteps += env.num_envs
            callback.update_locals(locals())
            if not callback.on_step():
                return False
            self._update_info_buffer(infos, dones)  # type: ignore[attr-defined]
            n_steps += 1

            # Episodic cost bookkeeping (raw costs, before any bootstrap).
            step_cost_sum += float(costs.sum())
            self._episode_costs += costs
            done_idx = np.flatnonzero(dones)
            if done_idx.size:
                finished = self._episode_costs[done_idx].tolist()
                self.ep_cost_buffer.extend(finished)
                self._rollout_episode_costs.extend(finished)
                self._episode_costs[done_idx] = 0.0

            if isinstance(self.action_space, spaces.Discrete):
                actions = actions.reshape(-1, 1)

            # Truncation: bootstrap both critics from the terminal observation (SB3 issue #633).
            trunc_idx = [
                i for i in done_idx
                if infos[i].get("terminal_observation") is not None and infos[i].get("TimeLimit.truncated", False)
            ]
            if trunc_idx:
                terminal_obs = np.stack([np.asarray(infos[i]["terminal_observation"]) for i in trunc_idx])
                terminal_tensor = self.policy.obs_to_tensor(terminal_obs)[0]
                with th.no_grad():
                    term_v = self.policy.predict_values(terminal_tensor).flatten().cpu().numpy()
                    term_c = self.policy.predict_cost_values(terminal_tensor).flatten().cpu().numpy()
                rewards = rewards.astype(np.float32, copy=True)
                costs = costs.copy()
                rewards[trunc_idx] += self.gamma * term_v
                costs[trunc_idx] += self.cost_gamma * term_c

            rollout_buffer.add(
                self._last_obs, actions, rewards, self._last_episode_starts, values, log_probs,
                cost=costs, cost_value=cost_values,
            )
            self._last_obs = new_obs
            self._last_episode_starts = dones

        with th.no_grad():
            last_tensor = obs_as_tensor(new_obs, self.device)  # type: ignore[arg-type]
            last_values = self.policy.predict_values(last_tensor)
            last_cost_values = self.policy.predict_cost_values(last_tensor)
        rollout_buffer.compute_returns_and_advantage(last_values, dones, last_cost_values)
        self._rollout_step_cost_mean = step_cost_sum / (n_rollout_steps * env.num_envs)
        callback.update_locals(locals())
        callback.on_rollout_end()
        return True

    # ------------------------------------------------------------------ logging and saving

    def dump_logs(self, iteration: int = 0) -> None:
        """SB3's logs plus ``rollout/ep_cost_mean``.

        :param iteration: current iteration
        """
        if self.ep_cost_buffer:
            self.logger.record("rollout/ep_cost_mean", safe_mean(list(self.ep_cost_buffer)))
        super().dump_logs(iteration)  # type: ignore[misc]

    def _excluded_save_params(self) -> list[str]:
        extra = ["lagrange"] if self.uses_lagrange_multiplier else []
        return super()._excluded_save_params() + extra  # type: ignore[misc]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        state_dicts, others = super()._get_torch_save_params()  # type: ignore[misc]
        extra = ["lagrange"] if self.uses_lagrange_multiplier else []
        return [*state_dicts, *extra], others


def check_action_space(action_space: spaces.Space, algo: str, supported: tuple[type[spaces.Space], ...]) -> None:
    """Raise a ``ValueError`` naming the supported action spaces.

    :param action_space: the env's action space
    :param algo: algorithm name for the message
    :param supported: the supported space classes
    """
    if not isinstance(action_space, supported):
        names = ", ".join(s.__name__ for s in supported)
        raise ValueError(f"{algo} supports the action spaces {names}; got {action_space}.")


__all__ = ["ConstrainedOnPolicyMixin", "OnPolicyAlgorithm", "check_action_space", "check_cost_limit"]
