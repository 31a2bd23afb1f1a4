"""``python -m sb3_hrl.benchmark soak``: one long training run that records, every ``--every`` steps, its
memory, its speed and the size of every structure that could grow, to show that nothing grows but the replay
buffers and that nothing turns non-finite.

The replay buffers are allocated at full size, but their pages become resident only as rows are written, so the
resident memory (RSS) of a healthy run rises with the rows stored. The report therefore subtracts the bytes of
the rows written so far (``buffer_mb``) from the RSS: ``rss_minus_buffer_mb`` is what must stay flat. Beside it
are the adjacency memory (cells and adjacent pairs: bounded by the area the agent visits), the novelty queue
and the landmarks (fixed capacities), the subgoal-distance window and SB3's episode-info buffer (bounded
deques), and the number of non-finite weights over every network (policy, dynamics model, adjacency network,
RND); training itself stops with an error at the first non-finite loss (``on_non_finite="raise"``).

The run uses the preset's own schedule (no start step is moved). ``--set key=value`` overrides a constructor
argument of the preset (the value is read as YAML), e.g. to make the paper's costliest settings cheaper so that
100k steps fit in an hour on a small CPU: the structures and code paths are the same, only their cadence is not.

Output: ``<out>.csv`` (one row per record), ``<out>.json`` (command, machine, settings, summary) and
``<out>.png`` (RSS, RSS minus buffers and steps/s against steps).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env

from sb3_hrl.benchmark.configs import find_config, model_spec, parse_overrides
from sb3_hrl.benchmark.speed import machine, peak_rss_mb

AUXILIARY_NETWORKS = ("dynamics", "adjacency_network", "rnd")
SIZE_KEYS = (
    "adjacency_cells",
    "adjacency_pairs",
    "novelty_queue",
    "landmarks",
    "subgoal_distance_window",
    "episode_info_buffer",
)


def current_rss_mb() -> float:
    """Resident memory of this process now, MiB (Linux ``/proc``; elsewhere the peak, which can only rise)."""
    try:
        with open("/proc/self/statm") as file:
            resident_pages = int(file.read().split()[1])
    except OSError:
        return peak_rss_mb()
    return resident_pages * os.sysconf("SC_PAGE_SIZE") / 2**20


def buffer_bytes_written(model: Any) -> int:
    """Bytes of the rows stored so far in the hierarchical replay buffer (both levels, every field)."""
    total = 0
    for level in (model.replay_buffer.low, model.replay_buffer.high):
        ring = level.ring
        row_bytes = sum(store[0].numel() * store.element_size() for store in ring.data.values())
        total += len(ring) * row_bytes
    return total


def non_finite_weights(model: Any) -> int:
    """Number of non-finite weights and NaN buffer entries over every network the model holds (a buffer may be
    infinite by design: the dynamics model's state bounds are +-inf until its first fit)."""
    modules = [model.policy] + [getattr(model, name, None) for name in AUXILIARY_NETWORKS]
    modules = [module for module in modules if module is not None]
    weights = [(~th.isfinite(p)).sum() for module in modules for p in module.parameters()]
    buffers = [th.isnan(b).sum() for module in modules for b in module.buffers() if b.is_floating_point()]
    return int(sum(count.item() for count in weights + buffers))


def structure_sizes(model: Any) -> dict[str, int]:
    """Sizes of the structures that could grow without bound if a bug let them (-1 where the model has none)."""
    memory = getattr(model, "adjacency_memory", None)
    queue = getattr(model, "novelty_queue", None)
    graph = getattr(model, "landmark_graph", None)
    return {
        "adjacency_cells": memory.n_cells if memory is not None else -1,
        "adjacency_pairs": memory.n_adjacent_pairs if memory is not None else -1,
        "novelty_queue": len(queue) if queue is not None else -1,
        "landmarks": graph.n_landmarks if graph is not None else -1,
        "subgoal_distance_window": len(model._subgoal_distances),
        "episode_info_buffer": len(model.ep_info_buffer or ()),
    }


def gcmr_state(model: Any) -> dict[str, int]:
    """Which costly features were working at the record: dynamics fits so far, and whether the gradient penalty
    and planning term (``gcmr_active``) run (-1 where the model has none)."""
    dynamics = getattr(model, "dynamics", None)
    return {
        "dynamics_fits": int(dynamics.n_fits) if dynamics is not None else -1,
        "gcmr_active": int(model.gcmr_active) if dynamics is not None else -1,
    }


class SoakRecorder(BaseCallback):
    """Records memory, speed, structure sizes and weight health every ``every`` steps.

    :param every: Steps between records.
    """

    def __init__(self, every: int, verbose: int = 0) -> None:
        super().__init__(verbose)
        self.every = every
        self.rows: list[dict[str, float]] = []
        self._last_time = self._last_step = 0.0
        self._start = 0.0

    def _on_training_start(self) -> None:
        self._start = self._last_time = time.perf_counter()
        self._last_step = self.num_timesteps

    def _on_step(self) -> bool:
        if self.num_timesteps % self.every == 0:
            self.record()
        return True

    def _on_training_end(self) -> None:
        if not self.rows or self.rows[-1]["steps"] != self.num_timesteps:
            self.record()

    def record(self) -> None:
        now = time.perf_counter()
        rss, buffer_mb = current_rss_mb(), buffer_bytes_written(self.model) / 2**20
        row = {
            "steps": self.num_timesteps,
            "wall_s": now - self._start,
            "steps_per_s": (self.num_timesteps - self._last_step) / max(now - self._last_time, 1e-9),
            "rss_mb": rss,
            "buffer_mb": buffer_mb,
            "rss_minus_buffer_mb": rss - buffer_mb,
            **structure_sizes(self.model),
            **gcmr_state(self.model),
            "non_finite_weights": non_finite_weights(self.model),
            "skipped_updates": self.model._n_skipped_updates,
        }
        self.rows.append(row)
        self._last_time, self._last_step = now, self.num_timesteps
        if self.verbose:
            print(", ".join(f"{key}={value:.6g}" for key, value in row.items()), file=sys.stderr, flush=True)


def summarise(rows: list[dict[str, float]], warm_fraction: float = 0.25) -> dict[str, Any]:
    """Growth of memory and change of speed after the first ``warm_fraction`` of the run (the warm-up, the
    first graph refresh and the first model fit allocate once), and the health of the weights."""
    steps = np.array([row["steps"] for row in rows])
    settled = [row for row, step in zip(rows, steps) if step >= warm_fraction * steps[-1]]
    speeds = np.array([row["steps_per_s"] for row in settled])
    halves = np.array_split(speeds, 2)
    return {
        "steps": int(steps[-1]),
        "wall_s": rows[-1]["wall_s"],
        "from_step": int(settled[0]["steps"]),
        "rss_mb": [settled[0]["rss_mb"], rows[-1]["rss_mb"]],
        "buffer_mb": [settled[0]["buffer_mb"], rows[-1]["buffer_mb"]],
        "rss_minus_buffer_growth_mb": rows[-1]["rss_minus_buffer_mb"] - settled[0]["rss_minus_buffer_mb"],
        "rss_minus_buffer_max_mb": max(row["rss_minus_buffer_mb"] for row in settled),
        "steps_per_s_median_halves": [float(np.median(half)) for half in halves],
        "max_non_finite_weights": max(row["non_finite_weights"] for row in rows),
        "skipped_updates": rows[-1]["skipped_updates"],
        "max_sizes": {key: max(row[key] for row in rows) for key in SIZE_KEYS},
    }


def plot(rows: list[dict[str, float]], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = np.array([row["steps"] for row in rows]) / 1000
    fig, (memory, speed) = plt.subplots(1, 2, figsize=(10, 3.5))
    for key, label in (("rss_mb", "RSS"), ("buffer_mb", "replay rows written"), ("rss_minus_buffer_mb", "RSS - rows")):
        memory.plot(steps, [row[key] for row in rows], label=label)
    memory.set(xlabel="env steps (k)", ylabel="MiB", title="memory")
    memory.legend()
    speed.plot(steps, [row["steps_per_s"] for row in rows])
    speed.set(xlabel="env steps (k)", ylabel="env steps/s", title="speed (per record window)", ylim=(0, None))
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)


def _csv_cell(value: float) -> str:
    """Measurements to 6 significant digits; counts (steps, sizes) exactly, also past a million."""
    return f"{value:.6g}" if isinstance(value, float) else str(value)


def command_line(args: argparse.Namespace) -> str:
    """The command that reproduces this run."""
    words = ["python -m sb3_hrl.benchmark soak", f"--env {args.env}", f"--config {args.config}"]
    words += [f"--steps {args.steps}", f"--every {args.every}", f"--seed {args.seed}", f"--device {args.device}"]
    words += [f"--threads {args.threads}"] if args.threads is not None else []
    words += [f"--hyperparams {args.hyperparams}"] if args.hyperparams is not None else []
    words += [f"--set {pair}" for pair in args.overrides] + [f"--out {args.out}"]
    return " ".join(words)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--env", default="PointMazeU-v0", help="Task id (default: %(default)s).")
    parser.add_argument("--config", default="aclg_gcmr", help="Preset name of hyperparams/ (default: %(default)s).")
    parser.add_argument("--steps", type=int, default=100_000, help="Training steps (default: %(default)s).")
    parser.add_argument("--every", type=int, default=1000, help="Steps between records (default: %(default)s).")
    parser.add_argument("--seed", type=int, default=0, help="Seed (default: %(default)s).")
    parser.add_argument("--threads", type=int, default=None, help="torch.set_num_threads (default: torch's).")
    parser.add_argument("--device", default="cpu", help="Torch device (default: %(default)s).")
    parser.add_argument("--hyperparams", type=Path, default=None, help="Folder of the presets (default: shipped ones).")
    parser.add_argument(
        "--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE", help="Override a preset argument."
    )
    parser.add_argument("--out", type=Path, required=True, help="Output prefix: writes <out>.csv, .json and .png.")


def main(args: argparse.Namespace) -> int:
    if args.steps < 1 or not 1 <= args.every <= args.steps:
        raise SystemExit("--steps must be >= 1 and --every between 1 and --steps.")
    if args.threads is not None:
        th.set_num_threads(args.threads)
    import sb3_hrl  # noqa: F401  (registers the tasks)

    config = find_config(args.config, args.hyperparams)
    if config.algo != "hier_td3":
        raise SystemExit(f"The soak runs a HierarchicalTD3 preset; {args.config!r} is {config.algo}.")
    spec = model_spec(config, args.env)
    overrides = parse_overrides(args.overrides)
    kwargs = {**spec.kwargs, **overrides}
    env = make_vec_env(args.env, n_envs=1, seed=args.seed, wrapper_class=spec.env_wrapper)
    model = spec.algo_class(spec.policy, env, seed=args.seed, device=args.device, verbose=0, **kwargs)
    recorder = SoakRecorder(args.every, verbose=1)
    start_machine = machine()
    model.learn(args.steps, callback=recorder)
    env.close()

    args.out.parent.mkdir(parents=True, exist_ok=True)
    columns = list(recorder.rows[0])
    lines = [",".join(columns)] + [",".join(_csv_cell(row[c]) for c in columns) for row in recorder.rows]
    args.out.with_suffix(".csv").write_text("\n".join(lines) + "\n")
    report = {
        "command": command_line(args),
        "overrides": overrides,
        "machine": {**start_machine, "load_average_end": os.getloadavg()},
        "summary": summarise(recorder.rows),
    }
    args.out.with_suffix(".json").write_text(json.dumps(report, indent=2))
    plot(recorder.rows, args.out.with_suffix(".png"))
    print(json.dumps(report["summary"], indent=2))
    return 0
