"""Goal-conditioned tasks of the HIRO family, registered with gymnasium by ``register_tasks()``."""

from sb3_hrl.envs.arms import GoalPushEnv, GoalReachEnv
from sb3_hrl.envs.base import GoalTaskEnv
from sb3_hrl.envs.fetch import GoalFetchEnv
from sb3_hrl.envs.make import make_env
from sb3_hrl.envs.mazes import GoalMazeEnv
from sb3_hrl.envs.tasks import (
    ALL_TASKS,
    STOCK_FAMILIES,
    STOCK_IDS,
    STOCK_TASKS,
    TASKS,
    FetchSpec,
    GoalSpec,
    Hyperparams,
    MazeSpec,
    PushSpec,
    ReachSpec,
    Rect,
    StockFamily,
    StockSpec,
    Task,
    find_task,
    register_tasks,
)

__all__ = [
    "ALL_TASKS",
    "STOCK_FAMILIES",
    "STOCK_IDS",
    "STOCK_TASKS",
    "TASKS",
    "FetchSpec",
    "GoalFetchEnv",
    "GoalMazeEnv",
    "GoalPushEnv",
    "GoalReachEnv",
    "GoalSpec",
    "GoalTaskEnv",
    "Hyperparams",
    "MazeSpec",
    "PushSpec",
    "ReachSpec",
    "Rect",
    "StockFamily",
    "StockSpec",
    "Task",
    "find_task",
    "make_env",
    "register_tasks",
]
