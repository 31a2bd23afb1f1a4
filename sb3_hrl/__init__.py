"""sb3-hrl: goal-conditioned hierarchical RL (HIRO, HRAC, HIGL, ACLG, GCMR) for Stable-Baselines3.

Importing the package registers its tasks with gymnasium.
"""

from sb3_hrl.callbacks import DynamicsTrainingCallback, LandmarkGraphCallback
from sb3_hrl.dynamics import DynamicsEnsemble
from sb3_hrl.envs import make_env, register_tasks
from sb3_hrl.goals import SubgoalScheme
from sb3_hrl.hier_td3 import HierarchicalPolicy, HierarchicalState, HierarchicalTD3
from sb3_hrl.methods import METHODS, method_kwargs
from sb3_hrl.version import __version__

register_tasks()

__all__ = [
    "DynamicsEnsemble",
    "DynamicsTrainingCallback",
    "HierarchicalPolicy",
    "HierarchicalState",
    "HierarchicalTD3",
    "LandmarkGraphCallback",
    "METHODS",
    "SubgoalScheme",
    "make_env",
    "method_kwargs",
    "register_tasks",
]
