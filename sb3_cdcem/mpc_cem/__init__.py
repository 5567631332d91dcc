from sb3_cdcem.mpc_cem.mpc_cem import MPCCEM
from sb3_cdcem.mpc_cem.policies import MlpPolicy

__all__ = ["MPCCEM", "MlpPolicy"]
