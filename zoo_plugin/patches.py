"""
Post-import patches that teach RL-Zoo3 about sb3-hrl; :mod:`zoo_plugin.hook` runs them.

Each patch wraps the zoo's own function instead of copying it, marks what it installed so a
second run (``importlib.reload``, a repeated :func:`zoo_plugin.hook.install`) changes nothing,
and turns a failing ``import sb3_hrl`` into one warning, so the zoo keeps working for every
other algorithm.
"""

from __future__ import annotations

import functools
import inspect
import os
import pprint
import re
import warnings
from collections.abc import Callable, Mapping
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING, Any

from zoo_plugin.sampler import convert_hier_td3_params, sample_hier_td3_params

ALGO_NAME = "hier_td3"
# The project's tuned hyperparameters; setup.py maps the repository's hyperparams/ here.
HIER_TD3_CONFIG = Path(__file__).with_name("hyperparams") / f"{ALGO_NAME}.yml"
_MARK = "_sb3_hrl_patched"
FLUSH_DENORMAL_ENV = "SB3_HRL_FLUSH_DENORMAL"
"""Set to 1 to run the whole zoo process with CPU flush-to-zero (see :func:`flush_denormal_if_requested`)."""

if TYPE_CHECKING:
    from stable_baselines3.common.base_class import BaseAlgorithm
    from stable_baselines3.common.vec_env import VecEnv


@functools.cache
def _load_sb3_hrl() -> tuple[type[BaseAlgorithm], Mapping[str, Any]] | None:
    """Import sb3-hrl (which registers its env ids) once; on any failure warn once and return None."""
    try:
        from sb3_hrl import HierarchicalTD3
        from sb3_hrl.envs import TASKS
    except Exception as exc:  # a half-written or broken sb3_hrl must not take the zoo down with it
        warnings.warn(
            f"sb3-hrl could not be imported ({exc!r}): '{ALGO_NAME}' and the sb3-hrl envs are not available in RL-Zoo3",
            RuntimeWarning,
            stacklevel=2,
        )
        return None
    return HierarchicalTD3, TASKS


def _is_sb3_hrl_env(env_id: str) -> bool:
    """Whether ``env_id`` is one of sb3-hrl's tasks, whose constructor takes ``evaluate``."""
    loaded = _load_sb3_hrl()
    return loaded is not None and env_id in loaded[1]


def _marked(function: Callable[..., Any]) -> Callable[..., Any]:
    """Tag a wrapper, so that running a patch again leaves it alone instead of wrapping it twice."""
    setattr(function, _MARK, True)
    return function


def _is_patched(function: Callable[..., Any]) -> bool:
    """Whether ``function`` is one of our wrappers."""
    return getattr(function, _MARK, False)


def register_algo(utils: ModuleType) -> None:
    """Add ``hier_td3`` to ``ALGOS``, which ``train``/``enjoy`` read for ``--algo`` and to build models."""
    loaded = _load_sb3_hrl()
    if loaded is not None:
        utils.ALGOS[ALGO_NAME] = loaded[0]


def _with_evaluation_goal(create_test_env: Callable[..., VecEnv]) -> Callable[..., VecEnv]:
    """Wrap ``create_test_env`` so sb3-hrl tasks replay the fixed evaluation goal unless ``evaluate`` is given."""
    signature = inspect.signature(create_test_env)

    @functools.wraps(create_test_env)
    def wrapper(*args: Any, **kwargs: Any) -> VecEnv:
        bound = signature.bind(*args, **kwargs)
        env_kwargs = bound.arguments.get("env_kwargs") or {}
        if "evaluate" not in env_kwargs and _is_sb3_hrl_env(bound.arguments["env_id"]):
            bound.arguments["env_kwargs"] = {**env_kwargs, "evaluate": True}
        return create_test_env(*bound.args, **bound.kwargs)

    return _marked(wrapper)


def patch_create_test_env(utils: ModuleType) -> None:
    """``enjoy``, ``record_video`` and ``push_to_hub`` build their env with ``create_test_env``."""
    if not _is_patched(utils.create_test_env):
        utils.create_test_env = _with_evaluation_goal(utils.create_test_env)  # type: ignore[attr-defined]


def flush_denormal_if_requested() -> None:
    """With ``SB3_HRL_FLUSH_DENORMAL=1``, treat denormal floats as zero on the CPU for the whole process.

    GCMR's dynamics ensemble drifts into denormal arithmetic (saturated SiLU units), which made its refits
    about 10x slower on CPU. The mode is per thread and torch's intra-op threads copy it only when they
    start, so it is set here, at ``rl_zoo3.utils`` import, before any torch computation. Opt-in, as it is
    process-wide: it changes only values below 1.2e-38.
    """
    value = os.environ.get(FLUSH_DENORMAL_ENV, "")
    if value not in ("", "0", "1"):
        raise ValueError(f"{FLUSH_DENORMAL_ENV}={value!r}: use 1 to flush denormals to zero, or 0 / unset to keep them.")
    if value == "1":
        import torch

        if not torch.set_flush_denormal(True):
            warnings.warn(f"{FLUSH_DENORMAL_ENV}=1 has no effect: this CPU cannot flush denormals (it needs SSE3).", stacklevel=2)


def patch_utils(utils: ModuleType) -> None:
    """Runs before ``rl_zoo3/__init__`` re-exports ``ALGOS`` and ``create_test_env``, so both see the patch."""
    register_algo(utils)
    patch_create_test_env(utils)
    flush_denormal_if_requested()


def patch_hyperparams_opt(hyperparams_opt: ModuleType) -> None:
    """Give ``--optimize`` a sampler, and ``--trial-id`` a converter, for ``hier_td3``."""
    hyperparams_opt.HYPERPARAMS_SAMPLER[ALGO_NAME] = sample_hier_td3_params
    hyperparams_opt.HYPERPARAMS_CONVERTER[ALGO_NAME] = convert_hier_td3_params


def _with_default_config(init: Callable[..., None]) -> Callable[..., None]:
    """Wrap ``ExperimentManager.__init__``: with no ``config``, ``hier_td3`` reads the shipped file.

    Otherwise the zoo looks for ``hier_td3.yml`` in rl_zoo3's own hyperparams folder.
    """
    signature = inspect.signature(init)

    @functools.wraps(init)
    def __init__(*args: Any, **kwargs: Any) -> None:
        bound = signature.bind(*args, **kwargs)
        if bound.arguments.get("algo") == ALGO_NAME and not bound.arguments.get("config"):
            bound.arguments["config"] = str(HIER_TD3_CONFIG)
        init(*bound.args, **bound.kwargs)

    return _marked(__init__)


def _with_derived_block(read_hyperparameters: Callable[..., Any]) -> Callable[..., Any]:
    """Wrap ``ExperimentManager.read_hyperparameters``: for an id that a hier_td3 preset file does not list, the zoo
    reads the file's ``default`` block, from which sb3-hrl derives the id's block (the rule of ``method_kwargs``)."""

    @functools.wraps(read_hyperparameters)
    def wrapper(self: Any) -> tuple[dict[str, Any], dict[str, Any]]:
        hyperparams, saved = read_hyperparameters(self)
        if self.algo != ALGO_NAME:
            return hyperparams, saved
        from sb3_hrl.presets import DERIVE_KEY, derived_block

        if DERIVE_KEY not in hyperparams:
            return hyperparams, saved
        hyperparams = derived_block(self.env_name.gym_id, hyperparams)
        saved = {key: hyperparams[key] for key in sorted(hyperparams)}
        print(f"sb3-hrl: {self.env_name.gym_id} has no block in {self.config}; derived from its default block:")
        pprint.pprint(saved)
        return hyperparams, saved

    return _marked(wrapper)


def _with_evaluation_env_goal(create_envs: Callable[..., VecEnv]) -> Callable[..., VecEnv]:
    """Wrap ``ExperimentManager.create_envs``: on sb3-hrl tasks, the evaluation env (any algo) gets
    ``evaluate=True`` unless ``--eval-env-kwargs`` was given, while training envs keep sampling goals.
    """

    @functools.wraps(create_envs)
    def wrapper(self: Any, n_envs: int, eval_env: bool = False, **kwargs: Any) -> VecEnv:
        if eval_env and self._eval_env_kwargs_args is None and _is_sb3_hrl_env(self.env_name.gym_id):
            # Without --eval-env-kwargs the zoo means "same kwargs as training"; build them from
            # self.env_kwargs, final by now (config or --env-kwargs), then fix the goal.
            self.eval_env_kwargs = {**self.env_kwargs, "evaluate": True}
            if self.verbose > 0:
                print("sb3-hrl: evaluation env uses the fixed evaluation goal (evaluate=True)")
        return create_envs(self, n_envs, eval_env=eval_env, **kwargs)

    return _marked(wrapper)


_CHECKPOINT = re.compile(r"^(?P<prefix>.*)_(?P<steps>\d+)_steps\.zip$")


def checkpoint_replay_buffer(model_path: str | Path) -> Path | None:
    """The replay buffer that ``CheckpointCallback`` wrote with the checkpoint ``<prefix>_<N>_steps.zip``."""
    match = _CHECKPOINT.match(Path(model_path).name)
    if match is None:
        return None
    return Path(model_path).with_name(f"{match['prefix']}_replay_buffer_{match['steps']}_steps.pkl")


def _with_checkpointed_buffers(create_callbacks: Callable[..., None]) -> Callable[..., None]:
    """Wrap ``ExperimentManager.create_callbacks``: with ``--save-replay-buffer``, hier_td3's ``--save-freq``
    checkpoints carry both levels' buffers (the zoo saves buffers only at the end of a run)."""

    @functools.wraps(create_callbacks)
    def wrapper(self: Any) -> None:
        create_callbacks(self)
        if self.algo == ALGO_NAME and self.save_replay_buffer:
            from stable_baselines3.common.callbacks import CheckpointCallback

            for callback in self.callbacks:
                if isinstance(callback, CheckpointCallback):
                    callback.save_replay_buffer = True

    return _marked(wrapper)


def _with_checkpoint_buffer(load: Callable[..., BaseAlgorithm]) -> Callable[..., BaseAlgorithm]:
    """Wrap ``ExperimentManager._load_pretrained_agent``: ``-i .../rl_model_<N>_steps.zip`` of hier_td3 also
    loads the buffers saved with that checkpoint (the zoo looks only for the end-of-run replay_buffer.pkl)."""

    @functools.wraps(load)
    def wrapper(self: Any, hyperparams: dict[str, Any], env: VecEnv) -> BaseAlgorithm:
        model = load(self, hyperparams, env)
        buffer = checkpoint_replay_buffer(self.trained_agent) if self.algo == ALGO_NAME else None
        if buffer is not None:
            if buffer.exists():
                print(f"sb3-hrl: loading the checkpoint's replay buffers from {buffer}")
                model.load_replay_buffer(buffer)
            else:
                warnings.warn(
                    f"{buffer} does not exist, so training resumes with the buffers of {self.trained_agent}'s "
                    "folder end-of-run file if any, else empty ones: checkpoint with --save-replay-buffer to keep them.",
                    RuntimeWarning,
                    stacklevel=2,
                )
        return model

    return _marked(wrapper)


def _with_resumed_step_counter(learn: Callable[..., None]) -> Callable[..., None]:
    """Wrap ``ExperimentManager.learn``: a hier_td3 run started with ``-i`` resumes rather than restarts.

    The zoo calls ``model.learn(n_timesteps)``, which resets the step counter; HierarchicalTD3's schedules
    (warm-up, high-level cadence, landmark, dynamics and GCMR start steps) read that counter, so a resumed run
    would replay its warm-up. Here the counter continues from the checkpoint and ``-n`` is the total budget:
    the run trains the steps still missing.
    """

    @functools.wraps(learn)
    def wrapper(self: Any, model: BaseAlgorithm) -> None:
        if self.algo != ALGO_NAME or not self.trained_agent or model.num_timesteps == 0:
            return learn(self, model)
        remaining = max(self.n_timesteps - model.num_timesteps, 0)
        print(f"sb3-hrl: resuming at step {model.num_timesteps}, training {remaining} more up to -n {self.n_timesteps}")
        model_learn = model.learn
        model.learn = functools.partial(_learn_remaining, model, model_learn, remaining)  # type: ignore[method-assign]
        try:
            learn(self, model)
        finally:
            model.__dict__.pop("learn", None)

    return _marked(wrapper)


def _learn_remaining(
    model: BaseAlgorithm, model_learn: Callable[..., Any], remaining: int, total_timesteps: int, **kwargs: Any
) -> Any:
    # Remove the instance attribute before training: checkpoints pickle the model's __dict__.
    model.__dict__.pop("learn", None)
    return model_learn(remaining, reset_num_timesteps=False, **kwargs)


def patch_exp_manager(exp_manager: ModuleType) -> None:
    """Patch the class, so ``train``'s and every other caller's instances see it."""
    manager = exp_manager.ExperimentManager
    if not _is_patched(manager.__init__):
        manager.__init__ = _with_default_config(manager.__init__)
    if not _is_patched(manager.read_hyperparameters):
        manager.read_hyperparameters = _with_derived_block(manager.read_hyperparameters)
    if not _is_patched(manager.create_envs):
        manager.create_envs = _with_evaluation_env_goal(manager.create_envs)
    if not _is_patched(manager.create_callbacks):
        manager.create_callbacks = _with_checkpointed_buffers(manager.create_callbacks)
    if not _is_patched(manager._load_pretrained_agent):
        manager._load_pretrained_agent = _with_checkpoint_buffer(manager._load_pretrained_agent)
    if not _is_patched(manager.learn):
        manager.learn = _with_resumed_step_counter(manager.learn)
