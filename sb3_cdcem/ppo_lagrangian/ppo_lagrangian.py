"""PPO-Lagrangian: PPO's clipped surrogate on ``(A_r - lambda A_c) / (1 + lambda)`` (Ray et al. 2019)."""

from __future__ import annotations

import warnings
from typing import Any, ClassVar, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.common.utils import FloatSchedule, explained_variance
from torch.nn import functional as F

from sb3_cdcem.common.on_policy.base import ConstrainedOnPolicyAlgorithm, check_schedule
from sb3_cdcem.common.on_policy.policies import CostActorCriticPolicy
from sb3_cdcem.common.type_aliases import LAGRANGE_METHODS, LagrangeMethod
from sb3_cdcem.common.validation import check_bool, check_choice, check_int, check_positive
from sb3_cdcem.ppo_lagrangian.policies import MlpPolicy

SelfPPOLagrangian = TypeVar("SelfPPOLagrangian", bound="PPOLagrangian")


class PPOLagrangian(ConstrainedOnPolicyAlgorithm):
    """PPO with a Lagrange multiplier on the expected episodic cost (PPO-Lag).

    A. Ray, J. Achiam, D. Amodei, "Benchmarking Safe Exploration in Deep Reinforcement Learning", OpenAI
    2019 (PPO-Lagrangian, here with OmniSafe's defaults); the ``"pid"`` update of the multiplier is the PID
    Lagrangian of A. Stooke, J. Achiam, P. Abbeel, "Responsive Safety in Reinforcement Learning by PID
    Lagrangian Methods", ICML 2020 (arXiv:2007.03964).

    Solves ``max_pi J_r(pi)  s.t.  J_c(pi) <= cost_limit`` by the saddle point of
    ``J_r - lambda (J_c - cost_limit)``: once per rollout the multiplier is updated from that rollout's
    mean episodic cost, then PPO's clipped objective is optimised on the advantage
    ``(A_r - lambda A_c) / (1 + lambda)``, and a cost critic is fitted beside the reward critic.
    The policy step is SB3 PPO's (clipped surrogate, value clipping, early stop on ``target_kl``, the same
    mini-batches); every PPO argument keeps the meaning it has in :class:`stable_baselines3.PPO`. Every
    setting is checked when the model is built (a ``ValueError`` names the setting). The new ones:

    :param policy: policy class or ``"MlpPolicy"`` (a :class:`CostActorCriticPolicy`)
    :param env: environment (or its id); it must put the per-step cost in ``info["cost"]``
    :param cost_limit: budget ``d`` on the expected (undiscounted) episodic cost, finite and ``>= 0``,
        default 25 (OmniSafe)
    :param lagrange_method: ``"gradient"`` (Adam ascent on ``J_c - d``) or ``"pid"`` (Stooke et al. 2020)
    :param lagrange_kwargs: keyword arguments of :class:`sb3_cdcem.common.on_policy.lagrange.LagrangeMultiplier`
        (``init_value`` 0.001, ``lr`` 0.035, ``upper_bound``, ``pid_kp`` 0.1, ``pid_ki`` 0.01, ``pid_kd`` 0.01, ...);
        the update rule is ``lagrange_method``, not a key here
    :param cost_gamma: discount of the costs, in ``[0, 1]`` (``None``: ``gamma``)
    :param cost_gae_lambda: GAE lambda of the cost advantages, in ``[0, 1]`` (``None``: ``gae_lambda``)
    :param cost_vf_coef: weight of the cost critic's loss, ``>= 0`` (``None``: ``vf_coef``)
    :param normalize_cost_advantage: standardise the cost advantages per mini-batch (like the rewards')
    :param expected_episode_length: episode length used by the no-finished-episode fallback of the episodic
        cost estimate (``>= 1``; ``None``: mean Monitor episode length, else the env spec's
        ``max_episode_steps``, else ``n_steps``)
    :param learning_rate: see SB3 PPO (``> 0``, or a schedule)
    :param n_steps: see SB3 PPO (``>= 1``)
    :param batch_size: see SB3 PPO (``>= 1``; ``>= 2`` with ``normalize_advantage``)
    :param n_epochs: see SB3 PPO (``>= 1``)
    :param gamma: see SB3 PPO (in ``[0, 1]``)
    :param gae_lambda: see SB3 PPO (in ``[0, 1]``)
    :param clip_range: see SB3 PPO (``> 0``, or a schedule)
    :param clip_range_vf: see SB3 PPO (``> 0``, a schedule or ``None``; applied to both critics)
    :param normalize_advantage: see SB3 PPO
    :param ent_coef: see SB3 PPO (``>= 0``)
    :param vf_coef: see SB3 PPO (``>= 0``)
    :param max_grad_norm: see SB3 PPO (``> 0``)
    :param use_sde: see SB3 PPO
    :param sde_sample_freq: see SB3 PPO
    :param rollout_buffer_class: a :class:`CostRolloutBuffer` subclass (``None``: CostRolloutBuffer)
    :param rollout_buffer_kwargs: see SB3 PPO
    :param target_kl: see SB3 PPO (``> 0`` or ``None``)
    :param stats_window_size: see SB3 PPO (also the window of ``rollout/ep_cost_mean``)
    :param tensorboard_log: see SB3 PPO
    :param policy_kwargs: see SB3 PPO (plus ``cost_net_arch``)
    :param verbose: see SB3 PPO
    :param seed: see SB3 PPO
    :param device: see SB3 PPO
    :param _init_setup_model: see SB3 PPO
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MlpPolicy": MlpPolicy}
    clip_range: Schedule
    clip_range_vf: Schedule | None

    def __init__(
        self,
        policy: str | type[CostActorCriticPolicy],
        env: GymEnv | str | None,
        cost_limit: float = 25.0,
        lagrange_method: LagrangeMethod = "gradient",
        lagrange_kwargs: dict[str, Any] | None = None,
        cost_gamma: float | None = None,
        cost_gae_lambda: float | None = None,
        cost_vf_coef: float | None = None,
        normalize_cost_advantage: bool = True,
        expected_episode_length: int | None = None,
        learning_rate: float | Schedule = 3e-4,
        n_steps: int = 2048,
        batch_size: int = 64,
        n_epochs: int = 10,
        gamma: float = 0.99,
        gae_lambda: float = 0.95,
        clip_range: float | Schedule = 0.2,
        clip_range_vf: float | Schedule | None = None,
        normalize_advantage: bool = True,
        ent_coef: float = 0.0,
        vf_coef: float = 0.5,
        max_grad_norm: float = 0.5,
        use_sde: bool = False,
        sde_sample_freq: int = -1,
        rollout_buffer_class: type[RolloutBuffer] | None = None,
        rollout_buffer_kwargs: dict[str, Any] | None = None,
        target_kl: float | None = None,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
    ):
        self.lagrange_method: LagrangeMethod = check_choice(
            "lagrange_method", lagrange_method, LAGRANGE_METHODS,
            fix="Use 'gradient' (dual gradient ascent, Ray et al. 2019) or 'pid' (Stooke et al. 2020).")
        if lagrange_kwargs is not None and "method" in lagrange_kwargs:
            raise ValueError(
                f"lagrange_kwargs must not hold 'method' (got {lagrange_kwargs['method']!r}); pass the update rule "
                "as lagrange_method=..."
            )
        self.normalize_advantage = check_bool("normalize_advantage", normalize_advantage)
        self.normalize_cost_advantage = check_bool("normalize_cost_advantage", normalize_cost_advantage)
        self.batch_size = check_int(
            "batch_size", batch_size, 2 if self.normalize_advantage else 1,
            fix="It is the mini-batch size; advantage normalisation needs at least 2 samples per mini-batch "
                "(see https://github.com/DLR-RM/stable-baselines3/issues/440).")
        self.n_epochs = check_int("n_epochs", n_epochs, 1, fix="It is the number of PPO epochs per rollout (e.g. 10).")
        self.clip_range = check_schedule("clip_range", clip_range)  # type: ignore[assignment]  # a Schedule from _setup_model on
        self.clip_range_vf = None if clip_range_vf is None else check_schedule(  # type: ignore[assignment]
            "clip_range_vf", clip_range_vf, fix="Pass a number > 0, a schedule, or None for no value clipping.")
        self.target_kl = None if target_kl is None else check_positive(
            "target_kl", target_kl, fix="Pass a KL bound > 0 for early stopping (e.g. 0.02), or None.")
        super().__init__(
            policy,
            env,
            learning_rate=learning_rate,
            n_steps=n_steps,
            gamma=gamma,
            gae_lambda=gae_lambda,
            ent_coef=ent_coef,
            vf_coef=vf_coef,
            max_grad_norm=max_grad_norm,
            use_sde=check_bool("use_sde", use_sde),
            sde_sample_freq=sde_sample_freq,
            cost_limit=cost_limit,
            cost_gamma=cost_gamma,
            cost_gae_lambda=cost_gae_lambda,
            cost_vf_coef=cost_vf_coef,
            expected_episode_length=expected_episode_length,
            lagrange_kwargs={"method": self.lagrange_method, **(lagrange_kwargs or {})},
            rollout_buffer_class=rollout_buffer_class,
            rollout_buffer_kwargs=rollout_buffer_kwargs,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            policy_kwargs=policy_kwargs,
            verbose=verbose,
            seed=seed,
            device=device,
            _init_setup_model=False,
        )
        if self.env is not None:
            buffer_size = self.env.num_envs * self.n_steps
            if self.normalize_advantage and buffer_size < 2:
                raise ValueError(
                    f"n_steps * n_envs must be > 1 when normalize_advantage is True (the advantages of one sample "
                    f"have no spread), got n_steps={self.n_steps} and n_envs={self.env.num_envs}."
                )
            if buffer_size % self.batch_size > 0:
                warnings.warn(
                    f"You have specified a mini-batch size of {self.batch_size}, but because the rollout buffer is "
                    f"of size n_steps * n_envs = {buffer_size}, after every {buffer_size // self.batch_size} "
                    f"untruncated mini-batches there will be a truncated mini-batch of size "
                    f"{buffer_size % self.batch_size}. We recommend a batch_size that is a factor of "
                    f"n_steps * n_envs (n_steps={self.n_steps}, n_envs={self.env.num_envs}).",
                    stacklevel=2,
                )
        if _init_setup_model:
            self._setup_model()

    def _setup_model(self) -> None:
        super()._setup_model()
        # PPO's schedules of the policy and value clipping.
        self.clip_range = FloatSchedule(self.clip_range)
        if self.clip_range_vf is not None:
            self.clip_range_vf = FloatSchedule(self.clip_range_vf)

    def train(self) -> None:
        """Update the multiplier from the rollout's episodic cost, then run PPO epochs on the penalised advantage."""
        episode_cost = self.rollout_episode_cost()
        lam = self.lagrange.update(episode_cost)

        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)
        clip_range = self.clip_range(self._current_progress_remaining)
        clip_range_vf = None
        if self.clip_range_vf is not None:
            clip_range_vf = self.clip_range_vf(self._current_progress_remaining)

        entropy_losses, pg_losses, value_losses, cost_value_losses, clip_fractions = [], [], [], [], []
        approx_kl_divs: list[float] = []
        continue_training = True
        loss = th.zeros(())
        for epoch in range(self.n_epochs):
            approx_kl_divs = []
            for data in self.cost_rollout_buffer.get(self.batch_size):
                actions = data.actions
                if isinstance(self.action_space, spaces.Discrete):
                    actions = data.actions.long().flatten()
                values, cost_values, log_prob, entropy = self.policy.evaluate_actions_with_cost(
                    data.observations, actions
                )
                values, cost_values = values.flatten(), cost_values.flatten()

                adv_r, adv_c = data.advantages, data.cost_advantages
                if len(adv_r) > 1:
                    if self.normalize_advantage:
                        adv_r = (adv_r - adv_r.mean()) / (adv_r.std() + 1e-8)
                    if self.normalize_cost_advantage:
                        adv_c = (adv_c - adv_c.mean()) / (adv_c.std() + 1e-8)
                advantages = (adv_r - lam * adv_c) / (1.0 + lam)

                ratio = th.exp(log_prob - data.old_log_prob)
                clipped_ratio = th.clamp(ratio, 1 - clip_range, 1 + clip_range)
                policy_loss = -th.min(advantages * ratio, advantages * clipped_ratio).mean()
                pg_losses.append(policy_loss.item())
                clip_fractions.append(th.mean((th.abs(ratio - 1) > clip_range).float()).item())

                if clip_range_vf is None:
                    values_pred, cost_values_pred = values, cost_values
                else:
                    values_pred = data.old_values + th.clamp(values - data.old_values, -clip_range_vf, clip_range_vf)
                    cost_values_pred = data.old_cost_values + th.clamp(
                        cost_values - data.old_cost_values, -clip_range_vf, clip_range_vf
                    )
                value_loss = F.mse_loss(data.returns, values_pred)
                cost_value_loss = F.mse_loss(data.cost_returns, cost_values_pred)
                value_losses.append(value_loss.item())
                cost_value_losses.append(cost_value_loss.item())

                entropy_loss = -th.mean(-log_prob) if entropy is None else -th.mean(entropy)
                entropy_losses.append(entropy_loss.item())

                loss = (policy_loss + self.ent_coef * entropy_loss + self.vf_coef * value_loss
                        + self.cost_vf_coef * cost_value_loss)

                with th.no_grad():
                    log_ratio = log_prob - data.old_log_prob
                    approx_kl_div = th.mean((th.exp(log_ratio) - 1) - log_ratio).item()
                    approx_kl_divs.append(approx_kl_div)
                if self.target_kl is not None and approx_kl_div > 1.5 * self.target_kl:
                    continue_training = False
                    if self.verbose >= 1:
                        print(f"Early stopping at step {epoch} due to reaching max kl: {approx_kl_div:.2f}")
                    break

                self.policy.optimizer.zero_grad()
                loss.backward()
                th.nn.utils.clip_grad_norm_(self.policy.parameters(), self.max_grad_norm)
                self.policy.optimizer.step()

            self._n_updates += 1
            if not continue_training:
                break

        rb = self.cost_rollout_buffer
        self.logger.record("train/entropy_loss", np.mean(entropy_losses))
        self.logger.record("train/policy_gradient_loss", np.mean(pg_losses))
        self.logger.record("train/value_loss", np.mean(value_losses))
        self.logger.record("train/cost_value_loss", np.mean(cost_value_losses))
        self.logger.record("train/approx_kl", np.mean(approx_kl_divs) if approx_kl_divs else 0.0)
        self.logger.record("train/clip_fraction", np.mean(clip_fractions))
        self.logger.record("train/loss", loss.item())
        self.logger.record("train/explained_variance", explained_variance(rb.values.flatten(), rb.returns.flatten()))
        self.logger.record("train/cost_explained_variance",
                           explained_variance(rb.cost_values.flatten(), rb.cost_returns.flatten()))
        self.logger.record("train/lagrange_multiplier", lam)
        self.logger.record("train/episode_cost_estimate", episode_cost)
        self.logger.record("train/cost_advantage_mean", float(np.mean(rb.cost_advantages)))
        if hasattr(self.policy, "log_std"):
            self.logger.record("train/std", th.exp(self.policy.log_std).mean().item())
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/clip_range", clip_range)
        if clip_range_vf is not None:
            self.logger.record("train/clip_range_vf", clip_range_vf)

    def learn(
        self: SelfPPOLagrangian,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 1,
        tb_log_name: str = "PPOLagrangian",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfPPOLagrangian:
        return super().learn(
            total_timesteps=total_timesteps,
            callback=callback,
            log_interval=log_interval,
            tb_log_name=tb_log_name,
            reset_num_timesteps=reset_num_timesteps,
            progress_bar=progress_bar,
        )
