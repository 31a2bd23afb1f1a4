"""One construction of a task's env for Python and the zoo: the registered env with the wrappers of its task.

The zoo block of a task lists its wrappers as ``env_wrapper`` (:func:`env_wrappers`), and :func:`make_env` builds the
VecEnv that ``rl_zoo3.train`` builds from that block, so that a model trained from Python sees the observation and
logs the success rate that the zoo's runs do.
"""

from __future__ import annotations

import importlib
from typing import Any

import gymnasium as gym
from stable_baselines3.common.env_util import is_wrapped, make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv

from sb3_hrl.envs.tasks import StockSpec, Task, find_task, registered_spec

TIME_FEATURE_WRAPPER = "sb3_hrl.envs.wrappers.TimeFeatureWrapper"
SUCCESS_INFO_WRAPPER = "sb3_hrl.envs.wrappers.SuccessInfoWrapper"


def env_wrappers(task: Task | None) -> tuple[str, ...]:
    """
    The zoo's ``env_wrapper`` list of a task: ``is_success`` for gymnasium-robotics' mazes, then the clock.

    :param task: A task of the table, or ``None`` for an env outside it (which gets no wrapper).
    """
    if task is None:
        return ()
    wrappers: tuple[str, ...] = ()
    if isinstance(task.env, StockSpec) and task.env.family == "maze":
        wrappers += (SUCCESS_INFO_WRAPPER,)
    if task.time_feature:
        # The reference observation carries a clock feature (t * 0.001); sb3-contrib's wrapper supplies one.
        wrappers += (TIME_FEATURE_WRAPPER,)
    return wrappers


def make_env(
    env_id: str, n_envs: int = 1, seed: int | None = None, *, env_kwargs: dict[str, Any] | None = None
) -> VecEnv:
    """
    The training VecEnv of ``env_id`` as ``python -m rl_zoo3.train --algo hier_td3 --env <env_id>`` builds it:
    ``n_envs`` copies of the registered env, each in SB3's ``Monitor`` and then its task's wrappers, in a
    ``DummyVecEnv``. ``HierarchicalTD3`` builds this env when it is given an id.

    :param env_id: A registered id (``"module:Name-v0"`` too).
    :param n_envs: How many copies.
    :param seed: Seed of the first copy (the others take the next seeds), as SB3's ``make_vec_env``.
    :param env_kwargs: Keyword arguments of the env's constructor (the zoo's ``--env-kwargs``; ``evaluate=True`` for
        an evaluation env of sb3-hrl's tasks).
    """
    from rl_zoo3.utils import get_wrapper_class

    spec = registered_spec(env_id)
    wrappers = env_wrappers(find_task(env_id))
    wrapper_class = get_wrapper_class({"env_wrapper": list(wrappers)}) if wrappers else None

    def make(**kwargs: Any) -> gym.Env:
        # The zoo makes the env from its spec (no render mode, unlike make_vec_env with an id).
        return spec.make(**kwargs)

    return make_vec_env(
        make, n_envs=n_envs, seed=seed, env_kwargs=env_kwargs, wrapper_class=wrapper_class, vec_env_cls=DummyVecEnv
    )


def missing_wrappers(env: Any) -> list[str]:
    """
    The wrappers of its task's zoo block that ``env`` (a gymnasium env or an SB3 VecEnv) lacks: a model trained on it
    would not see what the zoo's runs see (``SuccessInfoWrapper``: no ``rollout/success_rate``; the clock feature:
    another observation).
    """
    missing = []
    for name in env_wrappers(find_task(env)):
        module, _, class_name = name.rpartition(".")
        wrapper = getattr(importlib.import_module(module), class_name)
        present = all(env.env_is_wrapped(wrapper)) if isinstance(env, VecEnv) else is_wrapped(env, wrapper)
        if not present:
            missing.append(name)
    return missing
