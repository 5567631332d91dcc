"""The policy of the MPC algorithms: learned models, an action decoder, and the planner.

``MPCPolicy`` holds every learned piece of an MPC agent (dynamics ensemble, constraint-cost model,
reward model, action decoder and their optimizers) so that SB3's ``save``/``load`` store them
together, and it plans with :func:`sb3_cdcem.common.planning.cem.cem_optimize` in ``predict``.

Shapes: ``B`` observations (one per env), ``N`` planner samples, ``H`` horizon, ``A`` action dim,
``D`` decision dim (``H_l * A`` in the latent space, ``H * A`` in the full action space).
"""

from __future__ import annotations

from dataclasses import asdict
from typing import Any

import numpy as np
import torch as th
import torch.utils.checkpoint
from gymnasium import spaces
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import Schedule

from sb3_cdcem.common.models.cost_reward import CostModel, RewardModel
from sb3_cdcem.common.models.ensemble import ProbabilisticEnsemble
from sb3_cdcem.common.models.structure import ModelStructure, StructuredDynamics
from sb3_cdcem.common.planning.cem import CEMConfig, CEMInfo, cem_optimize
from sb3_cdcem.common.planning.decoder import ActionDecoder, IdentityDecoder
from sb3_cdcem.common.planning.rollout import check_cost_aggregation, check_cost_particles, model_rollout
from sb3_cdcem.common.type_aliases import WARM_STARTS, TransitionFn
from sb3_cdcem.common.validation import check_bool


class MPCPolicy(BasePolicy):
    """Models, decoder and planner of an MPC agent (``MlpPolicy`` of ``MPCCDCEM`` and ``MPCCEM``).

    :param observation_space: a flat ``Box`` observation space
    :param action_space: a bounded ``Box`` action space
    :param lr_schedule: learning-rate schedule of the decoder (SB3's ``learning_rate``)
    :param planner: settings of the planner used to act
    :param horizon: planning horizon H (environment steps)
    :param latent_horizon: latent horizon H_l; ``None`` plans in the full action space (no decoder)
    :param ensemble_size: members of the dynamics ensemble
    :param n_model_elites: members used for planning, chosen by validation error
    :param dynamics_hidden: hidden sizes of each dynamics member
    :param cost_hidden: hidden sizes of the constraint-cost classifier
    :param reward_hidden: hidden sizes of the reward model
    :param decoder_hidden: hidden sizes of the action decoder
    :param decoder_hold_gain: gain of the decoder's zero-order-hold skip connection (0: a plain MLP)
    :param dynamics_lr: Adam learning rate of the dynamics ensemble
    :param cost_lr: Adam learning rate of the cost model
    :param reward_lr: Adam learning rate of the reward model
    :param learn_cost: build a learned cost model (False when a known cost function is used)
    :param learn_reward: build a learned reward model (False when a known reward function is used)
    :param n_particles: particles per planner sample in model rollouts
    :param propagation: trajectory sampling of the rollouts: ``"ts1"``, ``"tsinf"`` or ``"expectation"``
    :param cost_aggregation: how a sample's planned cost is read off its particles: ``"mean"``, ``"max"`` (the
        worst case, RCE), ``"quantile"`` (the upper ``cost_quantile``) or ``"mean_std"`` (mean plus
        ``cost_std_weight`` stds); see :func:`~sb3_cdcem.common.planning.rollout.aggregate_cost`
    :param cost_quantile: the quantile of ``cost_aggregation="quantile"``, in ``(0, 1]``
    :param cost_std_weight: the std weight of ``cost_aggregation="mean_std"``, ``>= 0``
    :param transition_noise: sample the ensemble's predicted transition noise along planned particles (PETS's
        probabilistic propagation); ``False`` propagates each particle on its member's predicted mean, so the
        particles differ only by member (the models' disagreement) and a pessimistic ``cost_aggregation`` is a
        worst case over members, not over noise draws
    :param cost_particles: the particles the planned cost is read off: ``"sampled"`` (those of the return) or
        ``"members"`` (one noise-free particle per elite member, under ``"tsinf"``: the cost is aggregated over the
        members' mean paths while the return stays on the sampled particles)
    :param gamma: discount of the planned return
    :param init_std: initial std of the planner's Gaussian (in latent or action units)
    :param warm_start: ``"shift"`` the last plan by one step, ``"keep"`` it, or ``"none"``
    :param model_structure: the transition's known structure (:class:`~sb3_cdcem.common.models.ModelStructure`):
        the ensemble then predicts its targets from its features and the rest is computed exactly; ``None``:
        the ensemble predicts the whole state delta
    """

    latent_low: th.Tensor
    latent_high: th.Tensor
    latent_centre: th.Tensor
    latent_init_std: th.Tensor
    decoder: ActionDecoder | IdentityDecoder

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        lr_schedule: Schedule,
        planner: CEMConfig | None = None,
        horizon: int = 24,
        latent_horizon: int | None = 4,
        ensemble_size: int = 7,
        n_model_elites: int = 5,
        dynamics_hidden: tuple[int, ...] = (64, 64, 64),
        cost_hidden: tuple[int, ...] = (128, 128),
        reward_hidden: tuple[int, ...] = (128, 128),
        decoder_hidden: tuple[int, ...] = (256, 256),
        decoder_hold_gain: float = 2.0,
        dynamics_lr: float = 1e-3,
        cost_lr: float = 1e-3,
        reward_lr: float = 1e-3,
        learn_cost: bool = True,
        learn_reward: bool = True,
        n_particles: int = 5,
        propagation: str = "tsinf",
        cost_aggregation: str = "mean",
        cost_quantile: float = 0.9,
        cost_std_weight: float = 1.0,
        transition_noise: bool = True,
        cost_particles: str = "sampled",
        gamma: float = 0.99,
        init_std: float = 0.5,
        warm_start: str = "shift",
        model_structure: ModelStructure | None = None,
    ) -> None:
        super().__init__(observation_space, action_space, squash_output=False)
        assert isinstance(observation_space, spaces.Box) and isinstance(action_space, spaces.Box)
        if horizon < 1:
            raise ValueError(f"horizon must be >= 1, got {horizon}.")
        if latent_horizon is not None and not 1 <= latent_horizon <= horizon:
            raise ValueError(f"latent_horizon must lie in [1, horizon={horizon}] or be None, got {latent_horizon}.")
        if warm_start not in WARM_STARTS:
            raise ValueError(f"warm_start must be one of {WARM_STARTS}, got {warm_start!r}.")
        if init_std <= 0:
            raise ValueError(f"init_std must be > 0, got {init_std}.")
        self.planner = planner if planner is not None else CEMConfig()
        self.horizon = horizon
        self.latent_horizon = latent_horizon
        self.n_particles = n_particles
        self.propagation = propagation
        self.cost_aggregation = cost_aggregation
        self.cost_quantile, self.cost_std_weight = check_cost_aggregation(cost_aggregation, cost_quantile,
                                                                          cost_std_weight)
        self.transition_noise = check_bool("transition_noise", transition_noise)
        check_cost_particles(cost_particles, propagation)
        self.cost_particles = cost_particles
        self.gamma = gamma
        self.init_std = init_std
        self.warm_start = warm_start
        self._init_kwargs = dict(
            horizon=horizon, latent_horizon=latent_horizon, ensemble_size=ensemble_size, n_model_elites=n_model_elites,
            dynamics_hidden=dynamics_hidden, cost_hidden=cost_hidden, reward_hidden=reward_hidden,
            decoder_hidden=decoder_hidden, decoder_hold_gain=decoder_hold_gain,
            dynamics_lr=dynamics_lr, cost_lr=cost_lr, reward_lr=reward_lr,
            learn_cost=learn_cost, learn_reward=learn_reward, n_particles=n_particles, propagation=propagation,
            cost_aggregation=cost_aggregation, cost_quantile=cost_quantile, cost_std_weight=cost_std_weight,
            transition_noise=transition_noise, cost_particles=cost_particles, gamma=gamma, init_std=init_std,
            warm_start=warm_start, model_structure=model_structure,
        )
        obs_dim = int(np.prod(observation_space.shape))
        act_dim = int(np.prod(action_space.shape))
        self.obs_dim, self.act_dim = obs_dim, act_dim
        ensemble_kwargs: dict[str, Any] = dict(
            ensemble_size=ensemble_size, n_elites=n_model_elites, hidden_sizes=dynamics_hidden
        )
        self.dynamics: ProbabilisticEnsemble | StructuredDynamics = (
            ProbabilisticEnsemble(obs_dim, act_dim, **ensemble_kwargs) if model_structure is None
            else StructuredDynamics(model_structure, obs_dim, act_dim, **ensemble_kwargs)
        )
        self.cost_model = CostModel(obs_dim, hidden_sizes=cost_hidden) if learn_cost else None
        self.reward_model = RewardModel(obs_dim, act_dim, hidden_sizes=reward_hidden) if learn_reward else None
        low, high = action_space.low.reshape(-1), action_space.high.reshape(-1)
        if latent_horizon is None:
            self.decoder = IdentityDecoder(None, act_dim, horizon, low, high)
            self.register_buffer("latent_low", th.as_tensor(np.tile(low, horizon), dtype=th.float32))
            self.register_buffer("latent_high", th.as_tensor(np.tile(high, horizon), dtype=th.float32))
            scale = th.as_tensor(np.tile((high - low) / 2.0, horizon), dtype=th.float32)
            self.register_buffer("latent_centre", th.as_tensor(np.tile((high + low) / 2.0, horizon), dtype=th.float32))
        else:
            self.decoder = ActionDecoder(
                latent_horizon, act_dim, horizon, low, high, hidden_sizes=decoder_hidden, hold_gain=decoder_hold_gain
            )
            dim = latent_horizon * act_dim
            self.register_buffer("latent_low", -th.ones(dim))
            self.register_buffer("latent_high", th.ones(dim))
            scale = th.ones(dim)
            self.register_buffer("latent_centre", th.zeros(dim))
        self.register_buffer("latent_init_std", init_std * scale)
        self.dynamics_optimizer = th.optim.Adam(self.dynamics.parameters(), lr=dynamics_lr)
        self.cost_optimizer = th.optim.Adam(self.cost_model.parameters(), lr=cost_lr) if self.cost_model else None
        self.reward_optimizer = (
            th.optim.Adam(self.reward_model.parameters(), lr=reward_lr) if self.reward_model else None
        )
        decoder_params = list(self.decoder.parameters())
        self.decoder_optimizer = th.optim.Adam(decoder_params, lr=lr_schedule(1)) if decoder_params else None
        self.reward_fn: TransitionFn | None = None
        self.cost_fn: TransitionFn | None = None
        self.seed = 0
        self._generator: th.Generator | None = None
        self._last_plan: th.Tensor | None = None
        self.last_info: CEMInfo | None = None

    # ----------------------------------------------------------------------------------------------
    @property
    def latent_dim(self) -> int:
        """Dimension D of the planner's decision variable."""
        return int(self.latent_low.numel())

    @property
    def has_decoder(self) -> bool:
        """Whether plans go through a learned decoder (MPC-CDCEM) or not (MPC-CEM)."""
        return self.decoder_optimizer is not None

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(self._init_kwargs)
        data["planner"] = CEMConfig(**asdict(self.planner))
        return data

    def set_functions(self, reward_fn: TransitionFn | None, cost_fn: TransitionFn | None) -> None:
        """Set the reward and per-step cost functions used in model rollouts.

        :param reward_fn: known reward function, or None to use the learned reward model
        :param cost_fn: known per-step cost function, or None to use the learned cost model

        A model without a learned reward (or cost) model and without the function cannot plan; ``act``
        raises then.
        """
        self.reward_fn, self.cost_fn = reward_fn, cost_fn

    def _reward(self, obs: th.Tensor, action: th.Tensor, next_obs: th.Tensor) -> th.Tensor:
        if self.reward_fn is not None:
            return self.reward_fn(obs, action, next_obs)
        assert self.reward_model is not None
        return self.reward_model(obs, action, next_obs)

    def _cost(self, obs: th.Tensor, action: th.Tensor, next_obs: th.Tensor) -> th.Tensor:
        if self.cost_fn is not None:
            return self.cost_fn(obs, action, next_obs)
        assert self.cost_model is not None
        return self.cost_model.probability(next_obs)

    def generator(self) -> th.Generator:
        """The planner's noise generator (on the policy's device), created on first use from ``seed``."""
        if self._generator is None or self._generator.device != self.device:
            self._generator = th.Generator(device=self.device).manual_seed(self.seed)
        return self._generator

    # ----------------------------------------------------------------------------------------------
    def evaluate(
        self,
        obs: th.Tensor,
        latent: th.Tensor,
        generator: th.Generator | None = None,
        noise: th.Tensor | None = None,
    ) -> tuple[th.Tensor, th.Tensor]:
        """Planned return and planned constraint cost of latent plans (the planner's objective).

        :param obs: start observations ``B x O``
        :param latent: latent plans ``B x N x D``
        :param generator: noise generator of the rollouts (default: the policy's)
        :param noise: transition noise ``H x (P * B * N) x T`` or ``H x P x 1 x T`` to reuse (see
            ``model_rollout``), or None
        :return: planned return ``B x N`` and planned cost ``B x N``
        """
        actions = self.decoder(latent)  # B x N x H x A
        return model_rollout(
            self.dynamics, obs, actions, self._reward, self._cost, gamma=self.gamma, n_particles=self.n_particles,
            propagation=self.propagation, cost_aggregation=self.cost_aggregation, cost_quantile=self.cost_quantile,
            cost_std_weight=self.cost_std_weight, generator=generator if generator is not None else self.generator(),
            noise=noise, deterministic=not self.transition_noise, cost_particles=self.cost_particles,
        )

    def plan(
        self,
        obs: th.Tensor,
        mean: th.Tensor | None = None,
        planner: CEMConfig | None = None,
        generator: th.Generator | None = None,
        checkpoint: bool = False,
    ) -> tuple[th.Tensor, CEMInfo]:
        """Solve for the latent plan from each observation (differentiable when gradients are enabled).

        :param obs: observations ``B x O``
        :param mean: initial means ``B x D`` (warm start), or None to start from the centre
        :param planner: planner settings (default: the acting planner)
        :param generator: noise generator (default: the policy's)
        :param checkpoint: keep only each planner iteration's samples and scores for the backward pass and
            recompute the rollouts there (gradient checkpointing): memory of one iteration instead of M
        :return: latent plan means ``B x D`` and the planner's diagnostics
        """
        config = planner if planner is not None else self.planner
        if mean is None:
            mean = self.latent_centre.expand(obs.shape[0], -1)
        std = self.latent_init_std.expand(obs.shape[0], -1)
        gen = generator if generator is not None else self.generator()
        # Common random numbers: one draw of transition noise serves every planner iteration and every
        # candidate (particle p of every action sequence sees the same noise path), so that plans are
        # compared under the same model randomness, and the draws cost H x P x O, not M x H x P x B x N x O.
        shape = (self.horizon, self.n_particles, 1, self.dynamics.target_dim)
        noise = (th.randn(shape, generator=gen, device=gen.device, dtype=obs.dtype).to(obs.device)
                 if self.transition_noise else None)

        def objective(z: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
            if not (checkpoint and th.is_grad_enabled()):
                return self.evaluate(obs, z, gen, noise)
            # The recomputation in the backward pass must draw what the forward pass drew (ts1 members).
            saved, calls = gen.get_state(), [0]

            def run(z_: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
                calls[0] += 1
                if calls[0] == 1:
                    return self.evaluate(obs, z_, gen, noise)
                current = gen.get_state()
                gen.set_state(saved)
                try:
                    return self.evaluate(obs, z_, gen, noise)
                finally:
                    gen.set_state(current)

            out = torch.utils.checkpoint.checkpoint(run, z, use_reentrant=False)
            return out[0], out[1]

        result = cem_optimize(
            objective, mean, std, config, lower=self.latent_low,
            upper=self.latent_high, maximize=True, generator=gen, return_info=True,
        )
        assert isinstance(result, tuple)
        return result

    def shift(self, plan: th.Tensor) -> th.Tensor:
        """The warm start for the next step from the last plan ``B x D``."""
        if self.warm_start == "none":
            return self.latent_centre.expand_as(plan)
        if self.warm_start == "keep" or self.has_decoder:
            # A latent plan has no time axis to shift along: it is kept as it is.
            return plan
        a = self.act_dim
        return th.cat([plan[:, a:], self.latent_centre[-a:].expand(plan.shape[0], -1)], dim=1)

    def _predict(self, observation: th.Tensor | dict[str, th.Tensor], deterministic: bool = False) -> th.Tensor:
        assert isinstance(observation, th.Tensor), "MPC policies take flat vector observations"
        actions, _ = self.act(observation, None, None, deterministic)
        return actions

    def act(
        self,
        obs: th.Tensor,
        warm: th.Tensor | None,
        episode_start: np.ndarray | None,
        deterministic: bool,
    ) -> tuple[th.Tensor, th.Tensor]:
        """Plan from observations and return the first actions and the plans.

        :param obs: observations ``B x O``
        :param warm: previous plans ``B x D`` or None
        :param episode_start: boolean array ``B``: where True the warm start is reset
        :param deterministic: re-seed the planner's noise so that the action is a function of the inputs
        :return: actions ``B x A`` and plans ``B x D``
        """
        if not bool(th.isfinite(obs).all()):
            raise ValueError(
                "Non-finite observation (NaN or inf) passed to predict(). Check the environment, or wrap it with "
                "stable_baselines3.common.vec_env.VecCheckNan to find the step that produces it."
            )
        if (self.reward_fn is None and self.reward_model is None) or (self.cost_fn is None and self.cost_model is None):
            raise ValueError(
                "This model plans with the environment's torch_reward/torch_cost functions, which are not saved "
                "with it: load it with env=... (or call set_env) before predicting."
            )
        mean = None
        if warm is not None:
            mean = self.shift(warm)
            if episode_start is not None and np.any(episode_start):
                reset = th.as_tensor(np.asarray(episode_start, dtype=bool), device=self.device).unsqueeze(-1)
                mean = th.where(reset, self.latent_centre.expand_as(mean), mean)
        generator = th.Generator(device=self.device).manual_seed(self.seed) if deterministic else None
        with th.no_grad():
            plan, info = self.plan(obs, mean, generator=generator)
            actions = self.decoder(plan.unsqueeze(1))[:, 0, 0]  # B x A
        self.last_info = info
        return actions, plan

    def predict(
        self,
        observation: np.ndarray | dict[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """Plan an action for each observation (SB3's ``predict``).

        The returned ``state`` is the plan, to pass back with the next observation (``evaluate_policy`` does):
        it warm-starts the planner, and ``episode_start`` resets it. With ``state=None`` the policy warm-starts
        from the plan of its previous call when the batch size matches.

        :param observation: observation(s), ``O`` or ``B x O``
        :param state: previous plans as returned by the last call, or None
        :param episode_start: boolean array ``B`` marking the first step of an episode
        :param deterministic: same action for the same observation, plan and seed
        :return: actions (``A`` or ``B x A``, in the action space's bounds) and the new plans
        """
        self.set_training_mode(False)
        obs_tensor, vectorized = self.obs_to_tensor(observation)
        assert isinstance(obs_tensor, th.Tensor) and isinstance(self.action_space, spaces.Box)
        obs_tensor = obs_tensor.float().reshape(obs_tensor.shape[0], -1)
        warm: th.Tensor | None = None
        if state is not None:
            warm = th.as_tensor(state[0], device=self.device, dtype=th.float32)
        elif self._last_plan is not None and self._last_plan.shape[0] == obs_tensor.shape[0]:
            warm = self._last_plan
        if warm is not None and warm.shape != (obs_tensor.shape[0], self.latent_dim):
            warm = None
        actions, plan = self.act(obs_tensor, warm, episode_start, deterministic)
        self._last_plan = plan
        actions_np = actions.cpu().numpy().reshape((-1, *self.action_space.shape))
        assert isinstance(self.action_space, spaces.Box)
        actions_np = np.clip(actions_np, self.action_space.low, self.action_space.high)
        if not vectorized:
            actions_np = actions_np.squeeze(axis=0)
        return actions_np, (plan.cpu().numpy(),)
