"""MPC-CEM: model predictive control with the plain cross-entropy method (the paper's baseline)."""

from __future__ import annotations

from typing import Any, ClassVar

import torch as th
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, Schedule

from sb3_cdcem.common.models.structure import ModelStructure
from sb3_cdcem.common.mpc.base import BaseMPC
from sb3_cdcem.common.mpc.policies import MPCPolicy
from sb3_cdcem.common.type_aliases import (
    ConstraintMode,
    CostAggregation,
    CostParticles,
    FeasibilityOpinion,
    Propagation,
    TransitionFn,
    WarmStart,
)
from sb3_cdcem.mpc_cem.policies import MlpPolicy


class MPCCEM(BaseMPC):
    """MPC-CEM: PETS-style MPC with plain CEM in the full action space.

    Hard top-k elites on the planned return and no constraint, as the paper's unconstrained baseline.
    ``constraint_mode="hard"`` turns it into the CCE / RCE planner (top-k feasible by return, else the
    k lowest planned costs; with ``cost_aggregation="max"`` the cost is the worst case over particles).
    It shares every model and the planner core with :class:`sb3_cdcem.MPCCDCEM`.

    Papers:

    * PETS: Chua et al. 2018, "Deep Reinforcement Learning in a Handful of Trials using Probabilistic
      Dynamics Models" (the probabilistic ensemble, trajectory sampling and the CEM planner);
    * the baseline of MPC-CDCEM: "Constrained Differentiable Cross-Entropy Method for Safe Model-based
      Reinforcement Learning" (BuildSys 2022), model predictive control with a constrained differentiable
      cross-entropy method;
    * DCEM: Amos & Yarats 2020, "The Differentiable Cross-Entropy Method" (used here only with
      ``kappa > 0`` or a ``latent_horizon``).

    Its defaults differ from :class:`sb3_cdcem.MPCCDCEM` in ``kappa=None``, ``constraint_mode="none"`` and
    ``latent_horizon=None``. Every setting is checked here, before any env step.

    :param policy: ``"MlpPolicy"`` (or the policy class)
    :param env: the environment (gymnasium env, VecEnv or registered id); it must give ``info["cost"]``
        (used for logging, and by ``"hard"`` mode)
    :param learning_rate: Adam learning rate of the decoder (used only with a ``latent_horizon``), constant or
        schedule
    :param n_samples: planner samples per iteration (N)
    :param n_elites: planner elites (k), at most ``n_samples``
    :param n_iterations: planner iterations (M)
    :param kappa: ``None`` (or 0): hard top-k elites, as PETS' CEM; > 0: soft LML elites
    :param alpha: weight of the reward opinion, used only by ``constraint_mode="soft"``, in [0, 1]
    :param constraint_mode: ``"none"`` (MPC-CEM), ``"hard"`` (CCE / RCE: top-k feasible, else lowest cost) or
        ``"soft"``
    :param cost_threshold: a planned trajectory is feasible when its planned cost is at most this (finite)
    :param momentum: momentum of the planner's Gaussian refit, in [0, 1)
    :param horizon: planning horizon H (environment steps, >= 1)
    :param latent_horizon: None: plan the ``horizon x action_dim`` actions directly; an int in [1, horizon]
        plans through a decoder
    :param init_std: initial std of the planner's Gaussian (> 0; latent units, or half action ranges)
    :param warm_start: ``"shift"``, ``"keep"`` or ``"none"``: how the last plan starts the next
    :param ensemble_size: members of the dynamics ensemble (PETS: 7)
    :param n_model_elites: ensemble members used for planning (best validation MSE), at most ``ensemble_size``
    :param n_particles: particles per planner sample in model rollouts (with ``"tsinf"`` a multiple of
        ``n_model_elites``)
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
    :param gamma: discount of the planned return, in [0, 1]
    :param buffer_size: replay buffer size
    :param learning_starts: random steps before the planner acts (the seed data of Algorithm 1), >= 0
    :param update_interval: environment steps between two model (and decoder) updates, >= 1
    :param dynamics_epochs: epochs of ensemble fitting per update (the paper: 50)
    :param dynamics_batch_size: minibatch size of ensemble fitting (the paper: 512)
    :param dynamics_lr: Adam learning rate of the ensemble
    :param cost_epochs: epochs of cost-model fitting per update
    :param reward_epochs: epochs of reward-model fitting per update
    :param model_batch_size: minibatch size of cost and reward model fitting
    :param cost_lr: Adam learning rate of the cost model (the paper: 1e-3)
    :param reward_lr: Adam learning rate of the reward model
    :param decoder_gradient_steps: decoder steps per update (used only with a ``latent_horizon``; 0: none)
    :param decoder_batch_size: replay states per decoder step
    :param decoder_n_samples: planner samples per iteration during decoder steps
    :param decoder_n_elites: planner elites during decoder steps, at most ``decoder_n_samples``
    :param decoder_kappa: LML temperature during decoder steps (> 0 when the decoder trains: the planner must be
        differentiable)
    :param decoder_cost_weight: weight (>= 0) of the planned cost in the decoder's objective ``J = planned
        return - decoder_cost_weight * planned cost``
    :param max_grad_norm: gradient-norm clip of the decoder steps (> 0)
    :param reward_fn: known reward ``fn(obs, action, next_obs)`` on torch tensors, instead of a learned model
    :param cost_fn: known per-step cost ``fn(obs, action, next_obs)`` on torch tensors, instead of a learned
        model
    :param use_env_functions: use the environment's ``torch_reward`` / ``torch_cost`` when it offers them
    :param model_structure: the transition's known structure for the dynamics ensemble
        (:class:`~sb3_cdcem.common.models.ModelStructure`); ``"auto"``: the environment's ``model_structure``
        when it offers one and ``use_env_functions`` is True; ``None``: the ensemble predicts the whole state
        delta
    :param stats_window_size: window of the episode statistics (returns, lengths, costs)
    :param tensorboard_log: TensorBoard log folder
    :param policy_kwargs: extra keywords of the policy (hidden sizes of the models)
    :param verbose: 0 silent, 1 info, 2 debug
    :param seed: random seed
    :param device: ``"auto"``, ``"cpu"`` or ``"cuda"``
    :param _init_setup_model: build the networks at construction
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MlpPolicy": MlpPolicy}  # type: ignore[misc]

    def __init__(
        self,
        policy: str | type[MPCPolicy],
        env: GymEnv | str | None,
        learning_rate: float | Schedule = 1e-4,
        n_samples: int = 500,
        n_elites: int = 50,
        n_iterations: int = 5,
        kappa: float | None = None,
        alpha: float = 0.3,
        constraint_mode: ConstraintMode = "none",
        cost_threshold: float = 0.1,
        momentum: float = 0.1,
        horizon: int = 24,
        latent_horizon: int | None = None,
        init_std: float = 0.5,
        warm_start: WarmStart = "shift",
        ensemble_size: int = 7,
        n_model_elites: int = 5,
        n_particles: int = 5,
        propagation: Propagation = "tsinf",
        cost_aggregation: CostAggregation = "mean",
        cost_quantile: float = 0.9,
        cost_std_weight: float = 1.0,
        transition_noise: bool = True,
        cost_particles: CostParticles = "sampled",
        feasibility_opinion: FeasibilityOpinion = "ranked",
        feasibility_margin: float = 1.0,
        gamma: float = 0.99,
        buffer_size: int = 1_000_000,
        learning_starts: int = 1000,
        update_interval: int = 500,
        dynamics_epochs: int = 50,
        dynamics_batch_size: int = 512,
        dynamics_lr: float = 1e-3,
        cost_epochs: int = 20,
        reward_epochs: int = 20,
        model_batch_size: int = 256,
        cost_lr: float = 1e-3,
        reward_lr: float = 1e-3,
        decoder_gradient_steps: int = 10,
        decoder_batch_size: int = 8,
        decoder_n_samples: int = 100,
        decoder_n_elites: int = 10,
        decoder_kappa: float | None = 1.0,
        decoder_cost_weight: float = 1.0,
        max_grad_norm: float = 1.0,
        reward_fn: TransitionFn | None = None,
        cost_fn: TransitionFn | None = None,
        use_env_functions: bool = True,
        model_structure: ModelStructure | str | None = "auto",
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
    ) -> None:
        super().__init__(
            policy,
            env,
            learning_rate=learning_rate,
            n_samples=n_samples,
            n_elites=n_elites,
            n_iterations=n_iterations,
            kappa=kappa,
            alpha=alpha,
            constraint_mode=constraint_mode,
            cost_threshold=cost_threshold,
            momentum=momentum,
            horizon=horizon,
            latent_horizon=latent_horizon,
            init_std=init_std,
            warm_start=warm_start,
            ensemble_size=ensemble_size,
            n_model_elites=n_model_elites,
            n_particles=n_particles,
            propagation=propagation,
            cost_aggregation=cost_aggregation,
            cost_quantile=cost_quantile,
            cost_std_weight=cost_std_weight,
            transition_noise=transition_noise,
            cost_particles=cost_particles,
            feasibility_opinion=feasibility_opinion,
            feasibility_margin=feasibility_margin,
            gamma=gamma,
            buffer_size=buffer_size,
            learning_starts=learning_starts,
            update_interval=update_interval,
            dynamics_epochs=dynamics_epochs,
            dynamics_batch_size=dynamics_batch_size,
            dynamics_lr=dynamics_lr,
            cost_epochs=cost_epochs,
            reward_epochs=reward_epochs,
            model_batch_size=model_batch_size,
            cost_lr=cost_lr,
            reward_lr=reward_lr,
            decoder_gradient_steps=decoder_gradient_steps,
            decoder_batch_size=decoder_batch_size,
            decoder_n_samples=decoder_n_samples,
            decoder_n_elites=decoder_n_elites,
            decoder_kappa=decoder_kappa,
            decoder_cost_weight=decoder_cost_weight,
            max_grad_norm=max_grad_norm,
            reward_fn=reward_fn,
            cost_fn=cost_fn,
            use_env_functions=use_env_functions,
            model_structure=model_structure,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            policy_kwargs=policy_kwargs,
            verbose=verbose,
            seed=seed,
            device=device,
            _init_setup_model=_init_setup_model,
        )
