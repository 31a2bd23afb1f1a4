"""``python -m sb3_hrl.benchmark results``: the learning runs in a folder of ``learn`` results as one Markdown table.

One row per method, from its runs' CSVs and JSONs. A preset belongs to its method (``sb3_hrl.presets.PRESETS``:
``aclg`` and ``aclg_bf16`` are ACLG), a flat configuration (``td3_her``) is its own; a run of a dynamics-model
method that started before 0.2.0's model fixes (or names another ``dynamics_model`` in its JSON) trained another
model, so it has a row of its own, labelled so (see ``learn.method_label``). The columns:

- **method**: the method's name;
- **seeds**: the seeds of its runs, in the order of every per-seed column;
- **preset**: the preset file (``hyperparams/<preset>.yml``, or the benchmark's ``td3_her.yml``) of each run, once
  where all runs share it;
- **precision**: ``bf16`` where a run's landmark values or GCMR terms (HIRO's correction included) ran under bf16
  autocast, ``float32`` otherwise (flat TD3 is float32): as its JSON records the ``"auto"`` settings resolved on
  its machine, or, for runs from before those were recorded, as its preset set them; once where all runs agree;
- **steps**: the steps trained;
- **first success**: per seed, the first evaluation with any success (``none`` if there is none);
- **success at the end** and **mean, last 50k**: the success rate at the last evaluation and its mean over the
  evaluations of the last 50k steps, means over the seeds;
- **wall time**: per seed, the training time the curve shows, resumes included;
- **machine**: cores, torch threads and, where the run recorded it, whether the CPU multiplies bf16 natively; once
  where all runs agree, else per seed.

Where the seeds stopped at different steps (one still training), the steps and both success columns are given per
seed, since a mean over seeds at different points of training is no point of any curve.

``--first-success`` prints instead, per method, the samples and training hours to each seed's first success and
the mean success over the last 50k steps (the README's "Which method should I use" rows; runs of the pre-0.2.0
models are left out: they are not what the method trains today).

``--windows 50000,80000`` prints instead, per method, the mean success over the evaluations in each window of
steps that the given step counts bound (here up to 50k, over 50k-80k, and after 80k to the end) and at the last
evaluation, each a mean over the seeds of the seed's mean over the window: the shape of the curves that the
summary's two success columns average away. All the folder's runs must have ended at the same step.

``--plot`` also redraws the folder's ``<env>_success_rate.png`` from the same runs, each to its own end (see
``learn.curves_figure``).
"""

from __future__ import annotations

import argparse
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from sb3_hrl.benchmark.learn import OTHER_MODEL, PRE_FIX, first_success, plot_folder, read_csv, read_meta, runs_by_method
from sb3_hrl.presets import PRESETS, RUN_SETTINGS

LAST_STEPS = 50_000
"""The window of the late-success column: evaluations in the last this many steps of a run."""
COLUMNS = (
    "method", "seeds", "preset", "precision", "steps", "first success", "success at the end", "mean, last 50k",
    "wall time", "machine",
)  # fmt: skip


def _steps(value: float) -> str:
    return f"{value / 1000:g}k"


def _hours(seconds: float) -> str:
    return f"{seconds / 3600:.1f} h"


def _machine(meta: dict[str, Any]) -> str:
    cores = meta.get("cpu_count")
    threads = meta.get("threads")
    parts = [f"{cores} cores" if cores else None, f"{threads} thread(s)" if threads else None]
    bf16 = meta.get("bf16", {})
    if bf16:
        parts.append("native bf16" if bf16.get("native_bf16") else "no native bf16")
    return ", ".join(part for part in parts if part) or "-"


def _precision(config: str, meta: dict[str, Any]) -> str:
    """``bf16`` or ``float32`` (see the module's docstring); a run resumed in another precision names each in turn."""
    if config not in PRESETS:
        return "float32"
    segments = [meta] + meta.get("resumed", [])
    # Runs before "auto" recorded nothing: they ran what their preset set, float32 unless it set bf16.
    preset = dict(RUN_SETTINGS.get(config, ("", {}))[1])
    recorded = [segment.get("precisions", preset) for segment in segments]
    names = ["bf16" if "bfloat16" in settings.values() else "float32" for settings in recorded]
    return ", then ".join(dict.fromkeys(names))


def _once_or_each(values: list[str], separator: str = ", ") -> str:
    """One value where all runs share it, else one per seed."""
    return values[0] if len(set(values)) == 1 else separator.join(values)


def summary_rows(env_id: str, out: Path) -> list[dict[str, str]]:
    """One row per method with results for ``env_id`` in ``out`` (see the module's docstring for the columns)."""
    rows = []
    for label, runs in runs_by_method(env_id, out).items():
        names = [f"{env_id}_{config}_seed{seed}" for config, seed in runs]
        curves = [read_csv(out / f"{name}.csv") for name in names]
        metas = [read_meta(out / f"{name}.json") for name in names]
        last_steps = [float(curve["steps"][-1]) for curve in curves]
        first = ["none" if step is None else _steps(step) for step in map(first_success, curves)]
        late = [curve["success_rate"][curve["steps"] > curve["steps"][-1] - LAST_STEPS].mean() for curve in curves]
        end = [curve["success_rate"][-1] for curve in curves]
        if len(set(last_steps)) == 1:
            steps, end_rate, late_rate = _steps(last_steps[0]), f"{np.mean(end):.2f}", f"{np.mean(late):.2f}"
        else:
            steps = ", ".join(map(_steps, last_steps))
            end_rate, late_rate = (", ".join(f"{value:.2f}" for value in values) for values in (end, late))
        rows.append(
            {
                "method": label,
                "seeds": ", ".join(str(seed) for _, seed in runs),
                "preset": _once_or_each([config for config, _ in runs]),
                "precision": _once_or_each([_precision(config, meta) for (config, _), meta in zip(runs, metas)]),
                "steps": steps,
                "first success": ", ".join(first),
                "success at the end": end_rate,
                "mean, last 50k": late_rate,
                "wall time": ", ".join(_hours(curve["wall_time_s"][-1]) for curve in curves),
                "machine": _once_or_each([_machine(meta) for meta in metas], "; "),
            }
        )
    return rows


FIRST_SUCCESS_COLUMNS = (
    "task", "method", "samples to the first success, per seed", "hours to it", "mean success, last 50k",
)  # fmt: skip


def first_success_rows(env_id: str, out: Path) -> list[dict[str, str]]:
    """Per method of ``env_id`` in ``out``, the samples and hours to each seed's first success (see the docstring)."""
    late = {row["method"]: row["mean, last 50k"] for row in summary_rows(env_id, out)}
    rows = []
    for label, runs in runs_by_method(env_id, out).items():
        if PRE_FIX in label or OTHER_MODEL in label:
            continue
        samples, hours = [], []
        for config, seed in runs:
            curve = read_csv(out / f"{env_id}_{config}_seed{seed}.csv")
            step = first_success(curve)
            if step is None:
                samples.append("none")
                hours.append(f"none by {_steps(curve['steps'][-1])}")
            else:
                samples.append(_steps(step))
                hours.append(f"{curve['wall_time_s'][curve['steps'] == step][0] / 3600:.1f}")
        rows.append(
            {
                "task": f"`{env_id}`",
                "method": label,
                "samples to the first success, per seed": ", ".join(samples),
                "hours to it": ", ".join(hours),
                "mean success, last 50k": late[label],
            }
        )
    return rows


def window_table(env_id: str, out: Path, bounds: tuple[int, ...]) -> tuple[tuple[str, ...], list[dict[str, str]]]:
    """The columns and, per method, the rows of ``--windows``: mean success per window of steps (see the docstring).

    A column is named by the first and last evaluated steps of its window over the folder's runs. Runs that end at
    different steps, a bound at or past their end and a run with no evaluation in a window are errors: each would
    average parts of curves that are not the same window.
    """
    methods = {label: [read_csv(out / f"{env_id}_{config}_seed{seed}.csv") for config, seed in runs]
               for label, runs in runs_by_method(env_id, out).items()}  # fmt: skip
    curves = [curve for method in methods.values() for curve in method]
    ends = sorted({int(curve["steps"][-1]) for curve in curves})
    if len(ends) > 1:
        raise ValueError(f"--windows: the runs of {env_id} end at different steps ({', '.join(map(_steps, ends))}), "
                         "and a window of one is no window of another; compare them when all have finished.")
    if bounds[-1] >= ends[0]:
        raise ValueError(f"--windows {','.join(map(str, bounds))}: the runs of {env_id} end at {_steps(ends[0])}; "
                         "give step counts below that.")
    edges = (0, *bounds, ends[0])

    def window(curve: dict[str, np.ndarray], index: int) -> np.ndarray:
        return (curve["steps"] > edges[index]) & (curve["steps"] <= edges[index + 1])

    names = []
    for index in range(len(edges) - 1):
        if not all(window(curve, index).any() for curve in curves):
            raise ValueError(f"--windows {','.join(map(str, bounds))}: a run of {env_id} has no evaluation in "
                             f"{_steps(edges[index])}-{_steps(edges[index + 1])}; give bounds further apart.")
        steps = np.concatenate([curve["steps"][window(curve, index)] for curve in curves])
        first, last = _steps(steps.min()), _steps(steps.max())
        names.append(first if first == last else f"{first}-{last}")
    columns = ("method", *names, f"at {_steps(ends[0])}")
    rows = []
    for label, method in methods.items():
        means = [np.mean([curve["success_rate"][window(curve, index)].mean() for curve in method])
                 for index in range(len(names))]  # fmt: skip
        end = np.mean([curve["success_rate"][-1] for curve in method])
        rows.append(dict(zip(columns, (label, *(f"{mean:.2f}" for mean in means), f"{end:.2f}"))))
    return columns, rows


def step_bounds(text: str) -> tuple[int, ...]:
    """``--windows``' argument: increasing positive step counts, comma-separated."""
    try:
        bounds = tuple(int(word) for word in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected step counts separated by commas, e.g. 50000,80000") from None
    if any(bound <= 0 for bound in bounds) or list(bounds) != sorted(set(bounds)):
        raise argparse.ArgumentTypeError(f"{text!r}: the step counts must be positive and increasing, e.g. 50000,80000")
    return bounds


def markdown(rows: list[dict[str, str]], columns: tuple[str, ...] = COLUMNS) -> str:
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(row[column] for column in columns) + " |" for row in rows]
    return "\n".join(lines)


def redraw(env_id: str, out: Path) -> tuple[Path | None, list[str]]:
    """The folder's plot, under the evaluation protocol most of its runs' JSONs record."""
    metas = [read_meta(out / f"{env_id}_{config}_seed{seed}.json") for runs in runs_by_method(env_id, out).values()
             for config, seed in runs]  # fmt: skip
    protocols = Counter((meta["eval_freq"], meta["eval_episodes"]) for meta in metas if "eval_freq" in meta)
    if not protocols:
        return None, []
    (eval_freq, eval_episodes), _ = protocols.most_common(1)[0]
    return plot_folder(env_id, out, eval_freq, eval_episodes)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--env", required=True, help="Task id, e.g. AntMazeU-v0.")
    parser.add_argument("--out", type=Path, required=True, help="The folder of the learn results, e.g. benchmarks/AntMazeU-v0.")
    table = parser.add_mutually_exclusive_group()
    table.add_argument(
        "--first-success",
        action="store_true",
        help="Print the samples and hours to each seed's first success per method instead of the full table.",
    )
    table.add_argument(
        "--windows",
        type=step_bounds,
        metavar="STEPS,...",
        help="Print instead the mean success per method over the windows of steps these bound, e.g. 50000,80000.",
    )
    parser.add_argument(
        "--plot", action="store_true", help="Also redraw <out>/<env>_success_rate.png from the folder's runs."
    )


def main(args: argparse.Namespace) -> int:
    if not runs_by_method(args.env, args.out):
        raise SystemExit(f"No run of {args.env} in {args.out}: expected files {args.env}_<config>_seed<s>.csv.")
    if args.first_success:
        print(markdown(first_success_rows(args.env, args.out), FIRST_SUCCESS_COLUMNS))
    elif args.windows:
        try:
            columns, rows = window_table(args.env, args.out, args.windows)
        except ValueError as error:
            raise SystemExit(str(error)) from None
        print(markdown(rows, columns))
    else:
        print(markdown(summary_rows(args.env, args.out)))
    if args.plot:
        png, drawn = redraw(args.env, args.out)
        print(f"plot: {png} ({', '.join(drawn)})" if png else "plot: no run with a JSON to draw")
    return 0
