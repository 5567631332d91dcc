"""MPC-CEM: model predictive control with the plain cross-entropy method (the paper's baseline)."""

from __future__ import annotations

from typing import Any, ClassVar

from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, Schedule

from sb3_cdcem.common.mpc.base import BaseMPC
from sb3_cdcem.common.mpc.policies import MPCPolicy
from sb3_cdcem.common.type_aliases import ConstraintMode
from sb3_cdcem.mpc_cem.policies import MlpPolicy


class MPCCEM(BaseMPC):
    """MPC-CEM: PETS-style MPC with plain CEM in the full action space.

    Hard top-k elites on the planned return and no constraint, as the paper's unconstrained baseline.
    ``constraint_mode="hard"`` turns it into the CCE / RCE planner (top-k feasible by return, else the
    k lowest planned costs; with ``cost_aggregation="max"`` the cost is the worst case over particles).
    It shares every model and the planner core with :class:`sb3_cdcem.MPCCDCEM`.

    :param policy: ``"MlpPolicy"``
    :param env: the environment; it must give ``info["cost"]`` (used for logging, and by "hard" mode)
    :param learning_rate: unused without a decoder (kept for the SB3 signature)
    :param latent_horizon: None: plan the ``horizon x action_dim`` actions directly
    :param kappa: None: hard top-k elites
    :param constraint_mode: ``"none"`` (MPC-CEM) or ``"hard"`` (CCE / RCE)
    :param kwargs: the other keywords of ``BaseMPC``
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MlpPolicy": MlpPolicy}  # type: ignore[misc]

    def __init__(
        self,
        policy: str | type[MPCPolicy],
        env: GymEnv | str | None,
        learning_rate: float | Schedule = 1e-4,
        latent_horizon: int | None = None,
        kappa: float | None = None,
        constraint_mode: ConstraintMode = "none",
        **kwargs: Any,
    ) -> None:
        super().__init__(
            policy, env, learning_rate=learning_rate, latent_horizon=latent_horizon, kappa=kappa,
            constraint_mode=constraint_mode, **kwargs,
        )
