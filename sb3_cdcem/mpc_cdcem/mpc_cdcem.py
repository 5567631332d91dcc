"""MPC-CDCEM: model predictive control with the constrained differentiable cross-entropy method."""

from __future__ import annotations

from typing import Any, ClassVar

from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, Schedule

from sb3_cdcem.common.mpc.base import BaseMPC
from sb3_cdcem.common.mpc.policies import MPCPolicy
from sb3_cdcem.common.type_aliases import ConstraintMode
from sb3_cdcem.mpc_cdcem.policies import MlpPolicy


class MPCCDCEM(BaseMPC):
    """MPC-CDCEM (the paper's Algorithm 1 with Algorithm 2 as the planner).

    Plans in a latent space: a latent plan ``z`` (``latent_horizon x action_dim``) is decoded into
    ``horizon`` actions, rolled out through a learned PETS ensemble, and scored by the planned return
    and the planned constraint cost. Each planner iteration takes soft LML elites of the reward and of
    the feasibility, pools them as ``alpha * I_reward + (1 - alpha) * I_feasibility`` and refits the
    Gaussian. The decoder is trained through the differentiable planner.

    Every keyword of :class:`sb3_cdcem.common.mpc.base.BaseMPC` applies; those below have MPC-CDCEM's
    defaults.

    :param policy: ``"MlpPolicy"``
    :param env: the environment; it must give ``info["cost"]``
    :param learning_rate: Adam learning rate of the decoder (the paper: 1e-4)
    :param latent_horizon: latent horizon H_l (the paper: 4)
    :param kappa: LML temperature of the soft elites
    :param alpha: weight of the reward opinion (1 ignores the constraint, 0 ignores the reward)
    :param constraint_mode: ``"soft"`` (the CDCEM pool) or ``"hard"`` (the CCE/RCE elite rule)
    :param kwargs: the other keywords of ``BaseMPC``
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MlpPolicy": MlpPolicy}  # type: ignore[misc]

    def __init__(
        self,
        policy: str | type[MPCPolicy],
        env: GymEnv | str | None,
        learning_rate: float | Schedule = 1e-4,
        latent_horizon: int | None = 4,
        kappa: float | None = 1.0,
        alpha: float = 0.3,
        constraint_mode: ConstraintMode = "soft",
        **kwargs: Any,
    ) -> None:
        super().__init__(
            policy, env, learning_rate=learning_rate, latent_horizon=latent_horizon, kappa=kappa, alpha=alpha,
            constraint_mode=constraint_mode, **kwargs,
        )
