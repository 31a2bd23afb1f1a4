"""``python -m sb3_hrl.benchmark results``: the learning runs in a folder of ``learn`` results as one Markdown table.

One row per configuration, from its runs' CSVs and JSONs: the seeds, the steps trained, the first evaluation with
any success (per seed), the success rate at the last evaluation and its mean over the last 50k steps (means over
the seeds), the wall time (per seed) and the machine the run finished on (per seed, where the seeds ran on
different ones). Where the seeds stopped at different steps (one still training), the steps and both success
columns are given per seed, since a mean over seeds at different points of training is no point of any curve.
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from sb3_hrl.benchmark.learn import first_success, read_csv, result_csvs

LAST_STEPS = 50_000
"""The window of the late-success column: evaluations in the last this many steps of a run."""
COLUMNS = ("configuration", "seeds", "steps", "first success", "success at the end", "mean, last 50k", "wall time", "machine")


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


def summary_rows(env_id: str, out: Path) -> list[dict[str, str]]:
    """One row per configuration with results for ``env_id`` in ``out`` (in the order of their names)."""
    runs: dict[str, list[int]] = defaultdict(list)
    for config, seed in result_csvs(env_id, out):
        runs[config].append(seed)
    rows = []
    for config in sorted(runs):
        seeds = sorted(runs[config])
        curves = [read_csv(out / f"{env_id}_{config}_seed{seed}.csv") for seed in seeds]
        metas = [json.loads(path.read_text()) if path.is_file() else {} for path in (out / f"{env_id}_{config}_seed{s}.json" for s in seeds)]
        last_steps = [float(curve["steps"][-1]) for curve in curves]
        first = ["none" if step is None else _steps(step) for step in map(first_success, curves)]
        late = [curve["success_rate"][curve["steps"] > curve["steps"][-1] - LAST_STEPS].mean() for curve in curves]
        end = [curve["success_rate"][-1] for curve in curves]
        machines = [_machine(meta) for meta in metas]
        if len(set(last_steps)) == 1:
            steps, end_rate, late_rate = _steps(last_steps[0]), f"{np.mean(end):.2f}", f"{np.mean(late):.2f}"
        else:
            steps = ", ".join(map(_steps, last_steps))
            end_rate, late_rate = (", ".join(f"{value:.2f}" for value in values) for values in (end, late))
        rows.append(
            {
                "configuration": config,
                "seeds": ", ".join(map(str, seeds)),
                "steps": steps,
                "first success": ", ".join(first),
                "success at the end": end_rate,
                "mean, last 50k": late_rate,
                "wall time": ", ".join(_hours(curve["wall_time_s"][-1]) for curve in curves),
                "machine": machines[0] if len(set(machines)) == 1 else "; ".join(machines),
            }
        )
    return rows


def markdown(rows: list[dict[str, str]]) -> str:
    lines = ["| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    lines += ["| " + " | ".join(row[column] for column in COLUMNS) + " |" for row in rows]
    return "\n".join(lines)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--env", required=True, help="Task id, e.g. AntMazeU-v0.")
    parser.add_argument("--out", type=Path, required=True, help="The folder of the learn results, e.g. benchmarks/AntMazeU-v0.")


def main(args: argparse.Namespace) -> int:
    rows = summary_rows(args.env, args.out)
    if not rows:
        raise SystemExit(f"No run of {args.env} in {args.out}: expected files {args.env}_<config>_seed<s>.csv.")
    print(markdown(rows))
    return 0
