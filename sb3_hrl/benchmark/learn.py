"""``python -m sb3_hrl.benchmark learn``: success-rate curves of RL-Zoo3 training runs, one CSV per run and a
mean +- std plot per task.

Each (configuration, seed) is one ``python -m rl_zoo3.train`` process (``--algo hier_td3 -conf <preset>``, or
``--algo td3 -conf td3_her.yml`` for ``td3_her``) with the papers' evaluation (``--eval-freq 5000
--eval-episodes 10``; the zoo's evaluation env uses the task's evaluation goal). Its ``evaluations.npz``
(steps, rewards, successes) and its training ``monitor.csv`` (wall time) become ``<out>/<env>_<config>_seed<s>.csv``
with a ``.json`` beside it that records the exact commands.

A run whose CSV is complete is skipped, so the set accumulates over several calls. An interrupted run (zoo
logs without a complete CSV) is restarted from scratch rather than resumed with the zoo's ``-i``: that path
calls ``learn()`` with ``reset_num_timesteps=True``, so the step counter restarts at 0 and with it the
warm-up, every start step (landmarks, dynamics, GCMR) and the evaluation timesteps; and it loads the replay
buffer only from ``replay_buffer.pkl``, while the checkpoints of ``--save-freq`` write
``rl_model_replay_buffer_<n>_steps.pkl``. A resumed run would not be the run that was interrupted.

The plot reads the CSVs (not ``rl_zoo3.plots``: its scripts parse their own command line and draw the
standard error, while the papers' curves are mean +- std).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import shlex
import shutil
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from sb3_hrl.benchmark.configs import Config, PresetNotFoundError, find_config

DEFAULT_CONFIGS = ("hiro", "aclg", "aclg_gcmr", "td3_her")
CSV_COLUMNS = ("steps", "success_rate", "mean_reward", "std_reward", "wall_time_s")


@dataclass(frozen=True)
class Run:
    """One (configuration, seed) training run and where its results go."""

    config: Config
    env_id: str
    seed: int
    out: Path

    @property
    def name(self) -> str:
        return f"{self.env_id}_{self.config.name}_seed{self.seed}"

    @property
    def csv_path(self) -> Path:
        return self.out / f"{self.name}.csv"

    @property
    def meta_path(self) -> Path:
        return self.out / f"{self.name}.json"

    @property
    def log_dir(self) -> Path:
        return self.out / "zoo_logs" / self.name


@dataclass(frozen=True)
class Schedule:
    """Training length and evaluation protocol shared by every run of a call."""

    steps: int
    eval_freq: int
    eval_episodes: int

    @property
    def last_eval(self) -> int:
        """Step of the final evaluation (the zoo evaluates every ``eval_freq`` steps)."""
        return self.steps // self.eval_freq * self.eval_freq


def zoo_command(run: Run, schedule: Schedule, threads: int, device: str) -> list[str]:
    """The ``rl_zoo3.train`` command line of a run."""
    return [
        sys.executable, "-m", "rl_zoo3.train",
        "--algo", run.config.algo,
        "--env", run.env_id,
        "-conf", str(run.config.path.resolve()),
        "-n", str(schedule.steps),
        "--eval-freq", str(schedule.eval_freq),
        "--eval-episodes", str(schedule.eval_episodes),
        "--n-eval-envs", "1",
        "--seed", str(run.seed),
        "--num-threads", str(threads),
        "--device", device,
        "-f", str(run.log_dir.resolve()),
    ]  # fmt: skip


def read_csv(path: Path) -> dict[str, np.ndarray]:
    """A run's CSV as one array per column."""
    with open(path, newline="") as file:
        rows = list(csv.DictReader(file))
    return {column: np.array([float(row[column]) for row in rows]) for column in CSV_COLUMNS}


def is_complete(run: Run, schedule: Schedule) -> bool:
    """Whether the run's CSV reaches the final evaluation under the same evaluation protocol."""
    if not (run.csv_path.is_file() and run.meta_path.is_file()):
        return False
    meta = json.loads(run.meta_path.read_text())
    if (meta["eval_freq"], meta["eval_episodes"]) != (schedule.eval_freq, schedule.eval_episodes):
        return False
    steps = read_csv(run.csv_path)["steps"]
    return len(steps) > 0 and steps[-1] >= schedule.last_eval


def evaluation_rows(save_path: Path) -> list[dict[str, float]]:
    """CSV rows from a zoo run folder: ``evaluations.npz`` (rewards, successes) and ``0.monitor.csv``.

    Wall time is the monitor's clock (seconds since the training env was created, evaluations included) at
    the last training episode that ended by each evaluation step.
    """
    evaluations = np.load(save_path / "evaluations.npz")
    if "successes" not in evaluations:
        raise ValueError(f"{save_path}/evaluations.npz has no successes: the env does not report info['is_success'].")
    with open(save_path / "0.monitor.csv", newline="") as file:
        next(file)  # the monitor's JSON header line
        episodes = list(csv.DictReader(file))
    ends = np.cumsum([int(row["l"]) for row in episodes])
    clock = np.array([float(row["t"]) for row in episodes])
    rows = []
    for steps, rewards, successes in zip(evaluations["timesteps"], evaluations["results"], evaluations["successes"]):
        finished = np.searchsorted(ends, steps, side="right")
        rows.append(
            {
                "steps": int(steps),
                "success_rate": float(np.mean(successes)),
                "mean_reward": float(np.mean(rewards)),
                "std_reward": float(np.std(rewards)),
                "wall_time_s": float(clock[finished - 1]) if finished > 0 else float("nan"),
            }
        )
    return rows


def write_atomically(path: Path, text: str) -> None:
    """Write through a temporary file renamed into place, so a reader never sees half a file."""
    partial = path.with_name(f".{path.name}.partial")
    partial.write_text(text)
    os.replace(partial, path)


def train(run: Run, schedule: Schedule, threads: int, device: str, benchmark_command: str) -> str | None:
    """Train one run from scratch with the zoo and write its CSV; returns an error message, or None."""
    shutil.rmtree(run.log_dir, ignore_errors=True)
    run.log_dir.mkdir(parents=True)
    command = zoo_command(run, schedule, threads, device)
    log = run.log_dir / "train.log"
    started = datetime.now(timezone.utc)
    with open(log, "w") as output:
        # Started in the log folder, so a source checkout in the caller's directory cannot shadow the installed
        # package the zoo's start-up hook registers.
        result = subprocess.run(
            command, cwd=run.log_dir, stdout=output, stderr=subprocess.STDOUT,
            env={**os.environ, "OMP_NUM_THREADS": str(threads)}, check=False,
        )  # fmt: skip
    tail = "".join(log.read_text().splitlines(keepends=True)[-30:])
    if result.returncode != 0:
        return f"rl_zoo3.train exited with {result.returncode} (log: {log}):\n{tail}"
    save_paths = sorted((run.log_dir / run.config.algo).glob(f"{run.env_id}_*"))
    if len(save_paths) != 1 or not (save_paths[0] / "evaluations.npz").is_file():
        return f"no single zoo run folder with evaluations.npz under {run.log_dir} (log: {log}):\n{tail}"
    rows = evaluation_rows(save_paths[0])
    if not rows or rows[-1]["steps"] < schedule.last_eval:
        return f"the run stopped before its evaluation at step {schedule.last_eval} (interrupted?); log: {log}"
    def cell(row: dict[str, float], column: str) -> str:
        return str(row[column]) if column == "steps" else f"{row[column]:.6g}"

    lines = [",".join(CSV_COLUMNS)] + [",".join(cell(row, column) for column in CSV_COLUMNS) for row in rows]
    meta = {
        "env": run.env_id,
        "config": run.config.name,
        "seed": run.seed,
        "steps": schedule.steps,
        "eval_freq": schedule.eval_freq,
        "eval_episodes": schedule.eval_episodes,
        "config_file": str(run.config.path.resolve()),
        "zoo_command": shlex.join(command),
        "benchmark_command": benchmark_command,
        "threads": threads,
        "started": started.isoformat(timespec="seconds"),
        "finished": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "cpu_count": os.cpu_count(),
    }
    write_atomically(run.meta_path, json.dumps(meta, indent=2) + "\n")
    write_atomically(run.csv_path, "\n".join(lines) + "\n")
    return None


def train_or_report(run: Run, schedule: Schedule, threads: int, device: str, benchmark_command: str) -> str | None:
    """:func:`train`, with an unexpected error turned into its message so the other runs go on."""
    try:
        return train(run, schedule, threads, device, benchmark_command)
    except Exception as exc:  # one broken run (unreadable logs, a full disk) must not stop the others
        return f"{type(exc).__name__}: {exc}"


def plot(env_id: str, configs: list[Config], out: Path, schedule: Schedule) -> Path | None:
    """Mean +- std success rate over the complete seeds of each configuration, to ``<out>/<env>_success_rate.png``."""
    from matplotlib.figure import Figure

    figure = Figure(figsize=(7, 4.5))
    axes = figure.subplots()
    drawn = 0
    for config in configs:
        curves = []
        for csv_path in sorted(out.glob(f"{env_id}_{config.name}_seed*.csv")):
            seed = int(csv_path.stem.rsplit("_seed", 1)[1])
            if is_complete(Run(config, env_id, seed, out), schedule):
                data = read_csv(csv_path)
                keep = data["steps"] <= schedule.steps
                curves.append((data["steps"][keep], data["success_rate"][keep]))
        if not curves:
            continue
        steps = curves[0][0][: min(len(c[0]) for c in curves)]
        success = np.stack([c[1][: len(steps)] for c in curves])
        mean, std = success.mean(axis=0), success.std(axis=0)
        line = axes.plot(steps, mean, label=f"{config.name} ({len(curves)} seed{'s' * (len(curves) > 1)})")[0]
        low, high = np.clip(mean - std, 0, 1), np.clip(mean + std, 0, 1)
        axes.fill_between(steps, low, high, color=line.get_color(), alpha=0.2)
        drawn += 1
    if drawn == 0:
        return None
    axes.set_xlabel("env steps")
    axes.set_ylabel("success rate (evaluation goal)")
    axes.set_ylim(-0.02, 1.02)
    episodes = f"{schedule.eval_episodes} episode{'s' * (schedule.eval_episodes > 1)}"
    axes.set_title(f"{env_id}: mean ± std over seeds, {episodes} every {schedule.eval_freq} steps")
    axes.grid(alpha=0.3)
    axes.legend(loc="upper left")
    path = out / f"{env_id}_success_rate.png"
    figure.savefig(path, dpi=150, bbox_inches="tight")
    return path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--env", default="PointMazeU-v0", help="Task id (default: %(default)s).")
    parser.add_argument(
        "--configs",
        default=",".join(DEFAULT_CONFIGS),
        help="Comma-separated configurations: preset names of hyperparams/ or td3_her (default: %(default)s).",
    )
    parser.add_argument("--seeds", type=int, default=3, help="Seeds 0 .. N-1 per configuration (default: %(default)s).")
    parser.add_argument("--steps", type=int, default=100_000, help="Training steps per run (default: %(default)s).")
    parser.add_argument("--eval-freq", type=int, default=5000, help="Steps between evaluations (default: %(default)s).")
    parser.add_argument("--eval-episodes", type=int, default=10, help="Episodes per evaluation (default: %(default)s).")
    parser.add_argument("--out", type=Path, required=True, help="Folder of the CSVs, the plot and the zoo logs.")
    parser.add_argument("--threads", type=int, default=1, help="Torch threads per run (default: %(default)s).")
    parser.add_argument(
        "--jobs", type=int, default=None, help="Runs in parallel (default: usable cores // --threads, at least 1)."
    )
    parser.add_argument("--device", default="auto", help="Torch device of the runs (default: %(default)s).")
    parser.add_argument("--hyperparams", type=Path, default=None, help="Folder of the presets (default: shipped ones).")


def main(args: argparse.Namespace) -> int:
    if min(args.seeds, args.steps, args.eval_freq, args.eval_episodes, args.threads) < 1 or args.eval_freq > args.steps:
        raise SystemExit("--seeds, --steps, --eval-freq, --eval-episodes and --threads must be >= 1, and --eval-freq "
                         "at most --steps.")
    schedule = Schedule(args.steps, args.eval_freq, args.eval_episodes)
    args.out.mkdir(parents=True, exist_ok=True)
    failed: dict[str, str] = {}
    configs = []
    for name in args.configs.split(","):
        try:
            configs.append(find_config(name, args.hyperparams))
        except PresetNotFoundError as exc:
            failed[name] = str(exc)
            print(f"skipping {name}: {exc}", file=sys.stderr)
    runs = [Run(config, args.env, seed, args.out) for config in configs for seed in range(args.seeds)]
    todo = [run for run in runs if not is_complete(run, schedule)]
    for run in runs:
        if run not in todo:
            print(f"{run.name}: complete, skipped ({run.csv_path})")
    command = shlex.join(
        [
            "python", "-m", "sb3_hrl.benchmark", "learn", "--env", args.env, "--configs", args.configs,
            "--seeds", str(args.seeds), "--steps", str(args.steps), "--eval-freq", str(args.eval_freq),
            "--eval-episodes", str(args.eval_episodes), "--out", str(args.out), "--threads", str(args.threads),
        ]
    )  # fmt: skip
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    jobs = args.jobs or max(1, cores // args.threads)
    for run in todo:
        if run.log_dir.exists():
            print(f"{run.name}: logs without a complete CSV (interrupted, or fewer steps): restarting from scratch")
    if todo:
        print(f"training {len(todo)} run(s), {min(jobs, len(todo))} at a time: {', '.join(run.name for run in todo)}")
        with ThreadPoolExecutor(max_workers=jobs) as pool:
            errors = pool.map(lambda run: train_or_report(run, schedule, args.threads, args.device, command), todo)
            for run, error in zip(todo, errors):
                if error is None:
                    print(f"{run.name}: done ({run.csv_path})")
                else:
                    failed[run.name] = error
                    print(f"{run.name}: FAILED: {error}", file=sys.stderr)
    png = plot(args.env, configs, args.out, schedule)
    print(f"plot: {png}" if png else "plot: no complete run to draw yet")
    return 1 if failed else 0
