"""``python -m sb3_hrl.benchmark refit``: a GCMR run's dynamics-model training rounds, replayed on its saved replay
buffer under other model settings.

Whether a dynamics model stays healthy depends on the data it is fitted to, which a synthetic stream does not
reproduce (the Ant's joint-velocity changes under a learning policy are far heavier-tailed than under random or
scripted gaits). The command rewinds the run's buffers to each round's step (``--start``, then every
``--every`` env steps, by default the model's own ``dynamics_start_step`` and ``dynamics_train_freq``; the
high level's buffer to the same share of its segments), fits one fresh ensemble warm-started round after round
exactly as a run does (``sb3_hrl.gcmr.training_rows`` and ``train_round``), and records each round's health
(``sb3_hrl.gcmr.HEALTH_COLUMNS``) and its wall time. ``--set KEY=VALUE`` overrides a ``dynamics_kwargs`` key, so two
calls compare settings on the same data. A run that trains no model (ACLG's, say) is fitted with the defaults of
``HierarchicalTD3``'s ``dynamics_kwargs``, which the GCMR presets keep. It writes ``<out>.csv`` (one row per round)
and ``<out>.json`` (command, settings, machine, summary); ``--save-dynamics`` also keeps the last round's ensemble
(its ``state_dict``), the model that ``python -m sb3_hrl.benchmark estimates`` reads.

The rounds' times check the cost of the model's training on a full buffer: a round past ``max_samples`` rows trains
on as many rows as every later one, so its wall time divided by the steps between rounds is the cost per env step
that a run pays from then on (the summary's ``full_data_env_step_ms``).

Example, the current defaults against the plain NLL under the reference's log-variance cap::

    python -m sb3_hrl.benchmark refit --model logs/hier_td3/AntMazeU-v0_1/rl_model_40000_steps.zip \\
        --replay-buffer logs/hier_td3/AntMazeU-v0_1/rl_model_replay_buffer_40000_steps.pkl --out refit/default
    python -m sb3_hrl.benchmark refit ... --set nll_beta=0 --set max_logvar=0.5 --set weight_decay=5e-5 --out refit/plain_nll
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from pathlib import Path
from typing import Any

import torch as th

from sb3_hrl import gcmr
from sb3_hrl.benchmark import saved_file
from sb3_hrl.benchmark.configs import parse_overrides
from sb3_hrl.benchmark.explore import health_table
from sb3_hrl.benchmark.speed import machine
from sb3_hrl.dynamics import DynamicsEnsemble
from sb3_hrl.hier_td3 import HierarchicalTD3


ROUND_COLUMNS = (*gcmr.HEALTH_COLUMNS, "rows", "seconds")
"""One row of ``<out>.csv``: the round's health, its training rows and its wall time."""


def refit_rounds(
    model: HierarchicalTD3, overrides: dict[str, Any], steps: list[int], seed: int
) -> tuple[list[dict[str, float]], DynamicsEnsemble]:
    """Rows (``ROUND_COLUMNS``) of a fresh ensemble (the model's ``dynamics_kwargs`` with ``overrides``) fitted at
    each of ``steps`` to the model's replay buffer as it was then, and the ensemble after the last round."""
    buffers = model.replay_buffer
    low, high = buffers.low.ring, buffers.high.ring
    if low.full or high.full:
        raise ValueError("The replay buffer has wrapped around: the rows of earlier steps are gone, so no round can be replayed.")
    n_low, n_high = len(low), len(high)
    kwargs = {**model.dynamics_kwargs, **overrides}
    settings = {**gcmr.DYNAMICS_DATA_DEFAULTS, **{k: v for k, v in kwargs.items() if k in gcmr.DYNAMICS_DATA_DEFAULTS}}
    model_kwargs = {k: v for k, v in kwargs.items() if k in gcmr.DYNAMICS_MODEL_KWARGS}
    with th.random.fork_rng(devices=[]):  # the initialisation is seeded without touching the caller's RNG
        th.manual_seed(seed)
        obs_dim, goal_dim, action_dim = model._dims
        ensemble = DynamicsEnsemble(obs_dim + goal_dim, action_dim, **model_kwargs)
    generator = th.Generator().manual_seed(seed)
    history = []
    try:
        for step in steps:
            low.rewind(step)
            high.rewind(round(step * n_high / n_low))
            if not gcmr.can_train(buffers, settings, ensemble.holdout_fraction):
                continue
            started = time.perf_counter()
            rows = gcmr.training_rows(buffers, settings, ensemble.holdout_fraction, generator)
            fit = gcmr.train_round(ensemble, rows, generator)
            seconds = time.perf_counter() - started
            history.append({**gcmr.health_row(step, fit), "rows": fit.n_samples + fit.n_holdout, "seconds": seconds})
    finally:
        low.rewind(n_low)
        high.rewind(n_high)
    return history, ensemble


def summarise(history: list[dict[str, float]], every: int) -> dict[str, float | None]:
    """The figures the model's health is judged on, over every round, and the cost of a round on the most rows any
    round trained on (``None`` where fewer than two rounds reached it), per round and per env step."""
    calibration = [row["calibration"] for row in history]
    most = max(row["rows"] for row in history)
    full = [row["seconds"] for row in history if row["rows"] == most]
    full_s = statistics.median(full) if len(full) >= 2 else None
    return {
        "rounds": len(history),
        "calibration_min": min(calibration),
        "calibration_max": max(calibration),
        "logvar_at_bound_max": max(row["logvar_at_bound"] for row in history),
        "weight_norm_first": history[0]["weight_norm"],
        "weight_norm_last": history[-1]["weight_norm"],
        "holdout_mse_mean": sum(row["holdout_mse"] for row in history) / len(history),
        "full_data_rows": most,
        "full_data_rounds": len(full),
        "full_data_round_s": full_s,
        "full_data_env_step_ms": None if full_s is None else 1000 * full_s / every,
    }


def command_line(args: argparse.Namespace) -> str:
    words = ["python -m sb3_hrl.benchmark refit", f"--model {args.model}", f"--replay-buffer {args.replay_buffer}"]
    words += [f"--start {args.start}"] if args.start is not None else []
    words += [f"--every {args.every}"] if args.every is not None else []
    words += [f"--seed {args.seed}", f"--threads {args.threads}"]
    words += [f"--set {pair}" for pair in args.overrides] + [f"--out {args.out}"]
    words += [f"--save-dynamics {args.save_dynamics}"] if args.save_dynamics is not None else []
    return " ".join(words)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--model", type=saved_file("zip"), required=True, help="A GCMR run's model zip (its settings and sizes).")
    parser.add_argument("--replay-buffer", type=saved_file("pkl"), required=True, help="The buffer saved with that model.")
    parser.add_argument("--start", type=int, default=None, help="Step of the first round (default: the model's dynamics_start_step).")
    parser.add_argument("--every", type=int, default=None, help="Env steps between rounds (default: the model's dynamics_train_freq).")
    parser.add_argument("--seed", type=int, default=0, help="Seed of the ensemble's initialisation and draws (default: %(default)s).")
    parser.add_argument("--threads", type=int, default=1, help="torch.set_num_threads (default: %(default)s).")
    parser.add_argument(
        "--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE", help="Override a dynamics_kwargs key."
    )
    parser.add_argument("--out", type=Path, required=True, help="Output prefix: writes <out>.csv and <out>.json.")
    parser.add_argument(
        "--save-dynamics", type=Path, default=None, metavar="PATH", help="Also save the last round's ensemble (torch state_dict)."
    )


def main(args: argparse.Namespace) -> int:
    th.set_num_threads(args.threads)
    overrides = parse_overrides(args.overrides)
    known = gcmr.DYNAMICS_MODEL_KWARGS + tuple(gcmr.DYNAMICS_DATA_DEFAULTS)
    unknown = sorted(set(overrides) - set(known))
    if unknown:
        raise SystemExit(f"--set {unknown}: not dynamics_kwargs keys; use {sorted(known)}.")
    try:
        model = HierarchicalTD3.load(args.model, device="cpu")
        model.load_replay_buffer(args.replay_buffer)
    except (ValueError, FileNotFoundError) as error:
        raise SystemExit(f"error: {error}") from None
    start = model.dynamics_start_step if args.start is None else args.start
    every = model.dynamics_train_freq if args.every is None else args.every
    if start < 1 or every < 1:
        raise SystemExit(f"--start and --every must be >= 1, got {start} and {every}.")
    steps = list(range(start, len(model.replay_buffer.low.ring) + 1, every))
    if not steps:
        raise SystemExit(f"The buffer holds {len(model.replay_buffer.low.ring)} steps, fewer than --start {start}.")
    started, start_machine = time.time(), machine()
    try:
        history, ensemble = refit_rounds(model, overrides, steps, args.seed)
    except ValueError as error:
        raise SystemExit(f"error: {error}") from None
    if not history:
        raise SystemExit("No round had enough rows to train on.")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    if args.save_dynamics is not None:
        args.save_dynamics.parent.mkdir(parents=True, exist_ok=True)
        th.save(ensemble.state_dict(), args.save_dynamics)
    lines = [",".join(ROUND_COLUMNS)] + [",".join(f"{row[c]:.6g}" for c in ROUND_COLUMNS) for row in history]
    args.out.with_suffix(".csv").write_text("\n".join(lines) + "\n")
    report = {
        "command": command_line(args),
        "dynamics_kwargs": {**model.dynamics_kwargs, **overrides},
        "wall_s": time.time() - started,
        "machine": {**start_machine, "load_average_end": os.getloadavg()},
        "summary": summarise(history, every),
    }
    args.out.with_suffix(".json").write_text(json.dumps(report, indent=2, default=str) + "\n")
    print(health_table(history))
    print(json.dumps(report["summary"], indent=2))
    return 0
