"""The RL-Zoo3 preset files ``hyperparams/<preset>.yml``, generated from the task table.

Each preset selects one method of the HIRO -> HRAC -> HIGL -> ACLG -> GCMR lineage and holds one block per task
of :data:`sb3_hrl.envs.tasks.TASKS`. A block is the task's :class:`~sb3_hrl.envs.tasks.Hyperparams` restricted to
the groups the method reads, then the method's own constants, then the task's overrides for that method, so
every number has one home: the task table for per-task values, :data:`METHODS` for per-method ones.

``python -m sb3_hrl.presets`` rewrites the files (``--check`` only compares them); a test asserts that the
committed files equal what this module generates.
"""

from __future__ import annotations

import argparse
import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sb3_hrl.dynamics import MAX_LOGVAR
from sb3_hrl.envs.tasks import TASKS, Hyperparams, Task

HYPERPARAMS_DIR = Path(__file__).resolve().parents[1] / "hyperparams"
TIME_FEATURE_WRAPPER = "sb3_hrl.envs.wrappers.TimeFeatureWrapper"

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

    :param description: What the method adds, for the file header.
    :param groups: The :class:`Hyperparams` groups whose per-task values the method uses.
    :param constants: Values the method sets on every task (they override the task's shared values).
    """

    description: str
    groups: tuple[str, ...]
    constants: Mapping[str, Any]


METHODS: dict[str, Method] = {
    "hiro": Method(
        "HIRO (Nachum et al., 2018): HierarchicalTD3 with off-policy correction, no guidance.",
        ("core",),
        {},
    ),
    "hrac": Method(
        "HRAC (Zhang et al., 2020): HIRO plus the adjacency constraint on the high-level actor, with HRAC's\n"
        "lambda_adj 20 and its adjacency of up to c - 1 steps (adjacency_factor 1.0).",
        ("core", "adjacency"),
        {"adjacency_coef": 20.0, "adjacency_factor": 1.0},
    ),
    "higl": Method(
        "HIGL (Kim et al., 2021): landmark-guided subgoals through the adjacency network's hinge, lambda_landmark 20,\n"
        "HIGL's landmark counts and pseudo-landmark shifts.",
        ("core", "adjacency", "landmarks"),
        {"adjacency_coef": 0.0, "landmark_loss": "higl", "landmark_coef": 20.0},
    ),
    "aclg": Method(
        "ACLG (Wang et al., the GCMR paper's baseline): the adjacency constraint plus the disentangled landmark\n"
        "term ||sg_pseudo - (ag + sg)||^2.",
        ("core", "adjacency", "landmarks"),
        {"landmark_loss": "aclg"},
    ),
    "gcmr": Method(
        "GCMR on the HIRO core: model-based off-policy correction with soft relabelling, the model-inferred\n"
        "gradient penalty and one-step rollout planning, no landmark guidance.",
        ("core", "gcmr"),
        GCMR,
    ),
    "aclg_gcmr": Method(
        "ACLG + GCMR (Wang et al.), the GCMR paper's method: ACLG's guidance with GCMR's model-based correction,\n"
        "gradient penalty and one-step rollout planning.",
        ("core", "adjacency", "landmarks", "gcmr"),
        {"landmark_loss": "aclg", **GCMR},
    ),
    "aclg_gcmr_reference": Method(
        "ACLG + GCMR as the authors' code runs it, the control for claims about the method: the reference's\n"
        "segment dynamics model (first action -> c-step change) with its training and one-sided sampling, target\n"
        "networks moved after every critic update, the penalty bound / 2048, Huber TD losses, critic weight decay\n"
        "1e-4, the low-level actor on every 5th critic update, and its target noise and probes in raw units.",
        ("core", "adjacency", "landmarks", "gcmr"),
        {"landmark_loss": "aclg", **GCMR, **REFERENCE_CODE},
    ),
}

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


def block(task: Task, method_name: str) -> dict[str, Any]:
    """
    The zoo block of one task under one method.

    :param task: The task's entry of ``TASKS``.
    :param method_name: A key of :data:`METHODS`.
    :return: Zoo keys (``n_timesteps``, ``policy``, ``env_wrapper``) and ``HierarchicalTD3`` arguments.
    """
    method = METHODS[method_name]
    values: dict[str, Any] = {"n_timesteps": task.n_timesteps, "policy": "MultiInputPolicy"}
    if task.time_feature:
        # The reference observation carries a clock feature (t * 0.001); sb3-contrib's wrapper supplies one.
        values["env_wrapper"] = [TIME_FEATURE_WRAPPER]
    for spec in dataclasses.fields(Hyperparams):
        value = getattr(task.hyperparams, spec.name)
        if spec.metadata["group"] in method.groups and value is not None:
            values[spec.name] = list(value) if isinstance(value, tuple) else value
    values.update(method.constants)
    values.update(task.method_overrides.get(method_name, {}))
    return values


def preset(name: str) -> dict[str, dict[str, Any]]:
    """Every task's block of the preset ``name`` (a key of :data:`PRESETS`), keyed by env id."""
    settings = RUN_SETTINGS[name][1] if name in RUN_SETTINGS else {}
    return {env_id: {**block(task, PRESETS[name]), **settings} for env_id, task in TASKS.items()}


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
        "Per-task values: sb3_hrl/envs/tasks.py (TASKS); per-method values: sb3_hrl/presets.py (METHODS).",
        "The zoo evaluates every 25k steps over 5 episodes by default; the papers evaluate every 5k steps",
        "over 10 episodes: add `--eval-freq 5000 --eval-episodes 10` to reproduce their curves.",
        "Generated by `python -m sb3_hrl.presets` from the task table: do not edit, edit the table and rerun.",
    ]
    return "".join(f"# {line}\n" for line in lines)


def render(name: str) -> str:
    """The full text of ``hyperparams/<name>.yml``."""
    parts = [header(name)]
    for env_id, values in preset(name).items():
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
