"""Constrained Policy Optimization (Achiam, Held, Tamar and Abbeel 2017) on SB3's on-policy machinery."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, ClassVar, NamedTuple, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.distributions import DiagGaussianDistribution
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.common.utils import explained_variance
from torch.nn import functional as F
from torch.nn.utils import parameters_to_vector, vector_to_parameters

from sb3_cdcem.common.on_policy.base import ConstrainedOnPolicyAlgorithm
from sb3_cdcem.common.on_policy.policies import CostActorCriticPolicy
from sb3_cdcem.common.utils import conjugate_gradient
from sb3_cdcem.common.validation import check_bool, check_float, check_int, check_positive
from sb3_cdcem.cpo.policies import MlpPolicy

SelfCPO = TypeVar("SelfCPO", bound="CPO")

# Case numbering (OmniSafe's):
#: infeasible and the linearised constraint cannot be met inside the trust region: pure recovery step
CASE_INFEASIBLE_RECOVERY = 0
#: infeasible, but the feasible half-space intersects the trust region: dual solution
CASE_INFEASIBLE_INTERSECTS = 1
#: feasible, the constraint boundary cuts the trust region: dual solution (nu may be 0)
CASE_FEASIBLE_INTERSECTS = 2
#: feasible and the whole trust region satisfies the linearised constraint: TRPO step
CASE_FEASIBLE_INACTIVE = 3
#: feasible and the cost gradient is negligible: TRPO step
CASE_COST_GRAD_ZERO = 4


def cpo_step_direction(
    g: th.Tensor,
    b: th.Tensor,
    c: float,
    hinv_g: th.Tensor,
    hinv_b: th.Tensor,
    target_kl: float,
    cost_grad_eps: float = 1e-8,
) -> tuple[th.Tensor, int, float, float]:
    """Solve CPO's trust-region QCQP through its dual (Achiam et al. 2017, Sec. 6.1 and Appendix 10.2).

    The primal problem in the parameter step ``x`` is::

        max_x  g^T x   s.t.   b^T x + c <= 0,   0.5 x^T H x <= target_kl

    With ``q = g^T H^-1 g``, ``r = g^T H^-1 b``, ``s = b^T H^-1 b``, ``A = q - r^2/s`` and
    ``B = 2 target_kl - c^2/s`` the cases are (OmniSafe's numbering):

    * 4: ``b`` negligible (``b^T b <= cost_grad_eps``) and ``c < 0``: TRPO step ``x = H^-1 g / lambda``,
      ``lambda = sqrt(q / (2 target_kl))``;
    * 3: ``c < 0`` and ``B < 0`` (the whole trust region is feasible): the same TRPO step;
    * 2: ``c < 0`` and ``B >= 0``; 1: ``c >= 0`` and ``B >= 0``: the dual solution
      ``x = H^-1 (g - nu b) / lambda`` with ``lambda`` the better of the projected maximisers of
      ``f_a = -(A/lambda + B lambda)/2 + r c / s`` (``sqrt(A/B)``) on ``{lambda c + r > 0}`` and of
      ``f_b = -(q/lambda + 2 target_kl lambda)/2`` (``sqrt(q / (2 target_kl))``) on ``{lambda c + r <= 0}``,
      and ``nu = max(0, (lambda c + r) / s)``. (``g`` here is the ascent direction of the reward, so ``r``
      has the opposite sign of the paper's, whose ``g`` is the gradient of a loss.)
    * 0: ``c >= 0`` and ``B < 0`` (no feasible point in the trust region): recovery step
      ``x = -sqrt(2 target_kl / s) H^-1 b`` that decreases the cost most; with a negligible ``b`` the
      direction is 0.

    :param g: gradient of the reward surrogate, shape ``P``
    :param b: gradient of the cost surrogate, shape ``P``
    :param c: constraint value at the current policy, ``J_c - d`` (in the surrogate's units)
    :param hinv_g: ``H^-1 g``, shape ``P``
    :param hinv_b: ``H^-1 b``, shape ``P``
    :param target_kl: trust-region size ``delta``
    :param cost_grad_eps: threshold on ``b^T b`` below which the cost gradient counts as zero
    :return: ``(x, case, nu, lambda)``: the step (shape ``P``), the case number, the cost multiplier
        ``nu >= 0`` and the trust-region multiplier ``lambda >= 0``
    """
    if target_kl <= 0:
        raise ValueError(f"target_kl must be > 0, got {target_kl}.")
    delta2 = 2.0 * target_kl
    q = max(float(th.dot(g, hinv_g)), 0.0)
    r = float(th.dot(g, hinv_b))
    s = float(th.dot(b, hinv_b))
    bb = float(th.dot(b, b))
    zero = th.zeros_like(g)

    def trpo_step(case: int) -> tuple[th.Tensor, int, float, float]:
        if q <= 1e-16:
            return zero, case, 0.0, 0.0
        lam_ = math.sqrt(q / delta2)
        return hinv_g / lam_, case, 0.0, lam_

    if bb <= cost_grad_eps or s <= 1e-16:
        if c < 0:
            return trpo_step(CASE_COST_GRAD_ZERO)
        return zero, CASE_INFEASIBLE_RECOVERY, 0.0, 0.0

    big_b = delta2 - c * c / s
    if c < 0 and big_b < 0:
        return trpo_step(CASE_FEASIBLE_INACTIVE)
    if c >= 0 and big_b < 0:
        nu_rec = math.sqrt(delta2 / s)
        return -nu_rec * hinv_b, CASE_INFEASIBLE_RECOVERY, nu_rec, 0.0

    case = CASE_FEASIBLE_INTERSECTS if c < 0 else CASE_INFEASIBLE_INTERSECTS
    big_a = max(q - r * r / s, 1e-16)
    inf = math.inf
    # The two pieces of the dual in lambda >= 0: Lambda_a = {lambda c + r > 0} (nu > 0) and
    # Lambda_b = {lambda c + r <= 0} (nu = 0, the TRPO step already satisfies the linear constraint).
    if c > 0:
        range_a: tuple[float, float] | None = (max(-r / c, 0.0), inf)
        range_b: tuple[float, float] | None = (0.0, -r / c) if r <= 0 else None
    elif c < 0:
        range_a = (0.0, -r / c) if r > 0 else None
        range_b = (max(-r / c, 0.0), inf)
    else:
        range_a, range_b = ((0.0, inf), None) if r > 0 else (None, (0.0, inf))

    def project(value: float, interval: tuple[float, float]) -> float:
        return min(max(value, interval[0]), interval[1])

    best_lam, best_f = 0.0, -inf
    if range_a is not None:
        lam_a = project(math.sqrt(big_a / max(big_b, 1e-16)), range_a)
        lam_a = max(lam_a, 1e-12)
        f_a = -0.5 * (big_a / lam_a + big_b * lam_a) + r * c / s
        best_lam, best_f = lam_a, f_a
    if range_b is not None:
        lam_b = max(project(math.sqrt(q / delta2), range_b), 1e-12)
        f_b = -0.5 * (q / lam_b + delta2 * lam_b)
        if f_b > best_f:
            best_lam, best_f = lam_b, f_b
    lam = best_lam
    nu = max(0.0, (lam * c + r) / s)
    return (hinv_g - nu * hinv_b) / lam, case, nu, lam


class LineSearchResult(NamedTuple):
    """Outcome of :func:`cpo_line_search`."""

    step_fraction: float  #: accepted fraction of the full step (0 when every candidate was rejected)
    n_backtracks: int  #: candidates tried before the accepted one
    reward_improvement: float  #: surrogate improvement of the accepted step (0 if rejected)
    cost_change: float  #: cost-surrogate change of the accepted step (0 if rejected)
    kl: float  #: mean KL of the accepted step (0 if rejected)


def cpo_line_search(
    evaluate: Callable[[float], tuple[float, float, float]],
    case: int,
    c: float,
    target_kl: float,
    backtrack_coef: float = 0.8,
    max_backtracks: int = 15,
) -> LineSearchResult:
    """Backtracking line search of CPO on the fractions ``1, k, k^2, ...`` of the full step.

    A fraction is accepted when (i) the mean KL is at most ``target_kl``, (ii) in the feasible cases
    (2, 3, 4) the reward surrogate did not decrease, and (iii) the cost surrogate grew by at most
    ``max(-c, 0)`` (so in the infeasible cases it must not grow). Non-finite evaluations are rejected.

    :param evaluate: ``fraction -> (reward_improvement, cost_change, kl)``; it sets the policy to
        ``theta_old + fraction * x``
    :param case: the case returned by :func:`cpo_step_direction`
    :param c: the constraint value passed to :func:`cpo_step_direction`
    :param target_kl: trust-region size
    :param backtrack_coef: shrink factor ``k`` in ``(0, 1)``
    :param max_backtracks: number of fractions tried
    :return: a :class:`LineSearchResult`; the caller restores ``theta_old`` when ``step_fraction == 0``
    """
    if not 0.0 < backtrack_coef < 1.0:
        raise ValueError(f"backtrack_coef must lie in (0, 1), got {backtrack_coef}.")
    fraction = 1.0
    for j in range(max_backtracks):
        improvement, cost_change, kl = evaluate(fraction)
        ok = all(math.isfinite(v) for v in (improvement, cost_change, kl))
        ok = ok and kl <= target_kl
        ok = ok and (case <= CASE_INFEASIBLE_INTERSECTS or improvement >= 0.0)
        ok = ok and cost_change <= max(-c, 0.0)
        if ok:
            return LineSearchResult(fraction, j, improvement, cost_change, kl)
        fraction *= backtrack_coef
    return LineSearchResult(0.0, max_backtracks, 0.0, 0.0, 0.0)


class CPO(ConstrainedOnPolicyAlgorithm):
    """Constrained Policy Optimization (Achiam, Held, Tamar and Abbeel 2017).

    J. Achiam, D. Held, A. Tamar, P. Abbeel, "Constrained Policy Optimization", ICML 2017
    (arXiv:1705.10528). Each iteration collects a rollout, linearises the reward and cost surrogates around
    the current policy (gradients ``g`` and ``b``), approximates the Fisher matrix ``H`` by Hessian-vector
    products of the mean KL, solves ``H^-1 g`` and ``H^-1 b`` by conjugate gradient, takes the step of
    :func:`cpo_step_direction` (including the infeasible-recovery case) and backtracks it with
    :func:`cpo_line_search`. The reward and cost critics are then fitted by Adam.

    The constraint value is ``c = (J_c - cost_limit) / T`` where ``J_c`` is the mean episodic cost of the
    rollout's finished episodes (or the fallback of :meth:`rollout_episode_cost`) and ``T`` the
    expected episode length: dividing by ``T`` puts ``c`` in the units of the per-step cost surrogate
    ``mean(ratio * A_c)`` whose gradient is ``b``.

    Every setting is checked when the model is built (a ``ValueError`` names the setting).

    :param policy: policy class or ``"MlpPolicy"`` (a :class:`CostActorCriticPolicy`)
    :param env: environment (or its id); it must put the per-step cost in ``info["cost"]``
    :param cost_limit: budget ``d`` on the expected (undiscounted) episodic cost, finite and ``>= 0``,
        default 25 (OmniSafe)
    :param learning_rate: Adam learning rate of the two critics (``> 0``, or a schedule)
    :param n_steps: steps per env per rollout (``>= 1``)
    :param batch_size: mini-batch size of the critic fit (``>= 1``)
    :param n_critic_epochs: epochs of the critic fit per rollout (``>= 1``)
    :param gamma: discount of the rewards, in ``[0, 1]``
    :param gae_lambda: GAE lambda of the reward advantages, in ``[0, 1]``
    :param cost_gamma: discount of the costs, in ``[0, 1]`` (``None``: ``gamma``)
    :param cost_gae_lambda: GAE lambda of the cost advantages, in ``[0, 1]`` (``None``: ``gae_lambda``)
    :param target_kl: trust-region size ``delta`` of the mean KL, ``> 0`` (default 0.01)
    :param cg_iters: conjugate-gradient iterations, ``>= 1`` (default 15)
    :param cg_damping: damping added to the Fisher-vector products, ``> 0`` (default 0.1)
    :param line_search_max_iter: number of line-search fractions tried (``>= 1``)
    :param line_search_shrinking_factor: shrink factor of the line search, in ``(0, 1)``
    :param normalize_advantage: standardise the reward advantages
    :param normalize_cost_advantage: standardise the cost advantages too (OmniSafe's default
        ``standardized_cost_adv: True``); ``False`` only centres them, so that the cost surrogate's gradient
        ``b`` keeps the units of ``c``. Standardised, ``b`` is larger by ``1 / std(A_c)`` and the linearised
        constraint binds earlier: on ``SafeHazardPoint-v0`` the centred version left one seed of three at the
        hazard's edge (return 0.76), the standardised one reaches the goal (9.74)
    :param vf_coef: weight of the reward critic's loss (``>= 0``)
    :param cost_vf_coef: weight of the cost critic's loss (``>= 0``; ``None``: ``vf_coef``)
    :param max_grad_norm: gradient-norm clip of the critic updates (``> 0``)
    :param expected_episode_length: episode length ``T`` (``>= 1``; ``None``: mean Monitor episode length,
        else the env spec's ``max_episode_steps``, else ``n_steps``)
    :param rollout_buffer_class: a :class:`CostRolloutBuffer` subclass (``None``: CostRolloutBuffer)
    :param rollout_buffer_kwargs: extra keyword arguments of the buffer
    :param stats_window_size: episodes averaged in the rollout logs
    :param tensorboard_log: TensorBoard log folder
    :param policy_kwargs: keyword arguments of the policy (plus ``cost_net_arch``)
    :param verbose: verbosity
    :param seed: random seed
    :param device: PyTorch device
    :param _init_setup_model: build the networks now
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MlpPolicy": MlpPolicy}
    uses_lagrange_multiplier: ClassVar[bool] = False
    supported_action_space_types: ClassVar[tuple[type[spaces.Space], ...]] = (spaces.Box, spaces.Discrete)

    def __init__(
        self,
        policy: str | type[CostActorCriticPolicy],
        env: GymEnv | str | None,
        cost_limit: float = 25.0,
        learning_rate: float | Schedule = 1e-3,
        n_steps: int = 2048,
        batch_size: int = 128,
        n_critic_epochs: int = 10,
        gamma: float = 0.99,
        gae_lambda: float = 0.95,
        cost_gamma: float | None = None,
        cost_gae_lambda: float | None = None,
        target_kl: float = 0.01,
        cg_iters: int = 15,
        cg_damping: float = 0.1,
        line_search_max_iter: int = 15,
        line_search_shrinking_factor: float = 0.8,
        normalize_advantage: bool = True,
        normalize_cost_advantage: bool = True,
        vf_coef: float = 1.0,
        cost_vf_coef: float | None = None,
        max_grad_norm: float = 0.5,
        expected_episode_length: int | None = None,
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
        self.batch_size = check_int("batch_size", batch_size, 1, fix="It is the critic fit's mini-batch size.")
        self.n_critic_epochs = check_int("n_critic_epochs", n_critic_epochs, 1,
                                         fix="It is the number of critic-fit epochs per rollout (e.g. 10).")
        self.target_kl = check_positive("target_kl", target_kl,
                                        fix="It is the trust-region size delta of the mean KL (e.g. 0.01).")
        self.cg_iters = check_int("cg_iters", cg_iters, 1, fix="It is the number of conjugate-gradient iterations.")
        self.cg_damping = check_positive("cg_damping", cg_damping,
                                         fix="It keeps the Fisher-vector products positive definite (e.g. 0.1).")
        self.line_search_max_iter = check_int("line_search_max_iter", line_search_max_iter, 1,
                                              fix="It is the number of step fractions tried (e.g. 15).")
        self.line_search_shrinking_factor = check_float(
            "line_search_shrinking_factor", line_search_shrinking_factor, 0.0, 1.0, min_inclusive=False,
            max_inclusive=False, fix="Each backtrack multiplies the step by it (e.g. 0.8).")
        self.normalize_advantage = check_bool("normalize_advantage", normalize_advantage)
        self.normalize_cost_advantage = check_bool("normalize_cost_advantage", normalize_cost_advantage)
        self.last_nu = 0.0
        super().__init__(
            policy,
            env,
            learning_rate=learning_rate,
            n_steps=n_steps,
            gamma=gamma,
            gae_lambda=gae_lambda,
            ent_coef=0.0,
            vf_coef=vf_coef,
            max_grad_norm=max_grad_norm,
            use_sde=False,
            sde_sample_freq=-1,
            cost_limit=cost_limit,
            cost_gamma=cost_gamma,
            cost_gae_lambda=cost_gae_lambda,
            cost_vf_coef=cost_vf_coef,
            expected_episode_length=expected_episode_length,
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
        if _init_setup_model:
            self._setup_model()

    def _setup_model(self) -> None:
        super()._setup_model()
        if self.policy.use_sde:
            raise ValueError("CPO does not support gSDE (use_sde); use the default Gaussian policy.")
        # The actor moves by the natural-gradient step; Adam only fits the critics.
        self.policy.optimizer = self.policy.optimizer_class(  # type: ignore[call-arg]
            self.policy.critic_parameters(), lr=self.lr_schedule(1), **self.policy.optimizer_kwargs
        )

    def _mean_kl(self, obs: th.Tensor, old_dist: th.distributions.Distribution) -> th.Tensor:
        new_dist = self.policy.get_distribution(obs).distribution
        kl = th.distributions.kl_divergence(old_dist, new_dist)  # type: ignore[arg-type]
        if isinstance(self.policy.action_dist, DiagGaussianDistribution):
            kl = kl.sum(dim=-1)
        return kl.mean()

    def _log_prob(self, obs: th.Tensor, actions: th.Tensor) -> th.Tensor:
        return self.policy.get_distribution(obs).log_prob(actions)

    def train(self) -> None:
        """One CPO policy step on the whole rollout, then the critic fit."""
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)
        episode_cost = self.rollout_episode_cost()
        c = (episode_cost - self.cost_limit) / self._episode_length_estimate()

        data = next(self.cost_rollout_buffer.get(batch_size=None))
        obs = data.observations
        actions = data.actions.long().flatten() if isinstance(self.action_space, spaces.Discrete) else data.actions
        adv_r = data.advantages
        if self.normalize_advantage and len(adv_r) > 1:
            adv_r = (adv_r - adv_r.mean()) / (adv_r.std() + 1e-8)
        adv_c = data.cost_advantages - data.cost_advantages.mean()
        if self.normalize_cost_advantage and len(adv_c) > 1:
            adv_c = adv_c / (adv_c.std() + 1e-8)

        params = self.policy.actor_parameters()
        with th.no_grad():
            old_dist = self.policy.get_distribution(obs).distribution
        assert isinstance(old_dist, th.distributions.Distribution)
        log_prob = self._log_prob(obs, actions)
        ratio = th.exp(log_prob - data.old_log_prob)
        surr_r = (ratio * adv_r).mean()
        surr_c = (ratio * adv_c).mean()
        g = parameters_to_vector(th.autograd.grad(surr_r, params, retain_graph=True))
        b = parameters_to_vector(th.autograd.grad(surr_c, params))

        kl = self._mean_kl(obs, old_dist)
        grad_kl = parameters_to_vector(th.autograd.grad(kl, params, create_graph=True))

        def fisher_vector_product(v: th.Tensor) -> th.Tensor:
            hv = parameters_to_vector(th.autograd.grad(th.dot(grad_kl, v), params, retain_graph=True))
            return hv + self.cg_damping * v

        hinv_g = conjugate_gradient(fisher_vector_product, g, self.cg_iters)
        hinv_b = conjugate_gradient(fisher_vector_product, b, self.cg_iters)
        direction, case, nu, lam = cpo_step_direction(g.detach(), b.detach(), c, hinv_g.detach(), hinv_b.detach(),
                                                      self.target_kl)
        self.last_nu = nu

        theta_old = parameters_to_vector(params).detach()
        surr_r_old, surr_c_old = float(surr_r.detach()), float(surr_c.detach())

        def evaluate(fraction: float) -> tuple[float, float, float]:
            vector_to_parameters(theta_old + fraction * direction, params)
            with th.no_grad():
                new_ratio = th.exp(self._log_prob(obs, actions) - data.old_log_prob)
                new_r = float((new_ratio * adv_r).mean())
                new_c = float((new_ratio * adv_c).mean())
                new_kl = float(self._mean_kl(obs, old_dist))
            return new_r - surr_r_old, new_c - surr_c_old, new_kl

        result = cpo_line_search(evaluate, case, c, self.target_kl,
                                 self.line_search_shrinking_factor, self.line_search_max_iter)
        if result.step_fraction == 0.0:
            vector_to_parameters(theta_old, params)

        value_losses, cost_value_losses = self._fit_critics()
        self._n_updates += 1

        rb = self.cost_rollout_buffer
        self.logger.record("train/cpo_case", case)
        self.logger.record("train/step_size", result.step_fraction)
        self.logger.record("train/step_norm", result.step_fraction * float(direction.norm()))
        self.logger.record("train/kl", result.kl)
        self.logger.record("train/lagrange_multiplier", nu)
        self.logger.record("train/trust_region_multiplier", lam)
        self.logger.record("train/constraint_value", c)
        self.logger.record("train/episode_cost_estimate", episode_cost)
        self.logger.record("train/surrogate_improvement", result.reward_improvement)
        self.logger.record("train/cost_surrogate_change", result.cost_change)
        self.logger.record("train/value_loss", float(np.mean(value_losses)))
        self.logger.record("train/cost_value_loss", float(np.mean(cost_value_losses)))
        self.logger.record("train/cost_advantage_mean", float(np.mean(rb.cost_advantages)))
        self.logger.record("train/explained_variance", explained_variance(rb.values.flatten(), rb.returns.flatten()))
        if hasattr(self.policy, "log_std"):
            self.logger.record("train/std", th.exp(self.policy.log_std).mean().item())
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")

    def _fit_critics(self) -> tuple[list[float], list[float]]:
        value_losses: list[float] = []
        cost_value_losses: list[float] = []
        critic_params = self.policy.critic_parameters()
        for _ in range(self.n_critic_epochs):
            for data in self.cost_rollout_buffer.get(self.batch_size):
                values = self.policy.predict_values(data.observations).flatten()
                cost_values = self.policy.predict_cost_values(data.observations).flatten()
                value_loss = F.mse_loss(data.returns, values)
                cost_value_loss = F.mse_loss(data.cost_returns, cost_values)
                loss = self.vf_coef * value_loss + self.cost_vf_coef * cost_value_loss
                self.policy.optimizer.zero_grad()
                loss.backward()
                th.nn.utils.clip_grad_norm_(critic_params, self.max_grad_norm)
                self.policy.optimizer.step()
                value_losses.append(value_loss.item())
                cost_value_losses.append(cost_value_loss.item())
        return value_losses, cost_value_losses

    def learn(
        self: SelfCPO,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 1,
        tb_log_name: str = "CPO",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfCPO:
        return super().learn(
            total_timesteps=total_timesteps,
            callback=callback,
            log_interval=log_interval,
            tb_log_name=tb_log_name,
            reset_num_timesteps=reset_num_timesteps,
            progress_bar=progress_bar,
        )
