"""The RL-Zoo3 preset files ``hyperparams/<preset>.yml``, generated from the methods and the task table.

Each preset selects one method of :data:`sb3_hrl.methods.METHODS` and holds one block per task of
:data:`sb3_hrl.envs.tasks.ALL_TASKS`: the same values :func:`sb3_hrl.methods.method_kwargs` returns for that task,
plus the zoo's own keys (``n_timesteps``, ``policy``, ``env_wrapper``) and a preset's run settings (precision).

``python -m sb3_hrl.presets`` rewrites the files (``--check`` only compares them); a test asserts that the
committed files equal what this module generates.
"""

from __future__ import annotations

import argparse
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from sb3_hrl.envs.make import env_wrappers
from sb3_hrl.envs.tasks import ALL_TASKS
from sb3_hrl.methods import METHODS, task_values

HYPERPARAMS_DIR = Path(__file__).resolve().parents[1] / "hyperparams"
# The entry of a preset file's `default` block that names the preset: the zoo plugin derives the block of every id
# that the file does not list from it (derived_block).
DERIVE_KEY = "sb3_hrl_preset"
DEFAULT_COMMENT = (
    "# Every other id (the other variants of gymnasium-robotics' mazes and Fetch envs, a prefixed id, a goal env of\n"
    "# your own): the plugin derives its block from this preset by the rule of sb3_hrl.method_kwargs.\n"
)
# The zoo budget of an env outside the table (the U maze's); `-n` sets another.
OUTSIDE_TABLE_BUDGET = 500_000

# Preset file name -> method. hier_td3.yml is what `python -m rl_zoo3.train --algo hier_td3` reads by default.
PRESETS: dict[str, str] = {
    "hiro": "hiro",
    "hrac": "hrac",
    "higl": "higl",
    "aclg": "aclg",
    "aclg_bf16": "aclg",
    "gcmr": "gcmr",
    "aclg_gcmr": "aclg_gcmr",
    "aclg_gcmr_bf16": "aclg_gcmr",
    "aclg_gcmr_fast": "aclg_gcmr_fast",
    "aclg_gcmr_reference": "aclg_gcmr_reference",
    "hier_td3": "aclg_gcmr",
}

# How a preset runs its method, where that is not the method's default ("auto" precisions): settings of the
# arithmetic, not of what is computed. Applied over every task's block.
BF16 = {"gcmr_precision": "bfloat16", "landmark_precision": "bfloat16"}
RUN_SETTINGS: dict[str, tuple[str, Mapping[str, Any]]] = {
    "aclg_bf16": (
        "Runs the landmark graph's low-level values (graph edges and landmark selection) in bfloat16 under torch\n"
        "autocast: about 2x faster landmark work where matmuls have bf16 units (CPUs with AMX or AVX512-BF16,\n"
        "recent GPUs), several times slower where they have not; the graph's pruning, shortest paths and every\n"
        "loss stay float32. Kept to reproduce the runs made with it: aclg.yml's default 'auto' takes bf16 where\n"
        "it is native and float32 elsewhere.",
        {"landmark_precision": "bfloat16"},
    ),
    "aclg_gcmr_bf16": (
        "Runs the landmark graph's values and GCMR's extra terms (relabel candidates, gradient penalty, planning)\n"
        "in bfloat16 under torch autocast: 1.5-2x faster where matmuls have bf16 units (CPUs with AMX, recent\n"
        "GPUs), several times slower where they have not; the TD losses and the optimiser steps stay float32.\n"
        "Kept to reproduce the runs made with it: aclg_gcmr.yml's default 'auto' takes bf16 where it is native\n"
        "and float32 elsewhere.",
        BF16,
    ),
}


def block(env_id: str, name: str, overrides: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """
    The zoo block of one env under one preset: for a listed id the block of the file, for any other the one the zoo
    derives (:func:`derived_block`).

    :param env_id: A registered id.
    :param name: A key of :data:`PRESETS`.
    :param overrides: Values the caller sets, which shape the derived ones (see :func:`sb3_hrl.methods.task_values`).
    :return: Zoo keys (``n_timesteps``, ``policy``, ``env_wrapper``), ``HierarchicalTD3`` arguments and the preset's run
        settings.
    """
    method_name = PRESETS[name]
    task, values = task_values(method_name, env_id, overrides)
    if task is None:
        n_timesteps = OUTSIDE_TABLE_BUDGET
    else:
        n_timesteps = task.method_overrides.get(method_name, {}).get("n_timesteps", task.n_timesteps)
    zoo: dict[str, Any] = {"n_timesteps": n_timesteps, "policy": "MultiInputPolicy"}
    wrappers = env_wrappers(task)
    if wrappers:
        zoo["env_wrapper"] = list(wrappers)
    return {**zoo, **values, **(RUN_SETTINGS[name][1] if name in RUN_SETTINGS else {})}


def derived_block(env_id: str, default: Mapping[str, Any]) -> dict[str, Any]:
    """
    The block of an id that a preset file does not list, from the file's ``default`` block: the preset that
    :data:`DERIVE_KEY` names, on the env, with the block's other entries (the caller's ``--hyperparams``) on top.
    """
    values = dict(default)
    name = values.pop(DERIVE_KEY)
    if name not in PRESETS:
        raise ValueError(f"{DERIVE_KEY}: {name!r} names no preset of sb3-hrl: use one of {tuple(PRESETS)}.")
    return {**block(env_id, name, values), **values}


def preset(name: str) -> dict[str, dict[str, Any]]:
    """Every listed task's block of the preset ``name`` (a key of :data:`PRESETS`), keyed by env id, and the
    ``default`` block from which the zoo derives the block of any other id."""
    return {**{env_id: block(env_id, name) for env_id in ALL_TASKS}, "default": {DERIVE_KEY: name}}


def _scalar(value: Any) -> str:
    """One YAML scalar that PyYAML (the zoo's loader) reads back as ``value``."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        text = repr(value)
        # PyYAML's YAML 1.1 resolver needs a dot and a signed exponent to read a float: tag the others.
        return text if "." in text and "e" not in text else f"!!float {text}"
    if isinstance(value, str):
        return "'" + value.replace("'", "''") + "'"
    if isinstance(value, list):
        return "[" + ", ".join(_scalar(item) for item in value) + "]"
    if isinstance(value, Mapping):
        return "{" + ", ".join(f"{key}: {_scalar(item)}" for key, item in value.items()) + "}"
    raise TypeError(f"No YAML form for {value!r} of type {type(value).__name__}")


def header(name: str) -> str:
    """The comment at the top of ``name``.yml: what it selects, how to use it and that it is generated."""
    method_name = PRESETS[name]
    lines = METHODS[method_name].description.splitlines()
    if name in RUN_SETTINGS:
        lines += RUN_SETTINGS[name][0].splitlines()
    if name == "hier_td3":
        default = "The default configuration of `python -m rl_zoo3.train --algo hier_td3`"
        lines = [f"{default}, the same as {method_name}.yml:", *lines]
    else:
        command = "python -m rl_zoo3.train --algo hier_td3 --env AntMazeU-v0"
        lines.append(f"Select with: {command} -conf hyperparams/{name}.yml")
    lines += [
        "Per-task values: sb3_hrl/envs/tasks.py (TASKS, STOCK_FAMILIES) and the scale rules of sb3_hrl/envs/scale.py;",
        "per-method values: sb3_hrl/methods.py (METHODS).",
        "The zoo evaluates every 25k steps over 5 episodes by default; the papers evaluate every 5k steps",
        "over 10 episodes: add `--eval-freq 5000 --eval-episodes 10` to reproduce their curves.",
        "Generated by `python -m sb3_hrl.presets` from the task table: do not edit, edit the table and rerun.",
    ]
    return "".join(f"# {line}\n" for line in lines)


def render(name: str) -> str:
    """The full text of ``hyperparams/<name>.yml``."""
    parts = [header(name)]
    for env_id, values in preset(name).items():
        if env_id == "default":
            parts.append(f"\n{DEFAULT_COMMENT.rstrip()}")
        parts.append(f"\n{env_id}:\n" + "".join(f"  {key}: {_scalar(value)}\n" for key, value in values.items()))
    return "".join(parts)


def write(directory: Path = HYPERPARAMS_DIR) -> list[Path]:
    """Write every preset file into ``directory``; return their paths."""
    paths = []
    for name in PRESETS:
        path = directory / f"{name}.yml"
        path.write_text(render(name))
        paths.append(path)
    return paths


def stale(directory: Path = HYPERPARAMS_DIR) -> list[Path]:
    """The preset files of ``directory`` that are missing or differ from the generated text."""
    paths = [directory / f"{name}.yml" for name in PRESETS]
    return [path for path, name in zip(paths, PRESETS) if not path.is_file() or path.read_text() != render(name)]


def main(argv: Sequence[str] | None = None) -> None:
    """Command-line entry: ``python -m sb3_hrl.presets [--check] [--dir DIR]``."""
    parser = argparse.ArgumentParser(prog="python -m sb3_hrl.presets", description=__doc__.splitlines()[0])
    parser.add_argument("--dir", type=Path, default=HYPERPARAMS_DIR, help="folder of the preset files")
    parser.add_argument("--check", action="store_true", help="only report the files that differ; exit 1 if any")
    args = parser.parse_args(argv)
    if not args.dir.is_dir():
        parser.error(f"no folder {args.dir}: run from a source checkout of sb3-hrl or pass --dir")
    if args.check:
        outdated = stale(args.dir)
        for path in outdated:
            print(f"{path} is out of date: run python -m sb3_hrl.presets")
        parser.exit(1 if outdated else 0)
    for path in write(args.dir):
        print(path)


if __name__ == "__main__":
    main()
