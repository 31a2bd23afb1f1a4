"""The methods of the lineage as data, and the Python method API that turns one on.

Each method of the HIRO -> HRAC -> HIGL -> ACLG -> GCMR lineage is an entry of :data:`METHODS`. It runs on a task
with the task's :class:`~sb3_hrl.envs.tasks.Hyperparams` restricted to the groups the method reads, then the
method's own constants, then the task's overrides for that method, so every number has one home: the task table
(:data:`sb3_hrl.envs.tasks.ALL_TASKS`) for per-task values, :data:`METHODS` for per-method ones, and the scale rules
of :mod:`sb3_hrl.envs.scale` for the values that follow the size of a goal space on envs outside the table.

Two consumers read that one table, so they cannot drift: :func:`method_kwargs` (and ``HierarchicalTD3(...,
method=...)``, which calls it) for Python, and the zoo preset files that :mod:`sb3_hrl.presets` writes.
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
import typing
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Callable, TypeVar

import gymnasium as gym

from sb3_hrl.dynamics import MAX_LOGVAR
from sb3_hrl.envs.scale import GoalScale, goal_scale, scaled_settings
from sb3_hrl.envs.tasks import FETCH, Hyperparams, StockSpec, Task, find_task
from sb3_hrl.goals import check_goal_env_spaces

Function = TypeVar("Function", bound=Callable[..., Any])

# The GCMR components as the paper and the scripts run them: model-based correction (m-OPC) with the soft
# relabel normalised over the whole batch (the paper's delta_sg values were tuned with it), the gradient
# penalty every 5th of 5 critic updates per step, one-step rollout planning every 10th actor update.
GCMR = {
    "correction": "model",
    "soft_relabel_norm": "batch",
    "gradient_penalty_freq": 5,
    "critic_updates_per_step": 5,
    "rollout_planning_freq": 10,
}

# GCMR's sample sizes cut to what its estimates need (docs/methods/gcmr.md, "What each sample size keeps", from
# `python -m sb3_hrl.benchmark estimates` and `refit` on an AntMazeU-v0 run at 100k steps): 2 penalty probes per
# state on every 2nd of one critic update per step, one goal and one subgoal per state in the planning term, 4
# correction candidates, and at most 250 Adam steps per dynamics-model round.
GCMR_FAST = {
    "gradient_penalty_probes": 2,
    "critic_updates_per_step": 1,
    "gradient_penalty_freq": 2,
    "rollout_planning_goals": 1,
    "rollout_planning_subgoals": 1,
    "n_correction_candidates": 4,
    "dynamics_kwargs": {"max_updates": 250},
}

# Where the authors' code differs from the defaults (reference section 1.3 and 2), for the control preset: the
# segment model with the code's training (plain NLL, log-variance cap 0.5) and one-sided sampling, the target networks moved after every critic
# update, the penalty's bound divided by its 2048 probes, Huber TD losses with critic weight decay 1e-4, and the
# low-level actor updated on every 5th critic iteration. The raw-unit noise and probes are per task (tasks.py).
REFERENCE_CODE = {
    "dynamics_kwargs": {
        "target": "segment",
        "stop_metric": "weighted_mse",
        "eval_every": 5,
        "patience": 4,
        "max_updates": None,
        "weight_decay": 0.0,
        "normalize_targets": False,
        "sample_noise": "uniform",
        "nll_beta": 0.0,
        "max_logvar": MAX_LOGVAR,
    },
    "target_update": "critic",
    "gradient_penalty_bound_scale": 1 / 2048,
    "critic_loss": "huber",
    "critic_weight_decay": 1e-4,
    "policy_delay": 5,
}


@dataclass(frozen=True)
class Method:
    """
    One method, as the configuration of ``HierarchicalTD3`` that selects it.

    :param label: How plots and results tables name the method.
    :param description: What the method adds, for the file header.
    :param groups: The :class:`Hyperparams` groups whose per-task values the method uses.
    :param constants: Values the method sets on every task (they override the task's shared values).
    """

    label: str
    description: str
    groups: tuple[str, ...]
    constants: Mapping[str, Any]


METHODS: dict[str, Method] = {
    "hiro": Method(
        "HIRO",
        "HIRO (Nachum et al., 2018): HierarchicalTD3 with off-policy correction, no guidance.",
        ("core",),
        {},
    ),
    "hrac": Method(
        "HRAC",
        "HRAC (Zhang et al., 2020): HIRO plus the adjacency constraint on the high-level actor, with HRAC's\n"
        "lambda_adj 20 and its adjacency of up to c - 1 steps (adjacency_factor 1.0).",
        ("core", "adjacency"),
        {"adjacency_coef": 20.0, "adjacency_factor": 1.0},
    ),
    "higl": Method(
        "HIGL",
        "HIGL (Kim et al., 2021): landmark-guided subgoals through the adjacency network's hinge, lambda_landmark 20,\n"
        "HIGL's landmark counts and pseudo-landmark shifts.",
        ("core", "adjacency", "landmarks"),
        {"adjacency_coef": 0.0, "landmark_loss": "higl", "landmark_coef": 20.0},
    ),
    "aclg": Method(
        "ACLG",
        "ACLG (Wang et al., the GCMR paper's baseline): the adjacency constraint plus the disentangled landmark\n"
        "term ||sg_pseudo - (ag + sg)||^2.",
        ("core", "adjacency", "landmarks"),
        {"landmark_loss": "aclg"},
    ),
    "gcmr": Method(
        "GCMR",
        "GCMR on the HIRO core: model-based off-policy correction with soft relabelling, the model-inferred\n"
        "gradient penalty and one-step rollout planning, no landmark guidance.",
        ("core", "gcmr"),
        GCMR,
    ),
    "aclg_gcmr": Method(
        "ACLG+GCMR",
        "ACLG + GCMR (Wang et al.), the GCMR paper's method: ACLG's guidance with GCMR's model-based correction,\n"
        "gradient penalty and one-step rollout planning.",
        ("core", "adjacency", "landmarks", "gcmr"),
        {"landmark_loss": "aclg", **GCMR},
    ),
    "aclg_gcmr_fast": Method(
        "ACLG+GCMR (fast)",
        "ACLG + GCMR with its sample sizes cut to what its estimates need: one critic update per step with 2 penalty\n"
        "probes per state on every 2nd, 1 goal x 1 subgoal per state in the planning term, 4 correction candidates,\n"
        "and at most 250 Adam steps per dynamics-model round.",
        ("core", "adjacency", "landmarks", "gcmr"),
        {"landmark_loss": "aclg", **GCMR, **GCMR_FAST},
    ),
    "aclg_gcmr_reference": Method(
        "ACLG+GCMR (reference code)",
        "ACLG + GCMR as the authors' code runs it, the control for claims about the method: the reference's\n"
        "segment dynamics model (first action -> c-step change) with its training and one-sided sampling, target\n"
        "networks moved after every critic update, the penalty bound / 2048, Huber TD losses, critic weight decay\n"
        "1e-4, the low-level actor on every 5th critic update, and its target noise and probes in raw units.",
        ("core", "adjacency", "landmarks", "gcmr"),
        {"landmark_loss": "aclg", **GCMR, **REFERENCE_CODE},
    ),
}


def method_values(hyperparams: Hyperparams, method_name: str, overrides: Mapping[str, Any]) -> dict[str, Any]:
    """The constructor arguments of a method on one set of per-task values (tuples as lists, as YAML has them)."""
    method = METHODS[method_name]
    values: dict[str, Any] = {}
    for spec in dataclasses.fields(Hyperparams):
        value = getattr(hyperparams, spec.name)
        if spec.metadata["group"] in method.groups and value is not None:
            values[spec.name] = list(value) if isinstance(value, tuple) else value
    values.update(method.constants)
    values.update(overrides)
    return values


# The caller's arguments that shape the derived settings: c (the Fetch box's reach), the family, and the low level's
# reward scale and discount (the landmark thresholds are low-level values).
SHAPING_ARGUMENTS = ("subgoal_freq", "relative_subgoals", "low_reward_scale", "gamma")


def _hashable(value: Any) -> Any:
    return tuple(value) if isinstance(value, list) else value


@functools.lru_cache(maxsize=None)
def _registered_scale(env_id: str, subgoal_freq: int, range_: Any, relative: bool | None, centre: Any) -> GoalScale:
    """The goal scale of a registered env, read from one env made for it (once per process and arguments)."""
    env = gym.make(env_id)
    try:
        return goal_scale(env, subgoal_freq, range_, relative, centre)
    finally:
        env.close()


def _goal_scale(env: Any, subgoal_freq: int, overrides: Mapping[str, Any]) -> GoalScale:
    arguments = (
        subgoal_freq,
        _hashable(overrides.get("subgoal_range")),
        overrides.get("relative_subgoals"),
        _hashable(overrides.get("subgoal_centre")),
    )
    if isinstance(env, str):
        return _registered_scale(env, *arguments)
    return goal_scale(env, *arguments)


def _check_goal_env(env: Any) -> None:
    """The same named error as ``HierarchicalTD3`` without ``method`` gives, for an env that is no goal env."""
    if isinstance(env, str):
        probe = gym.make(env)
        try:
            check_goal_env_spaces(probe.observation_space, probe.action_space)
        finally:
            probe.close()
    else:
        check_goal_env_spaces(env.observation_space, env.action_space)


def task_values(method: str, env: Any, overrides: Mapping[str, Any] | None = None) -> tuple[Task | None, dict[str, Any]]:
    """
    The task that ``env`` is (:func:`~sb3_hrl.envs.tasks.find_task`; ``None`` outside the table) and the method's
    values on it, before the caller's ``overrides`` replace them (``policy_kwargs`` is the zoo's string).

    sb3-hrl's tasks take their entry's values. gymnasium-robotics' envs take their kind's values with the settings that
    follow the scale of the goal space derived from the env; any other goal env takes the values of its family
    (relative subgoals: the maze values, absolute: the Fetch values) derived the same way. ``overrides`` of
    :data:`SHAPING_ARGUMENTS`, and a ``subgoal_range`` (with ``subgoal_centre``) where the env has no scale, shape the
    derived ones.
    """
    overrides = dict(overrides or {})
    task = find_task(env)
    if task is None:
        _check_goal_env(env)
    if task is not None and not isinstance(task.env, StockSpec):
        hyperparams = task.hyperparams
    else:
        base = None if task is None else task.hyperparams
        subgoal_freq = overrides.get("subgoal_freq", (base or FETCH).subgoal_freq)
        scale = _goal_scale(env, subgoal_freq, overrides)
        if base is None:
            base = Hyperparams() if scale.relative else dataclasses.replace(FETCH, subgoal_range=None)
        base = dataclasses.replace(base, **{k: v for k, v in overrides.items() if k in SHAPING_ARGUMENTS})
        settings = scaled_settings(scale, base.low_reward_scale, base.gamma)
        hyperparams = dataclasses.replace(base, **_tuples(settings))
    method_overrides = dict(task.method_overrides.get(method, {})) if task is not None else {}
    method_overrides.pop("n_timesteps", None)  # a zoo key (HIGL's longer runs), not an argument
    return task, method_values(hyperparams, method, method_overrides)


def method_kwargs(method: str, env: Any, **overrides: Any) -> dict[str, Any]:
    """
    The ``HierarchicalTD3`` arguments that run a method of the lineage on ``env``.

    The values follow what the env is, never its id string: sb3-hrl's tasks take their entry of the task table,
    every env of a kind of gymnasium-robotics' (point maze, ant maze, Fetch with or without an object, in every
    registered variant) its kind's, and any other goal env its family's (relative subgoals: the maze values;
    absolute: the Fetch values), each with the settings that follow the size of its goal space derived by the rules of
    :mod:`sb3_hrl.envs.scale`. On a listed id they are the values of its zoo preset block, on any other the block
    that the zoo derives for it.

    :param method: A key of :data:`METHODS`: ``"hiro"``, ``"hrac"``, ``"higl"``, ``"aclg"``, ``"gcmr"``,
        ``"aclg_gcmr"``, ``"aclg_gcmr_fast"`` or ``"aclg_gcmr_reference"``.
    :param env: The env: an id, a gymnasium env or an SB3 VecEnv.
    :param overrides: Constructor arguments that replace the method's values.
    :return: Keyword arguments of ``HierarchicalTD3`` (without ``policy`` and ``env``).
    :raises ValueError: An unknown method, an env that is no goal env, or an env whose goal space has no scale to
        derive from (the message names ``subgoal_range``).
    """
    if method not in METHODS:
        raise ValueError(f"Unknown method {method!r}: use one of {tuple(METHODS)}.")
    _, values = task_values(method, env, overrides)
    values["policy_kwargs"] = _policy_kwargs(values["policy_kwargs"])
    values.update(overrides)
    return values


def _tuples(settings: Mapping[str, Any]) -> dict[str, Any]:
    """Lists as tuples, the form of the (frozen) task table's fields."""
    return {key: tuple(value) if isinstance(value, list) else value for key, value in settings.items()}


def _policy_kwargs(text: str) -> dict[str, Any]:
    """The table's zoo string ``"dict(net_arch=[300, 300])"`` as the dict the zoo makes of it."""
    return eval(text, {"__builtins__": {}}, {"dict": dict})  # the table's own string, never user input


def accepts_method(function: Function) -> Function:
    """
    Decorate ``HierarchicalTD3.__init__`` so that ``method="aclg"`` fills in the method's arguments on its env.

    The arguments the caller gives explicitly win over the method's (see :func:`method_kwargs`); without
    ``method`` the constructor's own defaults apply, as in SB3.
    """
    signature = inspect.signature(function)

    @functools.wraps(function)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        bound = signature.bind(*args, **kwargs)
        name = bound.arguments.get("method")
        if name is None:
            return function(*args, **kwargs)
        fixed = ("self", "policy", "env", "method")
        given = {key: value for key, value in bound.arguments.items() if key not in fixed}
        chosen = method_kwargs(name, bound.arguments["env"], **given)
        unknown = sorted(set(chosen) - set(signature.parameters))
        if unknown:
            raise TypeError(f"method={name!r} sets {unknown}, which HierarchicalTD3 does not take.")
        arguments = {key: bound.arguments[key] for key in fixed}
        return function(**arguments, **chosen)

    return typing.cast(Function, wrapper)
