"""What PPO-Lagrangian and CPO share: the settings checks, cost-aware rollouts, episodic costs, the multiplier."""

from __future__ import annotations

import inspect
from collections import deque
from typing import Any, ClassVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.common.utils import obs_as_tensor, safe_mean
from stable_baselines3.common.vec_env import VecEnv

from sb3_cdcem.common.cost_signal import check_step_signals, explain_step_errors
from sb3_cdcem.common.monitor import EpisodeCostTracker
from sb3_cdcem.common.on_policy.buffers import CostRolloutBuffer
from sb3_cdcem.common.on_policy.lagrange import LagrangeMultiplier
from sb3_cdcem.common.on_policy.policies import CostActorCriticPolicy
from sb3_cdcem.common.validation import check_float, check_int, check_positive


def check_cost_limit(cost_limit: float) -> float:
    """Validate a per-episode cost budget.

    :param cost_limit: the budget
    :return: the budget as a float
    """
    return check_float("cost_limit", cost_limit, 0.0,
                       fix="It is the budget on the expected (undiscounted) episodic cost, e.g. 25.0.")


def check_schedule(name: str, value: float | Schedule, fix: str = "") -> float | Schedule:
    """Check a setting that is either a number ``> 0`` or a schedule (a callable of the remaining progress).

    :param name: the parameter's name
    :param value: a number or a callable
    :param fix: how to fix a wrong value
    :return: the value (a number as ``float``)
    """
    if callable(value):
        return value
    return check_positive(name, value, fix=fix or "Pass a number > 0 or a schedule (a function of the progress).")


def check_unit_interval(name: str, value: float) -> float:
    """Check a discount factor or a GAE lambda: a finite number in ``[0, 1]``.

    :param name: the parameter's name
    :param value: its value
    :return: the value as a float
    """
    return check_float(name, value, 0.0, 1.0, fix="Discount factors and GAE lambdas lie in [0, 1] (e.g. 0.99, 0.95).")


def check_action_space(action_space: spaces.Space, algo: str, supported: tuple[type[spaces.Space], ...]) -> None:
    """Raise a ``ValueError`` naming the supported action spaces.

    :param action_space: the env's action space
    :param algo: algorithm name for the message
    :param supported: the supported space classes
    """
    if not isinstance(action_space, supported):
        names = ", ".join(s.__name__ for s in supported)
        raise ValueError(f"{algo} supports the action spaces {names}; got {action_space}.")


def _lagrange_keywords() -> frozenset[str]:
    return frozenset(inspect.signature(LagrangeMultiplier).parameters) - {"cost_limit"}


class ConstrainedOnPolicyAlgorithm(OnPolicyAlgorithm):
    """SB3's :class:`~stable_baselines3.common.on_policy_algorithm.OnPolicyAlgorithm` for ``max J_r s.t. J_c <= d``.

    The base of :class:`~sb3_cdcem.cpo.CPO` and :class:`~sb3_cdcem.ppo_lagrangian.PPOLagrangian`. It checks
    the shared settings when it is built, and replaces SB3's ``collect_rollouts`` with one that

    * reads ``info["cost"]`` (through :func:`sb3_cdcem.common.cost_signal.costs_from_infos`) and refuses a
      non-finite reward or cost at the step where it arrives, before it enters the rollout buffer;
    * evaluates the cost critic and bootstraps both critics from the terminal observation on truncation;
    * sums the episodic costs with :class:`sb3_cdcem.common.monitor.EpisodeCostTracker`: ``ep_cost_buffer``
      holds the cost sums of the last ``stats_window_size`` finished episodes (logged as
      ``rollout/ep_cost_mean``), and the episodes that finished during the latest rollout give the estimate
      :meth:`rollout_episode_cost` of ``J_c``. The running sums of unfinished episodes are dropped whenever
      SB3 resets the env (``learn`` with a reset, ``set_env``), so no episode's cost leaks into the next one.

    A subclass calls ``super().__init__(..., _init_setup_model=False)``, stores its own settings and then
    calls ``self._setup_model()``; its ``_setup_model`` calls this one first. Settings shared with SB3 keep
    SB3's meaning.

    :param policy: policy class or name (a :class:`CostActorCriticPolicy`)
    :param env: environment, its id, or None (to load a model for prediction only)
    :param learning_rate: learning rate (a number ``> 0`` or a schedule)
    :param n_steps: steps per env per rollout
    :param gamma: discount of the rewards, in ``[0, 1]``
    :param gae_lambda: GAE lambda of the reward advantages, in ``[0, 1]``
    :param ent_coef: entropy coefficient, ``>= 0``
    :param vf_coef: weight of the reward critic's loss, ``>= 0``
    :param max_grad_norm: gradient-norm clip, ``> 0``
    :param use_sde: generalised state-dependent exploration
    :param sde_sample_freq: gSDE noise resampling period (-1: once per rollout)
    :param cost_limit: budget ``d`` on the expected (undiscounted) episodic cost, finite and ``>= 0``
    :param cost_gamma: discount of the costs (``None``: ``gamma``)
    :param cost_gae_lambda: GAE lambda of the cost advantages (``None``: ``gae_lambda``)
    :param cost_vf_coef: weight of the cost critic's loss (``None``: ``vf_coef``)
    :param expected_episode_length: episode length used when no episode finished during a rollout
        (``None``: mean Monitor episode length, else the env spec's ``max_episode_steps``, else ``n_steps``)
    :param lagrange_kwargs: keyword arguments of :class:`LagrangeMultiplier` (only when
        :attr:`uses_lagrange_multiplier`; checked here)
    :param rollout_buffer_class: a :class:`CostRolloutBuffer` subclass (``None``: CostRolloutBuffer)
    :param rollout_buffer_kwargs: extra keyword arguments of the buffer
    :param stats_window_size: episodes averaged in the rollout logs (also ``ep_cost_buffer``'s size)
    :param tensorboard_log: TensorBoard log folder
    :param policy_kwargs: keyword arguments of the policy (plus ``cost_net_arch``)
    :param verbose: verbosity
    :param seed: random seed
    :param device: PyTorch device
    :param _init_setup_model: build the networks now
    """

    #: whether the algorithm learns a :class:`LagrangeMultiplier` (saved and loaded with it)
    uses_lagrange_multiplier: ClassVar[bool] = True
    #: the action spaces the algorithm supports
    supported_action_space_types: ClassVar[tuple[type[spaces.Space], ...]] = (
        spaces.Box, spaces.Discrete, spaces.MultiDiscrete, spaces.MultiBinary,
    )
    policy: CostActorCriticPolicy
    lagrange: LagrangeMultiplier

    def __init__(
        self,
        policy: str | type[CostActorCriticPolicy],
        env: GymEnv | str | None,
        learning_rate: float | Schedule,
        n_steps: int,
        gamma: float,
        gae_lambda: float,
        ent_coef: float,
        vf_coef: float,
        max_grad_norm: float,
        use_sde: bool,
        sde_sample_freq: int,
        cost_limit: float,
        cost_gamma: float | None = None,
        cost_gae_lambda: float | None = None,
        cost_vf_coef: float | None = None,
        expected_episode_length: int | None = None,
        lagrange_kwargs: dict[str, Any] | None = None,
        rollout_buffer_class: type[RolloutBuffer] | None = None,
        rollout_buffer_kwargs: dict[str, Any] | None = None,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
    ):
        # Every number is checked before the env is built, so that a wrong setting fails at once.
        learning_rate = check_schedule("learning_rate", learning_rate)
        n_steps = check_int("n_steps", n_steps, 1, fix="It is the number of steps per env in each rollout.")
        gamma = check_unit_interval("gamma", gamma)
        gae_lambda = check_unit_interval("gae_lambda", gae_lambda)
        cost_gamma = gamma if cost_gamma is None else check_unit_interval("cost_gamma", cost_gamma)
        cost_gae_lambda = None if cost_gae_lambda is None else check_unit_interval("cost_gae_lambda", cost_gae_lambda)
        ent_coef = check_float("ent_coef", ent_coef, 0.0, fix="Use 0.0 for no entropy bonus.")
        vf_coef = check_float("vf_coef", vf_coef, 0.0, fix="It weighs the value loss (e.g. 0.5).")
        cost_vf_coef = vf_coef if cost_vf_coef is None else check_float(
            "cost_vf_coef", cost_vf_coef, 0.0, fix="It weighs the cost critic's loss; None uses vf_coef.")
        max_grad_norm = check_positive("max_grad_norm", max_grad_norm,
                                       fix="It bounds the gradient norm of each update (e.g. 0.5).")
        sde_sample_freq = check_int("sde_sample_freq", sde_sample_freq, -1,
                                    fix="Use -1 to sample the gSDE noise once per rollout.")
        stats_window_size = check_int("stats_window_size", stats_window_size, 1,
                                      fix="It is the number of episodes averaged in the logs (e.g. 100).")
        if expected_episode_length is not None:
            expected_episode_length = check_int(
                "expected_episode_length", expected_episode_length, 1,
                fix="Pass the episode length T in steps, or None to read it from the episodes.")
        self.cost_limit = check_cost_limit(cost_limit)
        self.lagrange_kwargs = self._check_lagrange_kwargs(lagrange_kwargs)

        super().__init__(
            policy,
            env,  # type: ignore[arg-type]  # SB3 accepts None (BaseAlgorithm does); OnPolicyAlgorithm's hint omits it
            learning_rate=learning_rate,
            n_steps=n_steps,
            gamma=gamma,
            gae_lambda=gae_lambda,
            ent_coef=ent_coef,
            vf_coef=vf_coef,
            max_grad_norm=max_grad_norm,
            use_sde=use_sde,
            sde_sample_freq=sde_sample_freq,
            rollout_buffer_class=rollout_buffer_class,
            rollout_buffer_kwargs=rollout_buffer_kwargs,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            policy_kwargs=policy_kwargs,
            verbose=verbose,
            seed=seed,
            device=device,
            _init_setup_model=False,
            supported_action_spaces=None,  # checked in _setup_model, which also runs when loading without env
        )
        self.cost_gamma = cost_gamma
        self.cost_gae_lambda = cost_gae_lambda
        self.cost_vf_coef = cost_vf_coef
        self.expected_episode_length = expected_episode_length
        if self.rollout_buffer_class is None:
            self.rollout_buffer_class = CostRolloutBuffer
        elif not (inspect.isclass(self.rollout_buffer_class)
                  and issubclass(self.rollout_buffer_class, CostRolloutBuffer)):
            raise ValueError(
                f"rollout_buffer_class must be a subclass of CostRolloutBuffer, got {self.rollout_buffer_class}."
            )
        self.rollout_buffer_kwargs = {"cost_gae_lambda": cost_gae_lambda, "cost_gamma": cost_gamma,
                                      **self.rollout_buffer_kwargs}
        self._cost_tracker = EpisodeCostTracker(self.n_envs if self.env is not None else 1, stats_window_size)
        self._rollout_episode_costs: list[float] = []
        self._rollout_step_cost_mean = 0.0
        if _init_setup_model:
            self._setup_model()

    def _check_lagrange_kwargs(self, lagrange_kwargs: dict[str, Any] | None) -> dict[str, Any]:
        """Check the multiplier's settings by building one (cheap: one scalar parameter and its Adam).

        :param lagrange_kwargs: keyword arguments of :class:`LagrangeMultiplier`
        :return: a copy of them
        """
        kwargs = dict(lagrange_kwargs or {})
        if not self.uses_lagrange_multiplier:
            if kwargs:
                raise ValueError(f"{type(self).__name__} learns no Lagrange multiplier; got lagrange_kwargs={kwargs}.")
            return kwargs
        if "cost_limit" in kwargs:
            raise ValueError("Pass cost_limit to the algorithm, not inside lagrange_kwargs.")
        unknown = sorted(set(kwargs) - _lagrange_keywords())
        if unknown:
            raise ValueError(
                f"lagrange_kwargs has unknown keys {unknown}; the multiplier takes {sorted(_lagrange_keywords())}."
            )
        try:
            LagrangeMultiplier(self.cost_limit, **kwargs)
        except ValueError as error:
            raise ValueError(f"{type(self).__name__}: lagrange_kwargs: {error}") from None
        return kwargs

    def _setup_model(self) -> None:
        """SB3's model set-up, the checks that need the spaces, and the multiplier (also run by ``load``)."""
        if isinstance(self.observation_space, spaces.Dict):
            raise ValueError(
                f"{type(self).__name__} does not support Dict observation spaces; flatten them with "
                "gymnasium.wrappers.FlattenObservation."
            )
        check_action_space(self.action_space, type(self).__name__, self.supported_action_space_types)
        super()._setup_model()
        if not isinstance(self.policy, CostActorCriticPolicy):
            raise ValueError(
                f"{type(self).__name__} needs a CostActorCriticPolicy (a policy with a cost critic), "
                f"got {type(self.policy).__name__}; use policy='MlpPolicy'."
            )
        if self.uses_lagrange_multiplier:
            self.lagrange = LagrangeMultiplier(self.cost_limit, **self.lagrange_kwargs)

    @property
    def cost_rollout_buffer(self) -> CostRolloutBuffer:
        """The rollout buffer, typed as the :class:`CostRolloutBuffer` that ``_setup_model`` built."""
        assert isinstance(self.rollout_buffer, CostRolloutBuffer)
        return self.rollout_buffer

    # ------------------------------------------------------------------ episodic cost

    @property
    def ep_cost_buffer(self) -> deque[float]:
        """Cost sums of the last ``stats_window_size`` finished episodes (oldest first)."""
        return self._cost_tracker.episode_costs

    def _reset_episode_costs(self) -> None:
        """Drop the running cost sums of the unfinished episodes (the env was reset)."""
        self._cost_tracker.reset(self.n_envs)

    def _setup_learn(
        self,
        total_timesteps: int,
        callback: MaybeCallback = None,
        reset_num_timesteps: bool = True,
        tb_log_name: str = "run",
        progress_bar: bool = False,
    ) -> tuple[int, BaseCallback]:
        """SB3's set-up of ``learn``; when it resets the env, the running episode costs restart too.

        :param total_timesteps: steps to train for
        :param callback: SB3 callback(s)
        :param reset_num_timesteps: restart the step counter (and reset the env)
        :param tb_log_name: TensorBoard run name
        :param progress_bar: show a progress bar
        :return: the total number of steps and the callback
        """
        resets_env = reset_num_timesteps or self._last_obs is None  # SB3's own condition for env.reset()
        result = super()._setup_learn(total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar)
        if resets_env:
            self._reset_episode_costs()
        return result

    def set_env(self, env: GymEnv, force_reset: bool = True) -> None:
        """SB3's ``set_env``; with ``force_reset`` the running episode costs restart with the new env.

        :param env: the new environment
        :param force_reset: reset the env before the next ``learn``
        """
        super().set_env(env, force_reset)
        if force_reset:
            self._reset_episode_costs()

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
        if self._cost_tracker.n_envs != env.num_envs:
            self._cost_tracker.reset(env.num_envs)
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
                obs_tensor = obs_as_tensor(self._last_obs, self.device)  # type: ignore[arg-type]
                actions_t, values, cost_values, log_probs = self.policy.forward_with_cost(obs_tensor)  # type: ignore[arg-type]
            actions = actions_t.cpu().numpy()
            clipped_actions = actions
            if isinstance(self.action_space, spaces.Box):
                if self.policy.squash_output:
                    clipped_actions = self.policy.unscale_action(clipped_actions)
                else:
                    clipped_actions = np.clip(actions, self.action_space.low, self.action_space.high)

            with explain_step_errors(type(self).__name__):
                new_obs, rewards, dones, infos = env.step(clipped_actions)
            self.num_timesteps += env.num_envs
            costs = check_step_signals(rewards, infos, f"{type(self).__name__} at num_timesteps={self.num_timesteps}",
                                       "the rollout buffer")
            callback.update_locals(locals())
            if not callback.on_step():
                return False
            self._update_info_buffer(infos, dones)
            n_steps += 1

            # Episodic cost bookkeeping (raw costs, before any bootstrap).
            step_cost_sum += float(costs.sum())
            self._rollout_episode_costs.extend(self._cost_tracker.update(costs, dones))

            if isinstance(self.action_space, spaces.Discrete):
                actions = actions.reshape(-1, 1)

            # Truncation: bootstrap both critics from the terminal observation (SB3 issue #633).
            trunc_idx = [
                i for i in np.flatnonzero(dones)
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
                self._last_obs, actions, rewards, self._last_episode_starts, values, log_probs,  # type: ignore[arg-type]
                cost=costs, cost_value=cost_values,
            )
            self._last_obs = new_obs  # type: ignore[assignment]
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
        super().dump_logs(iteration)

    def _excluded_save_params(self) -> list[str]:
        extra = ["lagrange"] if self.uses_lagrange_multiplier else []
        return super()._excluded_save_params() + extra

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        state_dicts, others = super()._get_torch_save_params()
        extra = ["lagrange"] if self.uses_lagrange_multiplier else []
        return [*state_dicts, *extra], others


__all__ = [
    "ConstrainedOnPolicyAlgorithm",
    "check_action_space",
    "check_cost_limit",
    "check_schedule",
    "check_unit_interval",
]
