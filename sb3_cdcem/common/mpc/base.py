"""The shared base of the model-based algorithms ``MPCCDCEM`` and ``MPCCEM``.

Algorithm 1 of the paper: seed the replay buffer with random steps, then act with the planner; every
``update_interval`` steps fit the dynamics ensemble (and the learned cost and reward models), then take
decoder steps through the differentiable planner on replay states. The seed data may also come from elsewhere:
logged transitions (:meth:`BaseMPC.add_transitions`) or an existing controller run in the env
(:meth:`BaseMPC.collect_seed_data`), fitted on with :meth:`BaseMPC.fit_models` before ``learn``.
"""

from __future__ import annotations

import io
import pathlib
import sys
import time
from collections import deque
from collections.abc import Callable
from typing import Any, ClassVar, Protocol, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.base_class import BaseAlgorithm, maybe_make_env
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.save_util import load_from_pkl, save_to_pkl
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.common.utils import check_for_correct_spaces, safe_mean, update_learning_rate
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
from sb3_cdcem.common.planning.rollout import check_cost_aggregation, check_cost_particles
from sb3_cdcem.common.type_aliases import (
    CONSTRAINT_MODES,
    COST_AGGREGATIONS,
    COST_PARTICLES,
    FEASIBILITY_OPINIONS,
    PROPAGATIONS,
    WARM_STARTS,
    ConstraintMode,
    CostAggregation,
    CostParticles,
    FeasibilityOpinion,
    Propagation,
    TransitionFn,
    WarmStart,
)
from sb3_cdcem.common.validation import check_bool, check_choice, check_float, check_int, check_positive

SelfBaseMPC = TypeVar("SelfBaseMPC", bound="BaseMPC")


class Predictor(Protocol):
    """A controller with stable-baselines3's ``predict`` (an SB3 model, a rule-based controller)."""

    def predict(
        self, observation: Any, state: Any = ..., episode_start: Any = ..., deterministic: bool = ...
    ) -> tuple[Any, Any]:
        """:return: the actions for the batch of observations ``n_envs x O`` and the controller's new state"""
        ...


Controller = Predictor | Callable[[np.ndarray], np.ndarray]
"""What :meth:`BaseMPC.collect_seed_data` runs: an object with SB3's ``predict`` or a callable ``obs -> actions``
on the batch ``n_envs x O`` (returning ``n_envs x A``)."""


def _finite_index(name: str, values: np.ndarray, what: str) -> None:
    """Refuse NaN / inf in ``values``, naming the argument and the first bad index.

    :param name: the argument's name
    :param values: the array (any shape, first axis the transition index)
    :param what: the method, for the message
    """
    bad = np.argwhere(~np.isfinite(values))
    if bad.size:
        index = tuple(int(i) for i in bad[0])
        at = index[0] if len(index) == 1 else index
        raise ValueError(
            f"{what}: {name} holds a non-finite value ({values[index]}) at index {at} (transition {index[0]}); "
            f"{len(bad)} non-finite entries in all. Drop or repair those transitions: nothing was stored."
        )


class BaseMPC(BaseAlgorithm):
    """Model-predictive control with a learned PETS-style ensemble and a (constrained, differentiable) CEM.

    The shared base of :class:`sb3_cdcem.MPCCDCEM` and :class:`sb3_cdcem.MPCCEM`. Every setting is a
    keyword-only argument *without a default*: the defaults are those of the two algorithms' signatures, each
    written once there. Every setting is checked at construction (also with ``env=None``), before any env step.

    Training counters (``total_violations``, ``ep_cost_buffer``, ``_n_updates``, the update schedule) live in an
    :class:`~sb3_cdcem.common.monitor.EpisodeCostTracker` and attributes that ``save`` / ``load`` keep, so a run
    resumed with ``learn(..., reset_num_timesteps=False)`` keeps counting; ``reset_num_timesteps=True`` starts
    them again, except ``_n_updates``, which counts every model fit of the model's life (as SB3's algorithms do,
    fits by :meth:`fit_models` included).

    Data the planner did not collect: :meth:`add_transitions` stores logged transitions (a building's BMS log),
    :meth:`collect_seed_data` runs an existing controller in the env, and :meth:`fit_models` fits the models on
    the buffer as it is (no ``learn`` needed). ``learning_starts`` counts the transitions already in the buffer:
    once it holds that many, ``learn`` plans from its first step (see ``docs/algorithms/mpc_cdcem.md``).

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
    :param transition_noise: sample the ensemble's predicted transition noise along planned particles (PETS's
        probabilistic propagation); ``False`` propagates each particle on its member's predicted mean, so the
        particles differ only by member (the models' disagreement) and a pessimistic ``cost_aggregation`` is a
        worst case over members, not over noise draws
    :param cost_particles: the particles the planned cost is read off: ``"sampled"`` (those of the return) or
        ``"members"`` (one noise-free particle per elite member, under ``"tsinf"``: the cost is aggregated over the
        members' mean paths while the return stays on the sampled particles)
    :param feasibility_opinion: ``"paper"`` (the paper's Eq. 3: soft top-k of the negated violation) or
        ``"ranked"`` (feasible samples by planned return above every infeasible one; see
        ``docs/algorithms/planner_options.md``); used by ``constraint_mode="soft"``
    :param feasibility_margin: gap between the lowest feasible and the best infeasible score of ``"ranked"``, ``>= 0``
    :param gamma: discount of the planned return
    :param buffer_size: replay buffer size
    :param learning_starts: random steps before the planner acts (the seed data of Algorithm 1). The planner acts
        once this run's ``num_timesteps`` or the transitions stored in the replay buffer (seed data included)
        reach it; model updates start then too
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
        transition_noise: bool,
        cost_particles: CostParticles,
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
            cost_quantile=cost_quantile, cost_std_weight=cost_std_weight, transition_noise=transition_noise,
            cost_particles=cost_particles, feasibility_opinion=feasibility_opinion,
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
        self.transition_noise: bool = transition_noise
        self.cost_particles: CostParticles = cost_particles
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
        check_choice("cost_particles", s["cost_particles"], COST_PARTICLES)
        check_cost_particles(s["cost_particles"], s["propagation"])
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
        check_bool("transition_noise", s["transition_noise"])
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
            transition_noise=self.transition_noise, cost_particles=self.cost_particles, gamma=self.gamma,
            init_std=self.init_std, warm_start=self.warm_start,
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
    def _n_stored(self) -> int:
        """:return: transitions in the replay buffer (over all envs; 0 before the models are set up)"""
        buffer = getattr(self, "replay_buffer", None)
        return 0 if buffer is None else int(buffer.size()) * buffer.n_envs

    def _warmed_up(self) -> bool:
        """Whether ``learning_starts`` is reached: by this run's steps or by the transitions already stored."""
        return self.num_timesteps >= self.learning_starts or self._n_stored() >= self.learning_starts

    def _require_buffer(self, what: str) -> CostReplayBuffer:
        """:return: the replay buffer; a ``ValueError`` when the models are not set up yet"""
        buffer = getattr(self, "replay_buffer", None)
        if buffer is None:
            raise ValueError(
                f"{type(self).__name__}.{what} needs the replay buffer, built with the models: construct the model "
                "with an env (or load it) first."
            )
        return buffer

    def add_transitions(
        self,
        obs: np.ndarray,
        actions: np.ndarray,
        rewards: np.ndarray,
        costs: np.ndarray,
        next_obs: np.ndarray,
        dones: np.ndarray,
        truncated: np.ndarray | None = None,
    ) -> int:
        """Store transitions that the planner did not collect (logged data of an existing controller).

        Everything is checked before anything is stored. The actions are stored as ``learn`` stores them: raw env
        actions (not rescaled to ``[-1, 1]``), which must lie inside the action space (a logged action outside
        it is refused, not clipped: the env might have received another one). The transitions do not count into
        ``num_timesteps`` or the episode-cost statistics (they are not this model's env steps), but they count
        towards ``learning_starts``. With a buffer of ``n_envs > 1`` columns, ``T`` must be a multiple of
        ``n_envs``: env column ``e`` gets the ``e``-th contiguous block of ``T / n_envs`` transitions, so a
        sequence stays in order. When the buffer is full the oldest transitions are overwritten, as in ``learn``.
        Call :meth:`fit_models` afterwards to fit the models on them.

        :param obs: observations ``T x O``
        :param actions: actions ``T x A`` (``T`` when ``A == 1``), in the env's units
        :param rewards: rewards ``T``
        :param costs: per-step constraint costs ``T`` (what ``info["cost"]`` would hold)
        :param next_obs: next observations ``T x O`` (at an episode end, the terminal observation)
        :param dones: ``T`` booleans: the episode ended at this step (terminated or truncated, as a VecEnv's dones)
        :param truncated: ``T`` booleans, the time-limit ends among ``dones`` (stored as SB3 stores
            ``info["TimeLimit.truncated"]``); mark the last step of a log that stops mid-episode as done and
            truncated. ``None``: no truncation
        :return: the number of transitions stored, ``T``
        :raises ValueError: naming the argument, for a wrong shape, a non-finite value (with its index), an action
            outside the action space (with its index), a truncation that is not a done, or ``T`` not a multiple of
            ``n_envs``
        """
        what = f"{type(self).__name__}.add_transitions"
        buffer = self._require_buffer("add_transitions")
        assert isinstance(self.action_space, spaces.Box) and self.observation_space.shape is not None
        obs_dim, act_dim = int(self.observation_space.shape[0]), int(self.action_space.shape[0])

        def as_array(name: str, value: Any) -> np.ndarray:
            try:
                return np.asarray(value, dtype=np.float64)
            except (TypeError, ValueError) as error:
                raise ValueError(
                    f"{what}: {name} must be a numeric array, got {type(value).__name__}: {error}"
                ) from None

        o, o2 = as_array("obs", obs), as_array("next_obs", next_obs)
        if o.ndim != 2 or o.shape[1] != obs_dim or o.shape[0] < 1:
            raise ValueError(f"{what}: obs must have shape T x {obs_dim} (T >= 1 transitions), got {o.shape}.")
        t = o.shape[0]
        a = as_array("actions", actions)
        if act_dim == 1 and a.shape == (t,):
            a = a[:, None]
        arrays = {"obs": o, "actions": a, "next_obs": o2, "rewards": as_array("rewards", rewards),
                  "costs": as_array("costs", costs)}
        expected = {"obs": (t, obs_dim), "actions": (t, act_dim), "next_obs": (t, obs_dim), "rewards": (t,),
                    "costs": (t,)}
        flags: dict[str, np.ndarray] = {}
        for name, value in (("dones", dones), ("truncated", truncated)):
            flag = np.zeros(t, dtype=bool) if value is None else np.asarray(value)
            if flag.shape != (t,):
                raise ValueError(f"{what}: {name} must have shape ({t},) (T = len(obs)), got {flag.shape}.")
            if flag.dtype != np.bool_:
                if not np.issubdtype(flag.dtype, np.number) or not np.all((flag == 0) | (flag == 1)):
                    raise ValueError(f"{what}: {name} must hold booleans (or 0 / 1), got dtype {flag.dtype}.")
                flag = flag.astype(bool)
            flags[name] = flag
        for name, value in arrays.items():
            if value.shape != expected[name]:
                shape = " x ".join(str(n) for n in expected[name])
                raise ValueError(f"{what}: {name} must have shape {shape} (T = len(obs) = {t}), got {value.shape}.")
            _finite_index(name, value, what)
        low, high = self.action_space.low, self.action_space.high
        stored = a.astype(self.action_space.dtype)  # compared as stored, so float64 rounding is no violation
        outside = np.argwhere((stored < low) | (stored > high))
        if outside.size:
            i, j = (int(k) for k in outside[0])
            raise ValueError(
                f"{what}: actions[{i}, {j}] = {a[i, j]} is outside the action space [{low[j]}, {high[j]}] "
                f"({len(outside)} entries outside in all). {type(self).__name__} stores the actions the env received, "
                "in the env's units: pass those (clip them with np.clip(actions, low, high) if the actuator clipped "
                "them), or fix the action space. Nothing was stored."
            )
        bad = np.flatnonzero(flags["truncated"] & ~flags["dones"])
        if bad.size:
            raise ValueError(
                f"{what}: truncated[{int(bad[0])}] is True but dones[{int(bad[0])}] is False: a truncation ends the "
                "episode. Pass dones = terminated | truncated (as a VecEnv's dones)."
            )
        n_envs = buffer.n_envs
        if t % n_envs != 0:
            raise ValueError(
                f"{what}: the buffer has n_envs={n_envs} env columns and T={t} is not a multiple of it: pass a "
                f"multiple (drop the last {t % n_envs} transitions, or add them with the next batch)."
            )

        def columns(x: np.ndarray) -> np.ndarray:  # T x ... -> (T / n_envs) x n_envs x ..., block e in column e
            return np.swapaxes(x.reshape(n_envs, t // n_envs, *x.shape[1:]), 0, 1)

        buffer.extend(
            columns(o), columns(o2), columns(stored), columns(arrays["rewards"]), columns(flags["dones"]),
            columns(arrays["costs"]), columns(flags["truncated"]),
        )
        return t

    def collect_seed_data(
        self,
        controller: Controller,
        n_steps: int,
        env: GymEnv | str | None = None,
        reset_options: dict[str, Any] | None = None,
        deterministic: bool = True,
    ) -> dict[str, float]:
        """Run an existing controller in the env and store its transitions, as ``learn`` stores its own.

        The steps go through ``learn``'s path: the cost contract (``info["cost"]``), the checks of non-finite
        observations, rewards and costs, the terminal observations and time-limit truncations, the episode
        statistics (``ep_info_buffer``, ``ep_cost_buffer``, ``total_violations``). They count into
        ``num_timesteps`` and the update schedule, like ``learning_starts`` random steps, so
        ``learn(..., reset_num_timesteps=False)`` continues the run (and the episode in progress); with
        ``reset_num_timesteps=True`` the stored transitions still count towards ``learning_starts``. No model is
        fitted here: call :meth:`fit_models`. The controller's actions are clipped to the action bounds (as
        ``learn`` clips the planner's); the clipped actions are stored, as the env received them.

        :param controller: an object with SB3's ``predict(obs, state, episode_start, deterministic)`` (an SB3
            model, :class:`~sb3_cdcem.envs.building.controllers.NSUController`), or a callable ``obs -> actions``;
            it gets the batch ``n_envs x O`` and returns ``n_envs x A``
        :param n_steps: transitions to collect (over all envs; rounded up to a multiple of ``n_envs``)
        :param env: ``None``: the model's env (the episode in progress goes on, or it is reset when there is
            none); else another env with the same spaces and ``n_envs`` (wrapped as the model wraps its env,
            reset first, with the VecEnv's seed if one was set by ``VecEnv.seed``: seed it for a reproducible
            collection; the model's env and its episode are left as they were)
        :param reset_options: reset the env first with these options (``VecEnv.set_options``: every env gets them
            for this reset; later automatic resets get none)
        :param deterministic: passed to ``controller.predict``
        :return: ``steps`` (transitions stored), ``episodes`` (finished), ``cost`` (summed), ``violations`` (steps
            with cost > 0)
        :raises ValueError: for a bad controller, ``n_steps``, env or action, and (as ``learn``) for a non-finite
            observation, reward or cost, naming the step
        """
        what = f"{type(self).__name__}.collect_seed_data"
        has_predict = callable(getattr(controller, "predict", None))
        if not (has_predict or callable(controller)):
            raise ValueError(
                f"{what}: controller must have SB3's predict(obs, state, episode_start, deterministic) or be a "
                f"callable obs -> actions, got {controller!r}."
            )
        n_steps = check_int("n_steps", n_steps, minimum=1, fix="Pass the number of transitions to collect.")
        check_bool("deterministic", deterministic)
        if reset_options is not None and not isinstance(reset_options, dict):
            raise ValueError(f"{what}: reset_options must be None or a dict of reset options, got {reset_options!r}.")
        buffer = self._require_buffer("collect_seed_data")
        own = env is None
        if env is None:
            if self.env is None:
                raise ValueError(f"{what}: the model has no env: pass env=..., or call set_env first.")
            target = self.env
        else:
            target = self._wrap_env(maybe_make_env(env, self.verbose), self.verbose)
            check_for_correct_spaces(target, self.observation_space, self.action_space)
            if target.num_envs != buffer.n_envs:
                raise ValueError(
                    f"{what}: env has {target.num_envs} envs, the replay buffer {buffer.n_envs}: pass an env with "
                    f"n_envs={buffer.n_envs}."
                )
            if unwrap_vec_normalize(target) is not None:
                raise ValueError(f"{what}: remove the VecNormalize wrapper ({type(self).__name__} stores raw data).")
        saved = (self.env, self._last_obs, self._last_episode_starts, self._cost_tracker.running.copy())
        if self.ep_info_buffer is None or self.ep_success_buffer is None:
            self.ep_info_buffer = deque(maxlen=self._stats_window_size)
            self.ep_success_buffer = deque(maxlen=self._stats_window_size)
        callback = CallbackList([])
        callback.init_callback(self)
        state: Any = None
        assert isinstance(self.action_space, spaces.Box)
        low, high, act_dim = self.action_space.low, self.action_space.high, int(self.action_space.shape[0])

        def act() -> np.ndarray:
            nonlocal state
            assert self._last_obs is not None
            obs = np.asarray(self._last_obs)
            if has_predict:
                actions, state = controller.predict(  # type: ignore[union-attr]
                    obs, state=state, episode_start=self._last_episode_starts, deterministic=deterministic
                )
            else:
                actions = controller(obs)  # type: ignore[operator]
            out = np.asarray(actions, dtype=np.float64)
            if out.shape == (act_dim,) and target.num_envs == 1:
                out = out[None]
            if out.shape != (target.num_envs, act_dim):
                raise ValueError(
                    f"{what}: the controller returned actions of shape {out.shape} for observations of shape "
                    f"{obs.shape}; expected {target.num_envs} x {act_dim} (n_envs x action dim)."
                )
            if not np.all(np.isfinite(out)):
                raise ValueError(
                    f"{what}: the controller returned a non-finite action {out.tolist()} at num_timesteps="
                    f"{self.num_timesteps + target.num_envs}; nothing of this step was stored."
                )
            return np.clip(out, low, high).astype(self.action_space.dtype)

        tracker = self._cost_tracker
        start = (tracker.total_episodes, tracker.total_violations)
        steps, cost = 0, 0.0
        try:
            if not own:
                self.env, self._last_obs = target, None
            if reset_options is not None or self._last_obs is None:
                if reset_options is not None:
                    target.set_options(reset_options)
                self._last_obs = target.reset()  # type: ignore[assignment]
                self._last_episode_starts = np.ones((target.num_envs,), dtype=bool)
                tracker.reset(target.num_envs)
                self._plans = None
            elif tracker.n_envs != target.num_envs:
                tracker.reset(target.num_envs)
            while steps < n_steps:
                costs = self._collect_step(callback, None, act)
                assert costs is not None  # the empty callback list never stops
                steps += target.num_envs
                cost += float(costs.sum())
        finally:
            if not own:
                self.env, self._last_obs, self._last_episode_starts = saved[0], saved[1], saved[2]
                tracker.running = saved[3]
        return {"steps": steps, "episodes": tracker.total_episodes - start[0],
                "cost": cost, "violations": tracker.total_violations - start[1]}

    def fit_models(self, decoder: bool = False) -> dict[str, float]:
        """Fit the dynamics ensemble and the learned cost and reward models on the replay buffer as it is.

        The fit of an update of ``learn`` (the same epochs, batch sizes, optimizers and seeding), usable right after
        construction or ``load`` (no ``learn`` and no logger needed; nothing is logged, the losses are returned).
        It counts as an update: ``_n_updates`` grows by one (kept by the next ``learn``, as SB3 keeps it) and the
        update schedule starts again, so the next refit comes ``update_interval`` steps later.

        :param decoder: also take the ``decoder_gradient_steps`` decoder steps of an update (they plan on replay
            states with the just-fitted models); only for a model with a decoder (``latent_horizon`` set)
        :return: ``dynamics_loss``, ``dynamics_val_mse``, ``cost_model_loss`` and ``cost_model_accuracy`` (when the
            cost is learned), ``reward_model_loss`` (when the reward is learned), ``decoder_objective`` (decoder
            steps taken), ``n_transitions`` (fitted on) and ``n_updates``
        :raises ValueError: when the replay buffer is empty, or ``decoder=True`` without a decoder
        """
        check_bool("decoder", decoder)
        buffer = self._require_buffer("fit_models")
        if buffer.size() == 0:
            raise ValueError(
                f"{type(self).__name__}.fit_models fits on the replay buffer, which is empty: store data first "
                "(add_transitions, collect_seed_data or learn)."
            )
        policy = self.policy
        if decoder and policy.decoder_optimizer is None:
            raise ValueError(
                f"{type(self).__name__}.fit_models(decoder=True): the model has no decoder (latent_horizon=None); "
                "use decoder=False."
            )
        policy.set_training_mode(True)
        try:
            gen = self._update_generator()
            stats = self._fit(gen)
            if decoder and self.decoder_gradient_steps > 0:
                assert policy.decoder_optimizer is not None
                update_learning_rate(policy.decoder_optimizer, self.lr_schedule(self._current_progress_remaining))
                stats["decoder_objective"] = self._decoder_steps(gen)
        finally:
            policy.set_training_mode(False)
        self._n_updates += 1
        self._steps_since_update = 0
        stats["n_transitions"] = float(self._n_stored())
        stats["n_updates"] = float(self._n_updates)
        return stats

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
        if not self._warmed_up():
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
            episode costs, the update schedule; ``_n_updates`` is kept, as in SB3). False continues a run, also
            after ``load`` (pass the replay buffer back with :meth:`load_replay_buffer`) or
            :meth:`collect_seed_data`. The replay buffer is kept either way: when it already holds
            ``learning_starts`` transitions, the planner acts from the first step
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
            # _n_updates counts every fit of the model's life (fit_models before learn included), as in SB3.
            self._cost_tracker = EpisodeCostTracker(self.n_envs, self._stats_window_size)
            self._steps_since_update = 0
            self._plans = None
        elif env_reset or self._cost_tracker.n_envs != self.n_envs:
            # The env started new episodes (after load or set_env): drop the unfinished episodes' sums only.
            self._cost_tracker.reset(self.n_envs)
            self._plans = None
        callback.on_training_start(locals(), globals())
        while self.num_timesteps < total_timesteps:
            if self._collect_step(callback, log_interval) is None:
                break
            if self._warmed_up() and self._steps_since_update >= self.update_interval:
                self._update_current_progress_remaining(self.num_timesteps, total_timesteps)
                self.train()
                self._steps_since_update = 0
        callback.on_training_end()
        return self

    def _collect_step(
        self, callback: BaseCallback, log_interval: int | None, act: Callable[[], np.ndarray] | None = None
    ) -> np.ndarray | None:
        """One step of every env, stored in the replay buffer.

        :param callback: its ``on_step`` returning False stops (the step is then not stored)
        :param log_interval: episodes between two log dumps (None: no dump)
        :param act: the actions ``n_envs x A`` for ``_last_obs`` (None: :meth:`_sample_action`, random or planned)
        :return: the step's costs ``n_envs``, or None when the callback asks to stop
        """
        assert self.env is not None and self._last_obs is not None
        check_finite_observation(np.asarray(self._last_obs), "the environment's reset/step")
        actions = self._sample_action() if act is None else act()
        with explain_step_errors(type(self).__name__):
            new_obs, rewards, dones, infos = self.env.step(actions)
        where = f"{type(self).__name__} at num_timesteps={self.num_timesteps + self.n_envs}"  # counting this step
        costs = check_step_signals(rewards, infos, where, "the replay buffer or any model update")
        check_finite_observation(np.asarray(new_obs), "the environment's step")
        self.num_timesteps += self.n_envs
        self._steps_since_update += self.n_envs
        callback.update_locals(locals())
        if not callback.on_step():
            return None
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
        return costs

    # ----------------------------------------------------------------------------------------------
    def train(self) -> None:
        """Fit the dynamics, cost and reward models on the replay buffer, then take decoder steps (logged)."""
        policy = self.policy
        policy.set_training_mode(True)
        gen = self._update_generator()
        for key, value in self._fit(gen).items():
            self.logger.record(f"train/{key}", value)
        if policy.has_decoder and self.decoder_gradient_steps > 0:
            self.train_decoder(gen)
        self._n_updates += 1
        self.logger.record("train/n_updates", self._n_updates)
        policy.set_training_mode(False)

    def _update_generator(self) -> th.Generator:
        """The noise generator of one update (fit and decoder steps), seeded by ``num_timesteps`` and the seed."""
        return th.Generator(device=self.device).manual_seed(int(self.num_timesteps) + self.policy.seed)

    def _fit(self, generator: th.Generator) -> dict[str, float]:
        """Fit the dynamics ensemble and the learned cost and reward models on every stored transition.

        :param generator: the generator of the minibatches and bootstraps (on the policy's device)
        :return: the losses (the ``train/`` keys of the logger without the prefix)
        """
        policy = self.policy
        data = self.replay_buffer.all_transitions()
        stats = policy.dynamics.fit(
            data.observations, data.actions, data.next_observations, epochs=self.dynamics_epochs,
            batch_size=self.dynamics_batch_size, optimizer=policy.dynamics_optimizer, generator=generator,
        )
        out = {"dynamics_loss": float(stats["train_loss"]), "dynamics_val_mse": float(stats["val_mse"])}
        if policy.cost_model is not None and policy.cost_optimizer is not None:
            cstats = policy.cost_model.fit(
                data.next_observations, data.costs, epochs=self.cost_epochs, batch_size=self.model_batch_size,
                optimizer=policy.cost_optimizer, generator=generator,
            )
            out["cost_model_loss"] = float(cstats["cost_model_loss"])
            out["cost_model_accuracy"] = float(cstats["cost_model_accuracy"])
        if policy.reward_model is not None and policy.reward_optimizer is not None:
            rstats = policy.reward_model.fit(
                data.observations, data.actions, data.next_observations, data.rewards, epochs=self.reward_epochs,
                batch_size=self.model_batch_size, optimizer=policy.reward_optimizer, generator=generator,
            )
            out["reward_model_loss"] = float(rstats["reward_model_loss"])
        return out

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
        self.logger.record("train/decoder_objective", self._decoder_steps(generator))

    def _decoder_steps(self, generator: th.Generator) -> float:
        """The decoder steps of :meth:`train_decoder` (checked there), without logging.

        :param generator: the noise generator of the planner and the rollouts (on the policy's device)
        :return: the mean objective ``J`` over the steps
        """
        policy = self.policy
        assert policy.decoder_optimizer is not None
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
        return float(th.stack(objectives).mean())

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
