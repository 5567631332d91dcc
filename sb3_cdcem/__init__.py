"""sb3-cdcem: safe model-based reinforcement learning for Stable-Baselines3.

Algorithms: :class:`MPCCDCEM` (MPC with the constrained differentiable cross-entropy method),
:class:`MPCCEM` (MPC with plain CEM), :class:`CPO` and :class:`PPOLagrangian`.
Importing :mod:`sb3_cdcem` registers the environments with gymnasium (string entry points: an env's
module is imported only when it is made).

The algorithms are imported on first access (``from sb3_cdcem import MPCCDCEM``), so that
``import sb3_cdcem`` stays light.
"""

from __future__ import annotations

import importlib
import os
from typing import TYPE_CHECKING, Any

import sb3_cdcem.envs  # noqa: F401  (registers the env ids with gymnasium)

with open(os.path.join(os.path.dirname(__file__), "version.txt")) as _file_handler:
    __version__ = _file_handler.read().strip()

_ALGORITHMS = {
    "MPCCDCEM": "sb3_cdcem.mpc_cdcem",
    "MPCCEM": "sb3_cdcem.mpc_cem",
    "CPO": "sb3_cdcem.cpo",
    "PPOLagrangian": "sb3_cdcem.ppo_lagrangian",
}

if TYPE_CHECKING:
    from sb3_cdcem.cpo import CPO
    from sb3_cdcem.mpc_cdcem import MPCCDCEM
    from sb3_cdcem.mpc_cem import MPCCEM
    from sb3_cdcem.ppo_lagrangian import PPOLagrangian


def __getattr__(name: str) -> Any:
    if name in _ALGORITHMS:
        return getattr(importlib.import_module(_ALGORITHMS[name]), name)
    raise AttributeError(f"module 'sb3_cdcem' has no attribute {name!r}")


__all__ = ["CPO", "MPCCDCEM", "MPCCEM", "PPOLagrangian", "__version__"]
