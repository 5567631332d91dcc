"""The shared base of the model-based algorithms ``MPCCDCEM`` and ``MPCCEM``.

Algorithm 1 of the paper: seed the replay buffer with random steps, then act with the planner; every
``update_interval`` steps fit the dynamics ensemble (and the learned cost and reward models), then take
decoder steps through the differentiable planner on replay states.
"""

from __future__ import annotations

import io
import pathlib
import sys
import time
from collections import deque
from typing import Any, ClassVar, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.base_class import BaseAlgorithm, maybe_make_env
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.save_util import load_from_pkl, save_to_pkl
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.common.utils import safe_mean
from stable_baselines3.common.vec_env import VecEnv, unwrap_vec_normalize

from sb3_cdcem.common.cost_signal import (
    check_box_action_space,
    check_finite_observation,
    check_step_signals,
    explain_step_errors,
)
from sb3_cdcem.common.models.structure import ModelStructure
from sb3_cdcem.common.monitor import EpisodeCostTracker
from sb3_cdcem.common.mpc.buffers import CostReplayBuffer
from sb3_cdcem.common.mpc.env_functions import env_function, resolve_functions
from sb3_cdcem.common.mpc.policies import MPCPolicy
from sb3_cdcem.common.planning.cem import CEMConfig
from sb3_cdcem.common.planning.rollout import check_cost_aggregation
from sb3_cdcem.common.type_aliases import (
    CONSTRAINT_MODES,
    COST_AGGREGATIONS,
    FEASIBILITY_OPINIONS,
    PROPAGATIONS,
    WARM_STARTS,
    ConstraintMode,
    CostAggregation,
    FeasibilityOpinion,
    Propagation,
    TransitionFn,
    WarmStart,
)
from sb3_cdcem.common.validation import check_bool, check_choice, check_float, check_int, check_positive

SelfBaseMPC = TypeVar("SelfBaseMPC", bound="BaseMPC")


class BaseMPC(BaseAlgorithm):
    """Model-predictive control with a learned PETS-style ensemble and a (constrained, differentiable) CEM.

    The shared base of :class:`sb3_cdcem.MPCCDCEM` and :class:`sb3_cdcem.MPCCEM`. Every setting is a
    keyword-only argument *without a default*: the defaults are those of the two algorithms' signatures, each
    written once there. Every setting is checked at construction (also with ``env=None``), before any env step.

    Training counters (``total_violations``, ``ep_cost_buffer``, ``_n_updates``, the update schedule) live in an
    :class:`~sb3_cdcem.common.monitor.EpisodeCostTracker` and attributes that ``save`` / ``load`` keep, so a run
    resumed with ``learn(..., reset_num_timesteps=False)`` keeps counting; ``reset_num_timesteps=True`` starts
    them again.

    :param policy: ``"MlpPolicy"`` (or the policy class)
    :param env: the environment (gymnasium env, VecEnv or registered id); it must give ``info["cost"]``
    :param learning_rate: learning rate of the decoder (constant or schedule); the paper uses 1e-4
    :param n_samples: planner samples per iteration (N)
    :param n_elites: planner elites (k)
    :param n_iterations: planner iterations (M)
    :param kappa: LML temperature of the soft elites; ``None`` for the hard top-k of plain CEM
    :param alpha: weight of the reward opinion in CDCEM's pool (1 ignores the constraint, 0 the reward)
    :param constraint_mode: ``"soft"`` (CDCEM pool), ``"hard"`` (the CCE/RCE elite rule) or ``"none"``
    :param cost_threshold: a planned trajectory is feasible when its planned cost is at most this
    :param momentum: momentum of the planner's Gaussian refit
    :param horizon: planning horizon H
    :param latent_horizon: latent horizon H_l of the decoder, or None to plan actions directly
    :param init_std: initial std of the planner's Gaussian (latent units, or half action ranges)
    :param warm_start: ``"shift"``, ``"keep"`` or ``"none"`` (how the last plan starts the next)
    :param ensemble_size: members of the dynamics ensemble
    :param n_model_elites: ensemble members kept for planning (best validation MSE)
    :param n_particles: particles per planner sample in model rollouts
    :param propagation: trajectory sampling: ``"tsinf"``, ``"ts1"`` or ``"expectation"``
    :param cost_aggregation: how a planned trajectory's cost is read off its particles: ``"mean"``, ``"max"`` (the
        worst case, as RCE), ``"quantile"`` (the upper ``cost_quantile``) or ``"mean_std"`` (the mean plus
        ``cost_std_weight`` stds): the last three judge feasibility on a pessimistic planned cost
    :param cost_quantile: the quantile of ``cost_aggregation="quantile"``, in ``(0, 1]``
    :param cost_std_weight: the std weight of ``cost_aggregation="mean_std"``, ``>= 0``
    :param feasibility_opinion: ``"paper"`` (the paper's Eq. 3: soft top-k of the negated violation) or
        ``"ranked"`` (feasible samples by planned return above every infeasible one; see
        ``docs/algorithms/planner_options.md``); used by ``constraint_mode="soft"``
    :param feasibility_margin: gap between the lowest feasible and the best infeasible score of ``"ranked"``, ``>= 0``
    :param gamma: discount of the planned return
    :param buffer_size: replay buffer size
    :param learning_starts: random steps before the planner acts (the seed data of Algorithm 1)
    :param update_interval: environment steps between two model (and decoder) updates
    :param dynamics_epochs: epochs of ensemble fitting per update (the paper: 50)
    :param dynamics_batch_size: minibatch size of ensemble fitting (the paper: 512)
    :param dynamics_lr: Adam learning rate of the ensemble
    :param cost_epochs: epochs of cost-model fitting per update
    :param reward_epochs: epochs of reward-model fitting per update
    :param model_batch_size: minibatch size of cost and reward model fitting
    :param cost_lr: Adam learning rate of the cost model (the paper: 1e-3)
    :param reward_lr: Adam learning rate of the reward model
    :param decoder_gradient_steps: decoder steps per update (0 disables decoder training)
    :param decoder_batch_size: replay states per decoder step
    :param decoder_n_samples: planner samples per iteration during decoder steps
    :param decoder_n_elites: planner elites during decoder steps
    :param decoder_kappa: LML temperature during decoder steps (must be > 0: the planner must be differentiable)
    :param decoder_cost_weight: weight of the planned cost in the decoder's objective
        ``J = planned return - decoder_cost_weight * planned cost``
    :param max_grad_norm: gradient-norm clip of the decoder steps
    :param reward_fn: known reward ``fn(obs, action, next_obs)`` on torch tensors, instead of a learned model
    :param cost_fn: known per-step cost ``fn(obs, action, next_obs)`` on torch tensors, instead of a learned model
    :param use_env_functions: use the environment's ``torch_reward`` / ``torch_cost`` when it offers them
    :param model_structure: the transition's known structure for the dynamics ensemble
        (:class:`~sb3_cdcem.common.models.ModelStructure`); ``"auto"``: the environment's ``model_structure``
        when it offers one and ``use_env_functions`` is True; ``None``: the ensemble predicts the whole state delta.
        Fixed at the first setup and saved with the model
    :param stats_window_size: window of the episode statistics
    :param tensorboard_log: TensorBoard log folder
    :param policy_kwargs: extra keywords of the policy (hidden sizes of the models)
    :param verbose: 0 silent, 1 info, 2 debug
    :param seed: random seed
    :param device: ``"auto"``, ``"cpu"`` or ``"cuda"``
    :param _init_setup_model: build the networks at construction
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MlpPolicy": MPCPolicy}  # type: ignore[misc]
    policy: MPCPolicy
    replay_buffer: CostReplayBuffer

    def __init__(
        self,
        policy: str | type[MPCPolicy],
        env: GymEnv | str | None,
        *,
        learning_rate: float | Schedule,
        n_samples: int,
        n_elites: int,
        n_iterations: int,
        kappa: float | None,
        alpha: float,
        constraint_mode: ConstraintMode,
        cost_threshold: float,
        momentum: float,
        horizon: int,
        latent_horizon: int | None,
        init_std: float,
        warm_start: WarmStart,
        ensemble_size: int,
        n_model_elites: int,
        n_particles: int,
        propagation: Propagation,
        cost_aggregation: CostAggregation,
        cost_quantile: float,
        cost_std_weight: float,
        feasibility_opinion: FeasibilityOpinion,
        feasibility_margin: float,
        gamma: float,
        buffer_size: int,
        learning_starts: int,
        update_interval: int,
        dynamics_epochs: int,
        dynamics_batch_size: int,
        dynamics_lr: float,
        cost_epochs: int,
        reward_epochs: int,
        model_batch_size: int,
        cost_lr: float,
        reward_lr: float,
        decoder_gradient_steps: int,
        decoder_batch_size: int,
        decoder_n_samples: int,
        decoder_n_elites: int,
        decoder_kappa: float | None,
        decoder_cost_weight: float,
        max_grad_norm: float,
        reward_fn: TransitionFn | None,
        cost_fn: TransitionFn | None,
        use_env_functions: bool,
        model_structure: ModelStructure | str | None,
        stats_window_size: int,
        tensorboard_log: str | None,
        policy_kwargs: dict[str, Any] | None,
        verbose: int,
        seed: int | None,
        device: th.device | str,
        _init_setup_model: bool,
    ) -> None:
        # Every setting is checked first: before the env is made, and also when there is none.
        settings = self._check_settings(
            learning_rate=learning_rate, n_samples=n_samples, n_elites=n_elites, n_iterations=n_iterations,
            kappa=kappa, alpha=alpha, constraint_mode=constraint_mode, cost_threshold=cost_threshold,
            momentum=momentum, horizon=horizon, latent_horizon=latent_horizon, init_std=init_std,
            warm_start=warm_start, ensemble_size=ensemble_size, n_model_elites=n_model_elites,
            n_particles=n_particles, propagation=propagation, cost_aggregation=cost_aggregation,
            cost_quantile=cost_quantile, cost_std_weight=cost_std_weight, feasibility_opinion=feasibility_opinion,
            feasibility_margin=feasibility_margin, gamma=gamma,
            buffer_size=buffer_size, learning_starts=learning_starts, update_interval=update_interval,
            dynamics_epochs=dynamics_epochs, dynamics_batch_size=dynamics_batch_size, dynamics_lr=dynamics_lr,
            cost_epochs=cost_epochs, reward_epochs=reward_epochs, model_batch_size=model_batch_size,
            cost_lr=cost_lr, reward_lr=reward_lr, decoder_gradient_steps=decoder_gradient_steps,
            decoder_batch_size=decoder_batch_size, decoder_n_samples=decoder_n_samples,
            decoder_n_elites=decoder_n_elites, decoder_kappa=decoder_kappa, decoder_cost_weight=decoder_cost_weight,
            max_grad_norm=max_grad_norm, reward_fn=reward_fn, cost_fn=cost_fn, use_env_functions=use_env_functions,
            model_structure=model_structure, stats_window_size=stats_window_size, tensorboard_log=tensorboard_log,
            policy_kwargs=policy_kwargs, verbose=verbose, seed=seed,
        )
        if env is not None:
            env = maybe_make_env(env, verbose)
            self._check_spaces(env.observation_space, env.action_space)
        super().__init__(
            policy,
            env,
            settings["learning_rate"],
            policy_kwargs=policy_kwargs,
            stats_window_size=settings["stats_window_size"],
            tensorboard_log=tensorboard_log,
            verbose=settings["verbose"],
            device=device,
            support_multi_env=True,
            seed=settings["seed"],
        )
        planner_keys = ("n_samples", "n_elites", "n_iterations", "kappa", "alpha", "constraint_mode",
                        "cost_threshold", "momentum", "feasibility_opinion", "feasibility_margin")
        self.planner = CEMConfig(**{key: settings[key] for key in planner_keys})
        self.decoder_planner = CEMConfig(**{
            **{key: settings[key] for key in planner_keys},
            "n_samples": settings["decoder_n_samples"], "n_elites": settings["decoder_n_elites"],
            "kappa": settings["decoder_kappa"],
        })
        self.horizon: int = settings["horizon"]
        self.latent_horizon: int | None = settings["latent_horizon"]
        self.init_std: float = settings["init_std"]
        self.warm_start: WarmStart = warm_start
        self.ensemble_size: int = settings["ensemble_size"]
        self.n_model_elites: int = settings["n_model_elites"]
        self.n_particles: int = settings["n_particles"]
        self.propagation: Propagation = propagation
        self.cost_aggregation: CostAggregation = cost_aggregation
        self.cost_quantile: float = settings["cost_quantile"]
        self.cost_std_weight: float = settings["cost_std_weight"]
        self.feasibility_opinion: FeasibilityOpinion = feasibility_opinion
        self.feasibility_margin: float = settings["feasibility_margin"]
        self.gamma: float = settings["gamma"]
        self.buffer_size: int = settings["buffer_size"]
        self.learning_starts: int = settings["learning_starts"]
        self.update_interval: int = settings["update_interval"]
        self.dynamics_epochs: int = settings["dynamics_epochs"]
        self.dynamics_batch_size: int = settings["dynamics_batch_size"]
        self.dynamics_lr: float = settings["dynamics_lr"]
        self.cost_epochs: int = settings["cost_epochs"]
        self.reward_epochs: int = settings["reward_epochs"]
        self.model_batch_size: int = settings["model_batch_size"]
        self.cost_lr: float = settings["cost_lr"]
        self.reward_lr: float = settings["reward_lr"]
        self.decoder_gradient_steps: int = settings["decoder_gradient_steps"]
        self.decoder_batch_size: int = settings["decoder_batch_size"]
        self.decoder_cost_weight: float = settings["decoder_cost_weight"]
        self.max_grad_norm: float = settings["max_grad_norm"]
        self.reward_fn = reward_fn
        self.cost_fn = cost_fn
        self.use_env_functions = bool(use_env_functions)
        self.model_structure = model_structure
        # Whether the reward / cost are learned; fixed at the first setup and saved with the model.
        self._learn_reward: bool | None = None
        self._learn_cost: bool | None = None
        # Counters of the run. They are created here, not in ``_setup_model``: ``load`` restores them from
        # the saved ``__dict__`` and then calls ``_setup_model``, so a resumed run keeps counting.
        # ``learn(reset_num_timesteps=True)`` starts them again.
        self._cost_tracker = EpisodeCostTracker(getattr(self, "n_envs", 1), self._stats_window_size)
        self._steps_since_update = 0
        # Per-process state of the planner (not saved).
        self._plans: np.ndarray | None = None
        self._plan_times: deque[float] = deque(maxlen=100)
        self._feasible: deque[float] = deque(maxlen=100)
        if self.env is not None:
            self._check_env()
        if _init_setup_model:
            if self.env is None:
                raise ValueError(
                    f"{type(self).__name__} needs an env to build its models (their sizes come from the spaces): "
                    "pass env=..., or _init_setup_model=False as load() does."
                )
            self._setup_model()

    @classmethod
    def _check_settings(cls, **settings: Any) -> dict[str, Any]:
        """Check every constructor setting; each problem is a ``ValueError`` that names the setting and the fix.

        :param settings: the constructor's keywords (all but ``policy``, ``env``, ``device``, ``_init_setup_model``)
        :return: the settings, numbers converted to ``int`` / ``float``
        """
        s = dict(settings)
        lr = s["learning_rate"]
        if not callable(lr):
            s["learning_rate"] = check_positive(
                "learning_rate", lr, fix="Pass a float > 0 or a schedule fn(progress_remaining) -> float."
            )
        for name in ("n_samples", "n_iterations", "horizon", "ensemble_size", "n_particles", "buffer_size",
                     "update_interval", "dynamics_epochs", "dynamics_batch_size", "cost_epochs", "reward_epochs",
                     "model_batch_size", "decoder_batch_size", "decoder_n_samples", "stats_window_size"):
            s[name] = check_int(name, s[name], minimum=1)
        s["n_elites"] = check_int(
            "n_elites", s["n_elites"], 1, s["n_samples"],
            fix=f"Keep 1 <= n_elites <= n_samples ({s['n_samples']}); a common choice is n_samples // 10.",
        )
        s["decoder_n_elites"] = check_int(
            "decoder_n_elites", s["decoder_n_elites"], 1, s["decoder_n_samples"],
            fix=f"Keep 1 <= decoder_n_elites <= decoder_n_samples ({s['decoder_n_samples']}).",
        )
        s["n_model_elites"] = check_int(
            "n_model_elites", s["n_model_elites"], 1, s["ensemble_size"],
            fix=f"Keep 1 <= n_model_elites <= ensemble_size ({s['ensemble_size']}).",
        )
        if s["latent_horizon"] is not None:
            s["latent_horizon"] = check_int(
                "latent_horizon", s["latent_horizon"], 1, s["horizon"],
                fix=f"Use 1 <= latent_horizon <= horizon ({s['horizon']}), or None to plan actions directly.",
            )
        for name in ("learning_starts", "decoder_gradient_steps", "verbose"):
            s[name] = check_int(name, s[name], minimum=0)
        if s["seed"] is not None:
            s["seed"] = check_int("seed", s["seed"], minimum=0, fix="Pass a non-negative integer or None.")
        check_choice("constraint_mode", s["constraint_mode"], CONSTRAINT_MODES)
        check_choice("propagation", s["propagation"], PROPAGATIONS)
        check_choice("cost_aggregation", s["cost_aggregation"], COST_AGGREGATIONS)
        s["cost_quantile"], s["cost_std_weight"] = check_cost_aggregation(
            s["cost_aggregation"], s["cost_quantile"], s["cost_std_weight"]
        )
        check_choice("feasibility_opinion", s["feasibility_opinion"], FEASIBILITY_OPINIONS)
        s["feasibility_margin"] = check_float("feasibility_margin", s["feasibility_margin"], minimum=0.0)
        check_choice("warm_start", s["warm_start"], WARM_STARTS)
        if s["propagation"] == "tsinf" and s["n_particles"] % s["n_model_elites"] != 0:
            raise ValueError(
                f"With propagation='tsinf', n_particles ({s['n_particles']}) must be a multiple of n_model_elites "
                f"({s['n_model_elites']}), so that each particle keeps one ensemble member. Change n_particles or "
                "n_model_elites, or use propagation='ts1'."
            )
        for name in ("gamma", "alpha"):
            s[name] = check_float(name, s[name], 0.0, 1.0)
        s["momentum"] = check_float("momentum", s["momentum"], 0.0, 1.0, max_inclusive=False)
        s["cost_threshold"] = check_float("cost_threshold", s["cost_threshold"])
        for name in ("dynamics_lr", "cost_lr", "reward_lr", "init_std", "max_grad_norm"):
            s[name] = check_positive(name, s[name])
        s["decoder_cost_weight"] = check_float("decoder_cost_weight", s["decoder_cost_weight"], minimum=0.0)
        if s["kappa"] is not None:
            s["kappa"] = check_float(
                "kappa", s["kappa"], minimum=0.0, fix="Use kappa > 0 for soft LML elites, or None / 0 for hard top-k."
            )
        decoder_trains = s["latent_horizon"] is not None and s["decoder_gradient_steps"] > 0
        if decoder_trains:
            s["decoder_kappa"] = check_positive(
                "decoder_kappa", s["decoder_kappa"],
                fix="Decoder steps differentiate through the planner's soft elites; use decoder_gradient_steps=0 "
                "to train no decoder.",
            )
        elif s["decoder_kappa"] is not None:
            s["decoder_kappa"] = check_float("decoder_kappa", s["decoder_kappa"], minimum=0.0)
        for name in ("reward_fn", "cost_fn"):
            if s[name] is not None and not callable(s[name]):
                raise ValueError(f"{name} must be None or a callable fn(obs, action, next_obs), got {s[name]!r}.")
        check_bool("use_env_functions", s["use_env_functions"])
        structure = s["model_structure"]
        if not (structure is None or structure == "auto" or isinstance(structure, ModelStructure)):
            raise ValueError(
                f"model_structure must be 'auto', None or a sb3_cdcem.common.models.ModelStructure, got "
                f"{structure!r}."
            )
        if s["policy_kwargs"] is not None and not isinstance(s["policy_kwargs"], dict):
            raise ValueError(f"policy_kwargs must be None or a dict, got {s['policy_kwargs']!r}.")
        if s["tensorboard_log"] is not None and not isinstance(s["tensorboard_log"], (str, pathlib.Path)):
            raise ValueError(f"tensorboard_log must be None or a folder path, got {s['tensorboard_log']!r}.")
        return s

    # ----------------------------------------------------------------------------------------------
    @classmethod
    def _check_spaces(cls, observation_space: spaces.Space, action_space: spaces.Space) -> None:
        """Raise a ``ValueError`` for spaces the models cannot handle."""
        name = cls.__name__
        check_box_action_space(action_space, name)
        if not isinstance(observation_space, spaces.Box) or len(observation_space.shape) != 1:
            raise ValueError(
                f"{name} models flat vector observations (a 1-D gymnasium.spaces.Box), got {observation_space}. "
                "Flatten the observation (gymnasium.wrappers.FlattenObservation) or use a feature vector."
            )

    def _check_env(self) -> None:
        """Check the environment's spaces and wrappers; each problem is a ``ValueError`` that says how to fix it."""
        name = type(self).__name__
        self._check_spaces(self.observation_space, self.action_space)
        if self.env is not None and unwrap_vec_normalize(self.env) is not None:
            raise ValueError(
                f"{name} normalises model inputs itself and plans with reward/cost functions of raw observations: "
                "remove the VecNormalize wrapper."
            )

    def _setup_model(self) -> None:
        self._setup_lr_schedule()
        self.set_random_seed(self.seed)
        self.replay_buffer = CostReplayBuffer(
            self.buffer_size, self.observation_space, self.action_space, device=self.device, n_envs=self.n_envs,
            handle_timeout_termination=True,
        )
        reward_fn, cost_fn = self._resolve_functions(self.env)
        if self._learn_reward is None or self._learn_cost is None:
            self._learn_reward, self._learn_cost = reward_fn is None, cost_fn is None
        if isinstance(self.model_structure, str):  # "auto", resolved once
            found = env_function(self.env, "model_structure") if self.use_env_functions else None
            self.model_structure = found if isinstance(found, ModelStructure) else None
        kwargs = dict(
            planner=self.planner, horizon=self.horizon, latent_horizon=self.latent_horizon,
            ensemble_size=self.ensemble_size, n_model_elites=self.n_model_elites, dynamics_lr=self.dynamics_lr,
            cost_lr=self.cost_lr, reward_lr=self.reward_lr,
            learn_cost=self._learn_cost, learn_reward=self._learn_reward,
            n_particles=self.n_particles, propagation=self.propagation, cost_aggregation=self.cost_aggregation,
            cost_quantile=self.cost_quantile, cost_std_weight=self.cost_std_weight,
            gamma=self.gamma, init_std=self.init_std, warm_start=self.warm_start,
            model_structure=self.model_structure,
        )
        kwargs.update(self.policy_kwargs)
        policy = self.policy_class(self.observation_space, self.action_space, self.lr_schedule, **kwargs)  # type: ignore[arg-type]
        assert isinstance(policy, MPCPolicy)
        self.policy = policy.to(self.device)
        self.policy.seed = 0 if self.seed is None else int(self.seed)
        self.policy.set_functions(None if self._learn_reward else reward_fn, None if self._learn_cost else cost_fn)

    @property
    def cost_tracker(self) -> EpisodeCostTracker:
        """The episodic-cost tracker of training (running sums, finished episodes' costs, violations)."""
        return self._cost_tracker

    @property
    def total_violations(self) -> int:
        """Training steps (summed over envs) whose cost was > 0, since the last ``learn(reset_num_timesteps=True)``."""
        return self._cost_tracker.total_violations

    @property
    def ep_cost_buffer(self) -> deque[float]:
        """Costs of the last ``stats_window_size`` finished training episodes (oldest first)."""
        return self._cost_tracker.episode_costs

    def _resolve_functions(self, env: VecEnv | None) -> tuple[TransitionFn | None, TransitionFn | None]:
        """Known reward and cost functions: the user's keywords first, then the env's ``torch_*`` methods."""
        return resolve_functions(self.reward_fn, self.cost_fn, env, self.use_env_functions)

    def set_env(self, env: GymEnv, force_reset: bool = True) -> None:
        """Set the environment (see SB3), and take its known reward/cost functions when it offers them.

        The counters of the run (violations, finished episodes' costs, updates) are kept; only the running
        sums of the unfinished episodes and the warm start are dropped, as the new env starts new episodes.

        :param env: the new environment (same spaces)
        :param force_reset: reset it at the next ``learn`` (SB3's meaning)
        """
        super().set_env(env, force_reset)
        self._check_env()
        reward_fn, cost_fn = self._resolve_functions(self.env)
        self.policy.set_functions(
            reward_fn if self.policy.reward_model is None else None,
            cost_fn if self.policy.cost_model is None else None,
        )
        self._cost_tracker.reset(self.n_envs)
        self._plans = None

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "_plans", "_plan_times", "_feasible"]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        names = ["policy", "policy.dynamics_optimizer"]
        for opt in ("cost_optimizer", "reward_optimizer", "decoder_optimizer"):
            if getattr(self.policy, opt) is not None:
                names.append(f"policy.{opt}")
        return names, []

    def save_replay_buffer(self, path: str | pathlib.Path | io.BufferedIOBase) -> None:
        """Save the replay buffer (with its costs) as a pickle file, as SB3's off-policy algorithms do.

        :param path: file path or file-like object
        """
        save_to_pkl(path, self.replay_buffer, self.verbose)

    def load_replay_buffer(self, path: str | pathlib.Path | io.BufferedIOBase) -> None:
        """Load a replay buffer saved by :meth:`save_replay_buffer` (to resume an interrupted run).

        :param path: file path or file-like object
        """
        buffer = load_from_pkl(path, self.verbose)
        if not isinstance(buffer, CostReplayBuffer):
            raise ValueError(f"{path} holds a {type(buffer).__name__}, not a CostReplayBuffer saved by sb3-cdcem.")
        buffer.device = self.device
        self.replay_buffer = buffer

    # ----------------------------------------------------------------------------------------------
    def predict(
        self,
        observation: np.ndarray | dict[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """Plan actions with the planner (see :meth:`MPCPolicy.predict`); ``state`` carries the warm start."""
        return self.policy.predict(observation, state, episode_start, deterministic)

    def _sample_action(self) -> np.ndarray:
        """Actions for the current observations: random during ``learning_starts``, else planned."""
        assert self._last_obs is not None and self._last_episode_starts is not None
        if self.num_timesteps < self.learning_starts:
            return np.stack([self.action_space.sample() for _ in range(self.n_envs)])
        start = time.perf_counter()
        obs = th.as_tensor(self._last_obs, device=self.device, dtype=th.float32).reshape(self.n_envs, -1)
        warm = None if self._plans is None else th.as_tensor(self._plans, device=self.device)
        actions, plans = self.policy.act(obs, warm, self._last_episode_starts, deterministic=False)
        self._plans = plans.cpu().numpy()
        self._plan_times.append((time.perf_counter() - start) * 1000.0 / self.n_envs)
        info = self.policy.last_info
        if info is not None and info.feasible_fraction is not None:
            self._feasible.append(float(info.feasible_fraction[:, -1].mean()))
        assert isinstance(self.action_space, spaces.Box)
        return np.clip(actions.cpu().numpy(), self.action_space.low, self.action_space.high)

    def learn(
        self: SelfBaseMPC,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str | None = None,
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfBaseMPC:
        """Train: act, store transitions with their costs, and update the models every ``update_interval`` steps.

        :param total_timesteps: environment steps to train for
        :param callback: SB3 callback(s); ``on_step`` returning False stops training
        :param log_interval: episodes between two log dumps
        :param tb_log_name: name of the TensorBoard run (default: the class name, as SB3 does)
        :param reset_num_timesteps: start a new run: reset the step counter and the run's counters (violations,
            episode costs, updates, the update schedule). False continues a run, also after ``load`` (pass the
            replay buffer back with :meth:`load_replay_buffer`)
        :param progress_bar: show a progress bar (tqdm and rich)
        :return: the trained model
        :raises ValueError: when a step gives a non-finite observation, reward or ``info["cost"]`` (naming the
            step), before that step is stored or learned from
        """
        env_reset = reset_num_timesteps or self._last_obs is None  # _setup_learn resets the env then
        total_timesteps, callback = self._setup_learn(
            total_timesteps, callback, reset_num_timesteps, tb_log_name or type(self).__name__, progress_bar
        )
        assert self.env is not None
        if reset_num_timesteps:
            # A new run: its counters start again (a resumed run, reset_num_timesteps=False, keeps them).
            self._cost_tracker = EpisodeCostTracker(self.n_envs, self._stats_window_size)
            self._steps_since_update = 0
            self._n_updates = 0
            self._plans = None
        elif env_reset or self._cost_tracker.n_envs != self.n_envs:
            # The env started new episodes (after load or set_env): drop the unfinished episodes' sums only.
            self._cost_tracker.reset(self.n_envs)
            self._plans = None
        callback.on_training_start(locals(), globals())
        while self.num_timesteps < total_timesteps:
            if not self._collect_step(callback, log_interval):
                break
            if self.num_timesteps >= self.learning_starts and self._steps_since_update >= self.update_interval:
                self._update_current_progress_remaining(self.num_timesteps, total_timesteps)
                self.train()
                self._steps_since_update = 0
        callback.on_training_end()
        return self

    def _collect_step(self, callback: BaseCallback, log_interval: int) -> bool:
        """One step of every env; returns False when a callback asks to stop."""
        assert self.env is not None and self._last_obs is not None
        check_finite_observation(np.asarray(self._last_obs), "the environment's reset/step")
        actions = self._sample_action()
        with explain_step_errors(type(self).__name__):
            new_obs, rewards, dones, infos = self.env.step(actions)
        where = f"{type(self).__name__} at num_timesteps={self.num_timesteps + self.n_envs}"  # counting this step
        costs = check_step_signals(rewards, infos, where, "the replay buffer or any model update")
        check_finite_observation(np.asarray(new_obs), "the environment's step")
        self.num_timesteps += self.n_envs
        self._steps_since_update += self.n_envs
        callback.update_locals(locals())
        if not callback.on_step():
            return False
        self._update_info_buffer(infos, dones)
        n_finished = len(self._cost_tracker.update(costs, dones))
        next_obs = np.array(new_obs, copy=True)
        for i, done in enumerate(dones):
            if done and infos[i].get("terminal_observation") is not None:
                next_obs[i] = infos[i]["terminal_observation"]
        self.replay_buffer.add(np.asarray(self._last_obs), next_obs, actions, rewards, dones, infos)
        self._last_obs = new_obs  # type: ignore[assignment]
        self._last_episode_starts = dones
        for _ in range(n_finished):
            self._episode_num += 1
            if log_interval is not None and self._episode_num % log_interval == 0:
                self.dump_logs()
        return True

    # ----------------------------------------------------------------------------------------------
    def train(self) -> None:
        """Fit the dynamics, cost and reward models on the replay buffer, then take decoder steps."""
        policy = self.policy
        policy.set_training_mode(True)
        data = self.replay_buffer.all_transitions()
        gen = th.Generator(device=self.device).manual_seed(int(self.num_timesteps) + policy.seed)
        stats = policy.dynamics.fit(
            data.observations, data.actions, data.next_observations, epochs=self.dynamics_epochs,
            batch_size=self.dynamics_batch_size, optimizer=policy.dynamics_optimizer, generator=gen,
        )
        self.logger.record("train/dynamics_loss", stats["train_loss"])
        self.logger.record("train/dynamics_val_mse", stats["val_mse"])
        if policy.cost_model is not None and policy.cost_optimizer is not None:
            cstats = policy.cost_model.fit(
                data.next_observations, data.costs, epochs=self.cost_epochs, batch_size=self.model_batch_size,
                optimizer=policy.cost_optimizer, generator=gen,
            )
            self.logger.record("train/cost_model_loss", cstats["cost_model_loss"])
            self.logger.record("train/cost_model_accuracy", cstats["cost_model_accuracy"])
        if policy.reward_model is not None and policy.reward_optimizer is not None:
            rstats = policy.reward_model.fit(
                data.observations, data.actions, data.next_observations, data.rewards, epochs=self.reward_epochs,
                batch_size=self.model_batch_size, optimizer=policy.reward_optimizer, generator=gen,
            )
            self.logger.record("train/reward_model_loss", rstats["reward_model_loss"])
        if policy.has_decoder and self.decoder_gradient_steps > 0:
            self.train_decoder(gen)
        self._n_updates += 1
        self.logger.record("train/n_updates", self._n_updates)
        policy.set_training_mode(False)

    def train_decoder(self, generator: th.Generator) -> None:
        """Take ``decoder_gradient_steps`` decoder steps on replay states (the decoder part of :meth:`train`).

        Each step samples ``decoder_batch_size`` observations from the replay buffer, solves the latent plan
        ``z_hat`` with the differentiable planner (``decoder_n_samples``, ``decoder_n_elites``,
        ``decoder_kappa``; gradient checkpointing), and ascends ``J = planned return - decoder_cost_weight *
        planned cost`` of ``z_hat`` in the decoder's weights (clipped to ``max_grad_norm``). The dynamics, cost
        and reward models are frozen meanwhile. Logs ``train/decoder_objective``.

        :param generator: the noise generator of the planner and the rollouts (on the policy's device)
        :raises ValueError: when the model has no decoder (``latent_horizon=None``) or the replay buffer is empty
        """
        policy = self.policy
        if policy.decoder_optimizer is None:
            raise ValueError(
                f"{type(self).__name__} has no decoder to train: it plans actions directly (latent_horizon=None)."
            )
        if self.replay_buffer.size() == 0:
            raise ValueError("train_decoder samples replay states: collect some steps (learn) first.")
        self._update_learning_rate(policy.decoder_optimizer)
        frozen = [m for m in (policy.dynamics, policy.cost_model, policy.reward_model) if m is not None]
        for module in frozen:
            module.requires_grad_(False)
        objectives = []
        try:
            for _ in range(self.decoder_gradient_steps):
                obs = self.replay_buffer.sample(self.decoder_batch_size).observations.float()
                z_hat, _ = policy.plan(obs, None, planner=self.decoder_planner, generator=generator, checkpoint=True)
                ret, cost = policy.evaluate(obs, z_hat.unsqueeze(1), generator)  # B x 1 each
                objective = (ret - self.decoder_cost_weight * cost).mean()
                policy.decoder_optimizer.zero_grad()
                (-objective).backward()
                th.nn.utils.clip_grad_norm_(policy.decoder.parameters(), self.max_grad_norm)
                policy.decoder_optimizer.step()
                objectives.append(objective.detach())
        finally:
            for module in frozen:
                module.requires_grad_(True)
        self.logger.record("train/decoder_objective", float(th.stack(objectives).mean()))

    def dump_logs(self) -> None:
        """Write the rollout, planner and time statistics to the logger."""
        assert self.ep_info_buffer is not None
        elapsed = max((time.time_ns() - self.start_time) / 1e9, sys.float_info.epsilon)
        fps = int((self.num_timesteps - self._num_timesteps_at_start) / elapsed)
        self.logger.record("time/episodes", self._episode_num, exclude="tensorboard")
        if len(self.ep_info_buffer) > 0:
            self.logger.record("rollout/ep_rew_mean", safe_mean([ep["r"] for ep in self.ep_info_buffer]))
            self.logger.record("rollout/ep_len_mean", safe_mean([ep["l"] for ep in self.ep_info_buffer]))
        if len(self.ep_cost_buffer) > 0:
            self.logger.record("rollout/ep_cost_mean", safe_mean(list(self.ep_cost_buffer)))
        self.logger.record("rollout/violations", self.total_violations)
        if self._feasible:
            self.logger.record("planner/feasible_fraction", safe_mean(list(self._feasible)))
        if self._plan_times:
            self.logger.record("time/plan_ms", safe_mean(list(self._plan_times)))
        self.logger.record("time/fps", fps)
        self.logger.record("time/time_elapsed", int(elapsed), exclude="tensorboard")
        self.logger.record("time/total_timesteps", self.num_timesteps, exclude="tensorboard")
        self.logger.dump(step=self.num_timesteps)


__all__ = ["BaseMPC"]
