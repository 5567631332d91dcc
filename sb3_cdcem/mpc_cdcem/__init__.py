from sb3_cdcem.mpc_cdcem.mpc_cdcem import MPCCDCEM
from sb3_cdcem.mpc_cdcem.policies import MlpPolicy

__all__ = ["MPCCDCEM", "MlpPolicy"]
