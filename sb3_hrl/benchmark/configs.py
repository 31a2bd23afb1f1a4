"""The benchmark configurations: the shipped presets (``hyperparams/<name>.yml``) and two flat baselines.

- a preset name (``hiro``, ``aclg``, ``gcmr``, ``aclg_gcmr``, ...): ``HierarchicalTD3`` with that preset file,
  the file ``rl_zoo3.train --algo hier_td3 -conf hyperparams/<name>.yml`` reads;
- ``td3``: SB3's ``TD3`` with ``MultiInputPolicy`` and the entries of ``hiro.yml`` that ``TD3`` takes (buffer,
  batch, learning rate, discount, update schedule, 300-300 networks), so that the speed ratio measures what the
  hierarchy adds on top of one TD3 level doing the same updates;
- ``td3_her``: SB3's ``TD3`` with ``HerReplayBuffer``, the zoo's usual HER settings (``td3_her.yml`` here).
"""

from __future__ import annotations

import contextlib
import inspect
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import gymnasium as gym
import yaml

BENCHMARK_DIR = Path(__file__).parent
FLAT_CONFIGS = {"td3", "td3_her"}
# What RL-Zoo3 evaluates from a string before it reaches the model's constructor (ExperimentManager).
EVALUATED_KEYS = ("policy_kwargs", "replay_buffer_class", "replay_buffer_kwargs")
# Entries that configure the zoo's experiment rather than the model; the speed benchmark cannot honour them.
UNSUPPORTED_KEYS = ("normalize", "n_envs", "frame_stack", "callback", "vec_env_wrapper", "env_kwargs", "noise_type")


class PresetNotFoundError(FileNotFoundError):
    """A configuration's preset file does not exist (yet)."""


def preset_dir() -> Path:
    """The folder of the presets: the installed ``zoo_plugin/hyperparams`` or, in a source checkout, the
    repository's ``hyperparams/`` (setup.py maps the latter onto the former)."""
    import zoo_plugin

    package = Path(zoo_plugin.__file__).parent
    for candidate in (package / "hyperparams", package.parent / "hyperparams"):
        if candidate.is_dir():
            return candidate
    raise FileNotFoundError(f"No hyperparams folder next to {package}: reinstall sb3-hrl or pass --hyperparams DIR.")


@dataclass(frozen=True)
class Config:
    """One benchmark configuration.

    :param name: Its name on the command line.
    :param algo: The zoo algorithm that trains it (``hier_td3`` or ``td3``).
    :param path: The zoo config file it is read from.
    """

    name: str
    algo: str
    path: Path


def find_config(name: str, presets: Path | None = None) -> Config:
    """Resolve a configuration name; a missing preset raises ``PresetNotFoundError`` naming the file."""
    if name == "td3_her":
        path = BENCHMARK_DIR / "td3_her.yml"
        if not path.is_file():
            raise PresetNotFoundError(f"{path} is missing: the package was installed without its package data.")
        return Config(name, "td3", path)
    folder = preset_dir() if presets is None else presets
    # td3 has no file of its own: it takes the low-level settings of hiro.yml.
    path = folder / ("hiro.yml" if name == "td3" else f"{name}.yml")
    if not path.is_file():
        shipped = sorted(p.stem for p in folder.glob("*.yml"))
        raise PresetNotFoundError(
            f"Configuration '{name}' needs the preset {path}, which does not exist; presets there: {shipped}."
        )
    return Config(name, "td3" if name == "td3" else "hier_td3", path)


def read_block(path: Path, env_id: str) -> dict[str, Any]:
    """The entries of ``env_id`` in a zoo config file (YAML anchors and ``!!float`` resolved); an id that a preset
    file does not list gets the block the zoo plugin derives from the file's ``default`` block."""
    from sb3_hrl.presets import DERIVE_KEY, derived_block

    with open(path) as file:
        blocks = yaml.safe_load(file) or {}
    if env_id in blocks:
        return dict(blocks[env_id])
    if DERIVE_KEY in (blocks.get("default") or {}):
        return derived_block(env_id, blocks["default"])
    raise KeyError(f"{path} has no entry for {env_id}; it covers {sorted(blocks)}.")


def _evaluate(value: Any) -> Any:
    """A zoo string such as ``"dict(net_arch=[300, 300])"`` as the object the zoo makes of it."""
    if not isinstance(value, str):
        return value
    from stable_baselines3 import HerReplayBuffer
    from torch import nn

    return eval(value, {"nn": nn, "HerReplayBuffer": HerReplayBuffer})  # as the zoo does with these strings


@dataclass
class ModelSpec:
    """What it takes to build a configuration's model outside the zoo, as the zoo would build it.

    :param algo_class: ``HierarchicalTD3`` or ``TD3``.
    :param policy: The policy name.
    :param kwargs: Constructor arguments (without env, seed, device, verbose).
    :param env_wrapper: The zoo's ``env_wrapper`` as a callable, or ``None``.
    """

    algo_class: type
    policy: str
    kwargs: dict[str, Any]
    env_wrapper: Callable[[gym.Env], gym.Env] | None


def model_spec(config: Config, env_id: str) -> ModelSpec:
    """Read a configuration's constructor arguments for ``env_id`` the way ``rl_zoo3.train`` does."""
    from rl_zoo3.utils import get_wrapper_class
    from stable_baselines3 import TD3

    from sb3_hrl import HierarchicalTD3

    block = read_block(config.path, env_id)
    unsupported = sorted(set(block) & set(UNSUPPORTED_KEYS))
    if unsupported:
        raise ValueError(f"{config.path} ({env_id}) sets {unsupported}, which the benchmark does not support.")
    env_wrapper = get_wrapper_class(block)
    kwargs = {key: _evaluate(value) if key in EVALUATED_KEYS else value for key, value in block.items()}
    for key in ("n_timesteps", "env_wrapper"):
        kwargs.pop(key, None)
    policy = kwargs.pop("policy")
    if config.name == "td3":
        accepted = inspect.signature(TD3).parameters
        kwargs = {key: value for key, value in kwargs.items() if key in accepted}
    algo_class = HierarchicalTD3 if config.algo == "hier_td3" else TD3
    return ModelSpec(algo_class, policy, kwargs, env_wrapper)


def parse_overrides(pairs: Sequence[str]) -> dict[str, Any]:
    """``["key=value", ...]`` as constructor arguments, each value read as YAML (``null``, ``[1, 2]``,
    ``{net_arch: [16]}``); a number YAML 1.1 leaves a string (``1e-3``) is read as a float."""
    overrides = {}
    for pair in pairs:
        key, sep, text = pair.partition("=")
        if not sep or not key:
            raise SystemExit(f"--set takes key=value (e.g. --set critic_updates_per_step=1), got {pair!r}.")
        value = yaml.safe_load(text)
        if isinstance(value, str):
            with contextlib.suppress(ValueError):
                value = float(value)
        overrides[key] = value
    return overrides
