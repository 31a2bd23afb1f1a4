"""``python -m sb3_hrl.benchmark learn``: success-rate curves of RL-Zoo3 training runs, one CSV per run and a
plot per task, by method.

Each (configuration, seed) is one ``python -m rl_zoo3.train`` process (``--algo hier_td3 -conf <preset>``, or
``--algo td3 -conf td3_her.yml`` for ``td3_her``) with the papers' evaluation (``--eval-freq 5000
--eval-episodes 10``; the zoo's evaluation env uses the task's evaluation goal). Its ``evaluations.npz``
(steps, rewards, successes) and its training ``monitor.csv`` (wall time) become ``<out>/<env>_<config>_seed<s>.csv``
with a ``.json`` beside it that records the exact commands.

A run whose CSV is complete is skipped, so the set accumulates over several calls. An interrupted run (its CSV
missing or short) is resumed where it can be:

- ``hier_td3`` configurations checkpoint at every evaluation (``--save-freq <eval-freq> --save-replay-buffer``:
  ``rl_model_<k>_steps.zip`` with both levels' buffers in ``rl_model_replay_buffer_<k>_steps.pkl``). The next
  call resumes from the newest complete checkpoint (model and buffers written, and its evaluation at step k
  recorded) with the zoo's ``-i``: sb3-hrl's zoo plugin continues the step counter, so warm-up and every start
  step keep their place, and the run trains up to ``--steps`` in total, into a new zoo folder. The CSV joins the
  evaluations of the run's zoo folders in order, each folder's rows up to the step the next one resumed from
  (the steps after a checkpoint are trained again, so their first evaluations are dropped). ``wall_time_s`` of a
  resumed row is the accumulated wall time at its checkpoint's evaluation plus the resumed process's own monitor
  clock: the time spent training the steps the curve shows, without the steps trained again, the pause or the
  process start-up. A run made with a smaller ``--steps`` is continued the same way. Older checkpoints are
  deleted as newer ones land (a PointMaze buffer is ~80 MB), so a run keeps its newest one. The resumed run is
  the same run statistically, not bit for bit: the zoo seeds the random generators again and the interrupted
  episodes start anew.
- ``td3_her`` (plain zoo ``TD3``, whose ``-i`` resets the step counter and with it warm-up and evaluation
  steps) is restarted from scratch, as is a run whose logs hold no complete checkpoint yet or were made under
  another evaluation protocol or preset file.

``--snapshot DIR`` trains nothing: it writes the results of runs in progress, as far as each one's newest usable
checkpoint, into ``DIR`` (see :func:`snapshot`), so a long run's curve so far can be kept while it trains. It
overwrites results of another run of the same command and seed only with ``--replace WHY`` (see
:func:`replaced_runs`).

The plot reads the CSVs (not ``rl_zoo3.plots``, whose scripts parse their own command line and draw one curve
per zoo folder): one colour per method, each seed and the mean over the seeds (see :func:`curves_figure`).
"""

from __future__ import annotations

import argparse
import csv
import ctypes
import hashlib
import inspect
import json
import math
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import time
import warnings
import zipfile
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np

from sb3_hrl.benchmark.configs import Config, PresetNotFoundError, find_config, read_block
from sb3_hrl.gcmr import HEALTH_COLUMNS
from sb3_hrl.methods import METHODS
from sb3_hrl.presets import PRESETS
from sb3_hrl.precision import bf16_capability, resolve_precisions
from zoo_plugin.patches import FLUSH_DENORMAL_ENV

DEFAULT_CONFIGS = ("hiro", "aclg", "aclg_gcmr", "td3_her")
CSV_COLUMNS = ("steps", "success_rate", "mean_reward", "std_reward", "wall_time_s")
# The zoo algorithm whose -i resumes (sb3-hrl's zoo plugin continues its step counter); TD3's restarts.
RESUMABLE_ALGO = "hier_td3"
PR_SET_PDEATHSIG = 1  # prctl(2): the signal a process gets when its parent thread dies
# Where a run's zoo folders and the checkpoint each was resumed from are recorded, in its log folder.
RECORD_NAME = "segments.json"
# How often the checkpoints that a newer one replaces are deleted while a zoo run trains.
PRUNE_INTERVAL_S = 15.0
_CHECKPOINT = re.compile(r"^rl_model_(?:replay_buffer_)?(?P<step>\d+)_steps\.(?:zip|pkl)$")


class SnapshotError(RuntimeError):
    """A run's logs hold nothing to snapshot; the message says why and what to check."""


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
    def dynamics_csv_path(self) -> Path:
        """The model health per dynamics training round, for configurations with a dynamics model."""
        return self.out / f"{self.name}_dynamics.csv"

    @property
    def meta_path(self) -> Path:
        return self.out / f"{self.name}.json"

    @property
    def log_dir(self) -> Path:
        return self.out / "zoo_logs" / self.name

    @property
    def record_path(self) -> Path:
        return self.log_dir / RECORD_NAME

    @property
    def resumable(self) -> bool:
        return self.config.algo == RESUMABLE_ALGO

    def zoo_folder(self, name: str) -> Path:
        """A zoo run folder (``<env>_<n>``) of this run."""
        return self.log_dir / self.config.algo / name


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


@dataclass(frozen=True)
class Checkpoint:
    """A ``--save-freq`` checkpoint of a zoo folder: the model at ``step`` and the buffers saved with it."""

    folder: Path
    step: int

    @property
    def model(self) -> Path:
        return self.folder / f"rl_model_{self.step}_steps.zip"

    @property
    def buffer(self) -> Path:
        return self.folder / f"rl_model_replay_buffer_{self.step}_steps.pkl"


def zoo_command(
    run: Run, schedule: Schedule, threads: int, device: str, resume_from: Path | None = None
) -> list[str]:
    """The ``rl_zoo3.train`` command line of a run; hier_td3 checkpoints at every evaluation, ``resume_from``
    (a checkpoint zip) continues from there."""
    command = [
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
    if run.resumable:
        command += ["--save-freq", str(schedule.eval_freq), "--save-replay-buffer"]
    if resume_from is not None:
        command += ["-i", str(resume_from.resolve())]
    return command


def read_csv(path: Path) -> dict[str, np.ndarray]:
    """A run's CSV as one array per column."""
    with open(path, newline="") as file:
        rows = list(csv.DictReader(file))
    return {column: np.array([float(row[column]) for row in rows]) for column in CSV_COLUMNS}


def first_success(curve: dict[str, np.ndarray]) -> float | None:
    """The step of a curve's (see :func:`read_csv`) first evaluation with any success, ``None`` if there is none."""
    hits = curve["steps"][curve["success_rate"] > 0]
    return float(hits[0]) if len(hits) else None


def finished_curve(run: Run, schedule: Schedule) -> dict[str, np.ndarray] | None:
    """The run's CSV (see :func:`read_csv`), ``None`` where it has no rows under the schedule's evaluation protocol.

    A CSV is written only when a call's training is done, so it holds a run finished for that call's ``--steps``.
    """
    if not (run.csv_path.is_file() and run.meta_path.is_file()):
        return None
    meta = json.loads(run.meta_path.read_text())
    if (meta["eval_freq"], meta["eval_episodes"]) != (schedule.eval_freq, schedule.eval_episodes):
        return None
    curve = read_csv(run.csv_path)
    return curve if len(curve["steps"]) > 0 else None


def is_complete(run: Run, schedule: Schedule) -> bool:
    """Whether the run's CSV reaches the final evaluation under the same evaluation protocol."""
    curve = finished_curve(run, schedule)
    return curve is not None and curve["steps"][-1] >= schedule.last_eval


def _monitor_episodes(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Lengths and clock (``l``, ``t``) of the episodes of a ``monitor.csv``; a row cut short by a kill is left out."""
    lengths, clock = [], []
    with open(path, newline="") as file:
        next(file)  # the monitor's JSON header line
        for row in csv.DictReader(file):
            try:
                length, time_s = int(row["l"]), float(row["t"])
            except (TypeError, ValueError, KeyError):
                continue
            lengths.append(length)
            clock.append(time_s)
    return np.array(lengths, dtype=np.int64), np.array(clock, dtype=float)


def evaluation_rows(save_path: Path, start_step: int = 0) -> list[dict[str, float]]:
    """CSV rows from a zoo run folder: ``evaluations.npz`` (rewards, successes) and ``0.monitor.csv``.

    Wall time is the monitor's clock (seconds since the training env was created, evaluations included) at
    the last training episode that ended by each evaluation step. ``start_step`` is the step the folder's run
    resumed from: its episodes count from there.
    """
    evaluations = np.load(save_path / "evaluations.npz")
    if "successes" not in evaluations:
        raise ValueError(f"{save_path}/evaluations.npz has no successes: the env does not report info['is_success'].")
    lengths, clock = _monitor_episodes(save_path / "0.monitor.csv")
    ends = start_step + np.cumsum(lengths)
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


def dynamics_history(folder: Path, env_id: str) -> list[dict[str, float]]:
    """The model-health record (one row per dynamics training round, ``sb3_hrl.gcmr.HEALTH_COLUMNS``) of the model
    that a zoo folder ended with: its final zip, else its newest readable checkpoint; empty for a model without one."""
    checkpoints = sorted(folder.glob("rl_model_*_steps.zip"), key=lambda path: int(_CHECKPOINT.match(path.name)["step"]))
    for path in [folder / f"{env_id}.zip", *reversed(checkpoints)]:
        try:
            with zipfile.ZipFile(path) as archive:
                return list(json.loads(archive.read("data")).get("dynamics_history", []))
        except (OSError, zipfile.BadZipFile, KeyError, json.JSONDecodeError):
            continue  # missing, or not a model zip
    return []


def write_atomically(path: Path, text: str) -> None:
    """Write through a temporary file renamed into place, so a reader never sees half a file."""
    partial = path.with_name(f".{path.name}.partial")
    partial.write_text(text)
    os.replace(partial, path)


def portable_path(word: str, out: Path) -> str:
    """A path of a recorded command as it reads on any machine: under the output folder relative to it, a preset
    file as ``hyperparams/<name>.yml`` (the repository's folder, which installs as ``zoo_plugin/hyperparams``), a
    file of the package relative to its install root, a Python interpreter as ``python``; other words unchanged."""
    path = Path(word)
    if not path.is_absolute():
        return word
    if path.name.startswith("python") and path.parent.name == "bin":
        return "python"
    if path.is_relative_to(out.resolve()):
        return str(path.relative_to(out.resolve()))
    if path.suffix == ".yml" and path.parent.name == "hyperparams":
        return f"hyperparams/{path.name}"
    root = Path(__file__).resolve().parents[2]  # the checkout or site-packages that holds sb3_hrl
    return str(path.relative_to(root)) if path.is_relative_to(root) else word


def portable_command(command: str, out: Path) -> str:
    """``command`` (a shell line) with each word through :func:`portable_path`."""
    return shlex.join(portable_path(word, out) for word in shlex.split(command))


PRECISION_KEYS = ("precisions", "bf16")
"""What each segment records of its machine's precision (see :func:`precisions_here`)."""


def precisions_here(run: Run, device: str) -> dict[str, Any]:
    """The precisions a hier_td3 run's preset resolves to on this machine and the device's bf16 capability: the
    zoo process that trains the segment runs here, with the same torch."""
    if run.config.algo != "hier_td3":
        return {}
    from stable_baselines3.common.utils import get_device

    from sb3_hrl import HierarchicalTD3

    defaults = inspect.signature(HierarchicalTD3.__init__).parameters
    block = read_block(run.config.path, run.env_id)
    settings = {name: block.get(name, defaults[name].default) for name in ("gcmr_precision", "landmark_precision")}
    torch_device = get_device(device)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the zoo process warns about an emulated bf16 itself
        precisions = resolve_precisions(settings, torch_device)
    return {"precisions": precisions, "bf16": bf16_capability(torch_device)}


def protocol(run: Run, schedule: Schedule) -> dict[str, Any]:
    """What a run's checkpoints must share with this call to be resumed: task, seed, preset, evaluation."""
    return {
        "env": run.env_id,
        "config": run.config.name,
        "algo": run.config.algo,
        "seed": run.seed,
        "eval_freq": schedule.eval_freq,
        "eval_episodes": schedule.eval_episodes,
        "config_sha256": hashlib.sha256(run.config.path.read_bytes()).hexdigest(),
    }


def read_record(run: Run) -> dict[str, Any] | None:
    """The run's record of its zoo folders (``segments.json``), or None where there is none (or it is unreadable)."""
    try:
        record = json.loads(run.record_path.read_text())
    except (OSError, ValueError):
        return None
    return record if isinstance(record, dict) and isinstance(record.get("segments"), list) else None


def zoo_folder_ids(run: Run) -> list[int]:
    """The numbers ``n`` of the run's zoo folders ``<env>_<n>``, as the zoo's ``get_latest_run_id`` reads them."""
    ids = []
    for path in (run.log_dir / run.config.algo).glob(f"{run.env_id}_*"):
        suffix = path.name[len(run.env_id) + 1 :]
        if suffix.isdigit():
            ids.append(int(suffix))
    return sorted(ids)


def evaluated_steps(folder: Path) -> set[int]:
    """The evaluation steps recorded in a zoo folder; none where ``evaluations.npz`` is missing or cut short."""
    try:
        with np.load(folder / "evaluations.npz") as evaluations:
            return {int(step) for step in evaluations["timesteps"]}
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
        return set()


def usable_checkpoints(run: Run, record: dict[str, Any]) -> list[Checkpoint]:
    """The checkpoints a run can resume from, oldest first: in a recorded zoo folder, model and buffers both written
    (each is renamed into place when complete), and the evaluation at their step recorded (the zoo checkpoints
    before it evaluates, so a kill in between leaves a checkpoint whose evaluation row is missing)."""
    usable = []
    for index, segment in enumerate(record["segments"]):
        folder = run.zoo_folder(segment["folder"])
        steps = evaluated_steps(folder)
        for model in folder.glob("rl_model_*_steps.zip"):
            match = _CHECKPOINT.match(model.name)
            if match is None or "replay_buffer" in model.name:
                continue
            checkpoint = Checkpoint(folder, int(match["step"]))
            if checkpoint.buffer.is_file() and checkpoint.step in steps:
                usable.append((checkpoint.step, index, checkpoint))
    return [checkpoint for _, _, checkpoint in sorted(usable, key=lambda item: item[:2])]


def prune_checkpoints(run: Run, record: dict[str, Any]) -> None:
    """Delete the checkpoints older than the newest usable one (each carries a full copy of the buffers); newer,
    still incomplete ones are kept."""
    usable = usable_checkpoints(run, record)
    if not usable:
        return
    newest = usable[-1].step
    for segment in record["segments"]:
        for path in run.zoo_folder(segment["folder"]).glob("rl_model_*_steps.*"):
            match = _CHECKPOINT.match(path.name)
            if match is not None and int(match["step"]) < newest:
                path.unlink(missing_ok=True)


def plan(run: Run, schedule: Schedule) -> tuple[Checkpoint | None, str | None]:
    """How an incomplete run goes on: the checkpoint to resume from (None: from scratch) and why, for the user
    (None: no logs, nothing to say)."""
    if not run.log_dir.exists():
        return None, None
    if not run.resumable:
        why = f"the zoo's -i would restart {run.config.algo}'s step counter"
        return None, f"logs without a complete CSV: restarting from scratch ({why})"
    record = read_record(run)
    if record is None:
        return None, f"logs without {RECORD_NAME} (made by an older version?): restarting from scratch"
    if record.get("protocol") != protocol(run, schedule):
        return None, "logs of another evaluation protocol or preset file: restarting from scratch"
    usable = usable_checkpoints(run, record)
    if not usable:
        return None, "logs without a complete checkpoint and its evaluation: restarting from scratch"
    checkpoint = usable[-1]
    where = checkpoint.model.relative_to(run.log_dir)
    if checkpoint.step >= schedule.last_eval:
        return checkpoint, f"its zoo logs reach step {checkpoint.step}: writing the CSV from them ({where})"
    return checkpoint, f"incomplete: resuming from step {checkpoint.step} ({where})"


def chain_rows(run: Run, record: dict[str, Any], last: str) -> tuple[list[dict[str, float]], list[dict[str, Any]]]:
    """The CSV rows of the run that ends in zoo folder ``last``, and its segments (the folders it went through,
    first to last).

    Each folder contributes the evaluations after the step it resumed from, up to the step the next one resumed
    from; wall times accumulate (see the module docstring).
    """
    segments = {segment["folder"]: segment for segment in record["segments"]}
    chain = []
    name: str | None = last
    while name is not None:
        if name not in segments or any(segment["folder"] == name for segment in chain):
            raise ValueError(f"zoo folder {name} of {run.log_dir} is not (or circularly) in {RECORD_NAME}")
        chain.append(segments[name])
        resumed_from = segments[name]["resumed_from"]
        name = None if resumed_from is None else Path(resumed_from).parent.name
    chain.reverse()
    rows: list[dict[str, float]] = []
    offset = 0.0
    for index, segment in enumerate(chain):
        start = segment["start_step"]
        end = chain[index + 1]["start_step"] if index + 1 < len(chain) else math.inf
        for row in evaluation_rows(run.zoo_folder(segment["folder"]), start_step=start):
            if start < row["steps"] <= end:
                rows.append({**row, "wall_time_s": offset + row["wall_time_s"]})
        if rows and math.isfinite(rows[-1]["wall_time_s"]):
            offset = rows[-1]["wall_time_s"]  # the wall time at the checkpoint the next folder resumed from
    steps = [row["steps"] for row in rows]
    if any(later <= earlier for earlier, later in zip(steps, steps[1:])):
        raise ValueError(f"the evaluation steps of {run.log_dir} do not increase: {steps}")
    return rows, chain


_LIBC = ctypes.CDLL(None, use_errno=True) if sys.platform.startswith("linux") else None  # loaded before any fork


def die_with_parent(parent: int | None = None) -> None:
    """In a child process (Linux): be killed when the thread that started it dies, so a killed launcher or Ray worker
    leaves no zoo process writing into the run's logs. ``parent``: the pid that started it, for a child that gets
    here only after its start-up, when that parent may already be gone (then it exits at once). Elsewhere nothing."""
    if _LIBC is None:
        return
    _LIBC.prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    if parent is not None and os.getppid() != parent:
        os._exit(1)


def _run_zoo(run: Run, record: dict[str, Any], command: list[str], log: Path, threads: int) -> int:
    """Run the zoo, appending its output to ``log``; while it trains, delete the checkpoints it has replaced."""
    with open(log, "a") as output:
        output.write(f"$ {shlex.join(command)}\n")
        output.flush()
        # Started in the log folder, so a source checkout in the caller's directory cannot shadow the installed
        # package the zoo's start-up hook registers.
        process = subprocess.Popen(
            command, cwd=run.log_dir, stdout=output, stderr=subprocess.STDOUT,
            env={**os.environ, "OMP_NUM_THREADS": str(threads)}, preexec_fn=die_with_parent,
        )  # fmt: skip
        try:
            while True:
                try:
                    return process.wait(timeout=PRUNE_INTERVAL_S)
                except subprocess.TimeoutExpired:
                    if run.resumable:
                        try:
                            prune_checkpoints(run, record)
                        except OSError as exc:  # pruning saves disk; it must not stop the training
                            print(f"{run.name}: could not delete old checkpoints: {exc}", file=sys.stderr)
        finally:
            if process.poll() is None:  # this thread was stopped: do not leave the zoo training unattended
                process.kill()
                process.wait()


def train(
    run: Run,
    schedule: Schedule,
    threads: int,
    device: str,
    benchmark_command: str,
    resume: Checkpoint | None = None,
    node: str | None = None,
) -> str | None:
    """Train one run with the zoo, from scratch or (``resume``) from a checkpoint of its logs, and write its CSV;
    returns an error message, or None. ``node`` (a Ray node id) is recorded with the segment it trains."""
    record = read_record(run) if resume is not None else None
    if record is None:
        resume = None
        shutil.rmtree(run.log_dir, ignore_errors=True)
        run.log_dir.mkdir(parents=True)
        record = {"protocol": protocol(run, schedule), "segments": []}
    log = run.log_dir / "train.log"
    if resume is not None and resume.step >= schedule.last_eval:
        last = resume.folder.name  # the zoo got there, the CSV did not: nothing left to train
    else:
        ids = zoo_folder_ids(run)
        for number in ids:  # the zoo processes of this run are gone: their half-written saves are garbage
            for partial in run.zoo_folder(f"{run.env_id}_{number}").glob(".*.partial"):
                partial.unlink(missing_ok=True)
        last = f"{run.env_id}_{(ids[-1] if ids else 0) + 1}"  # the folder the zoo will create (get_latest_run_id + 1)
        command = zoo_command(run, schedule, threads, device, None if resume is None else resume.model)
        record["segments"].append(
            {
                "folder": last,
                "resumed_from": None if resume is None else str(resume.model.relative_to(run.log_dir)),
                "start_step": 0 if resume is None else resume.step,
                "zoo_command": shlex.join(command),
                # The zoo inherits this environment; the flag changes the CPU's arithmetic (zoo_plugin.patches).
                "flush_denormal": os.environ.get(FLUSH_DENORMAL_ENV) == "1",
                **precisions_here(run, device),
                "started": datetime.now(timezone.utc).isoformat(timespec="seconds"),
                "started_epoch": time.time(),
                **({"node": node} if node is not None else {}),
            }
        )
        write_atomically(run.record_path, json.dumps(record, indent=2) + "\n")
        returncode = _run_zoo(run, record, command, log, threads)
        tail = "".join(log.read_text().splitlines(keepends=True)[-30:]) if log.is_file() else ""
        if returncode != 0:
            return f"rl_zoo3.train exited with {returncode} (log: {log}):\n{tail}"
        if not (run.zoo_folder(last) / "evaluations.npz").is_file():
            return f"no zoo run folder {run.zoo_folder(last)} with evaluations.npz (log: {log}):\n{tail}"
    rows, chain = chain_rows(run, record, last)
    if not rows or rows[-1]["steps"] < schedule.last_eval:
        return f"the run stopped before its evaluation at step {schedule.last_eval} (interrupted?); log: {log}"
    history = [row for row in dynamics_history(run.zoo_folder(last), run.env_id) if row["step"] <= schedule.steps]
    write_results(run, rows, run_meta(run, schedule, chain, benchmark_command, threads), history)
    if run.resumable:
        prune_checkpoints(run, record)
    return None


def run_meta(
    run: Run, schedule: Schedule, chain: list[dict[str, Any]], benchmark_command: str, threads: int
) -> dict[str, Any]:
    """The JSON beside a run's CSV: protocol, the zoo command of each segment in ``chain``, machine."""
    return {
        "env": run.env_id,
        "config": run.config.name,
        "seed": run.seed,
        "steps": schedule.steps,
        "eval_freq": schedule.eval_freq,
        "eval_episodes": schedule.eval_episodes,
        "config_file": portable_path(str(run.config.path.resolve()), run.out),
        # Paths relative to the output folder (or the repository, for presets), so they read on any machine.
        "zoo_command": portable_command(chain[0]["zoo_command"], run.out),
        "flush_denormal": chain[0].get("flush_denormal", False),  # segments recorded before the flag lack it
        # Recorded with each segment since "auto" precisions: what the machine that ran it resolved them to.
        **{key: chain[0][key] for key in PRECISION_KEYS if key in chain[0]},
        # Each resume: the step it continued from, the checkpoint (under zoo_logs/<run>/) and the zoo command.
        "resumed": [
            {
                "step": s["start_step"], "checkpoint": s["resumed_from"],
                "zoo_command": portable_command(s["zoo_command"], run.out),
                "flush_denormal": s.get("flush_denormal", False),
                **{key: s[key] for key in PRECISION_KEYS if key in s},
            }
            for s in chain[1:]
        ],
        "benchmark_command": portable_command(benchmark_command, run.out),
        "threads": threads,
        "started": chain[0]["started"],
        "finished": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "cpu_count": os.cpu_count(),
    }


def write_results(run: Run, rows: list[dict[str, float]], meta: dict[str, Any], history: list[dict[str, float]]) -> None:
    """A run's CSV, its JSON and (for a dynamics model) its model-health CSV, into ``run.out``."""

    def cell(row: dict[str, float], column: str) -> str:
        return str(row[column]) if column == "steps" else f"{row[column]:.6g}"

    lines = [",".join(CSV_COLUMNS)] + [",".join(cell(row, column) for column in CSV_COLUMNS) for row in rows]
    write_atomically(run.meta_path, json.dumps(meta, indent=2) + "\n")
    write_atomically(run.csv_path, "\n".join(lines) + "\n")
    if history:
        health = [",".join(HEALTH_COLUMNS)] + [",".join(f"{row[column]:.6g}" for column in HEALTH_COLUMNS) for row in history]
        write_atomically(run.dynamics_csv_path, "\n".join(health) + "\n")


def _thousands(step: int) -> str:
    return f"{step // 1000}k" if step % 1000 == 0 else str(step)


def replaced_runs(written: Run, started: str, why: str | None) -> list[str]:
    """The new JSON's ``replaces``: what the results already in ``written``'s place came from, oldest first.

    Results of the same run (same start) are simply brought up to date, keeping their ``replaces``. Results of
    another run of the same command and seed (one restarted after its logs were lost, say) are only overwritten
    with a reason, ``why``, and are then summarised in the list, so no committed run disappears silently.
    """
    if not written.meta_path.is_file():
        return []
    earlier = json.loads(written.meta_path.read_text())
    before = earlier.get("replaces", [])
    before = [before] if isinstance(before, str) else before  # hand-written entries were one string
    if earlier.get("started") == started:
        return before
    steps = _thousands(int(earlier.get("steps", 0)))
    if why is None:
        raise SnapshotError(f"{written.meta_path} holds another run of the same command and seed (started "
                            f"{earlier.get('started')}, to {steps}): give --replace WHY to overwrite it (the new "
                            "JSON's 'replaces' keeps its summary and WHY), or snapshot into another folder")  # fmt: skip
    first = first_success(read_csv(written.csv_path)) if written.csv_path.is_file() else None
    summary = (f"an earlier run of the same command and seed (started {str(earlier.get('started'))[:10]}, to {steps}, "
               f"first success {'none' if first is None else _thousands(int(first))}): {why}")  # fmt: skip
    return [*before, summary]


def snapshot(
    run: Run, into: Path, schedule: Schedule, benchmark_command: str, threads: int, replace: str | None = None
) -> str:
    """Write the results of a run in progress as far as its newest usable checkpoint into the folder ``into``,
    training nothing and changing nothing in the run's logs (it may be training meanwhile). The rows stop at the
    checkpoint because the next resume trains the steps after it again, so their evaluations would be replaced.
    The JSON's ``snapshot`` entry says so, unless the checkpoint is at the run's own ``-n`` (a finished run).
    Results of another run in ``into`` are overwritten only with ``replace`` (see :func:`replaced_runs`).
    Returns what was written, for the user; raises ``SnapshotError``."""
    if not run.resumable:
        raise SnapshotError(f"{run.name}: {run.config.algo} runs restart when interrupted, so they keep no checkpoint "
                            "to snapshot; wait for the CSV")  # fmt: skip
    record = read_record(run)
    if record is None:
        raise SnapshotError(f"{run.name}: no {RECORD_NAME} under {run.log_dir}: check --out, --env, --configs, --seeds "
                            "and --first-seed against the training call")  # fmt: skip
    if record.get("protocol") != protocol(run, schedule):
        raise SnapshotError(f"{run.name}: its logs were made with another evaluation protocol or preset file: give "
                            "the training call's --eval-freq and --eval-episodes")  # fmt: skip
    usable = usable_checkpoints(run, record)
    if not usable:
        raise SnapshotError(f"{run.name}: no checkpoint with its evaluation yet (one is saved every --eval-freq steps)")
    checkpoint = usable[-1]
    rows, chain = chain_rows(run, record, checkpoint.folder.name)
    rows = [row for row in rows if row["steps"] <= checkpoint.step]
    zoo_command = shlex.split(chain[-1]["zoo_command"])
    steps = zoo_command[zoo_command.index("-n") + 1] if "-n" in zoo_command[:-1] else None
    target = int(steps) if steps is not None and steps.isdigit() else None
    meta = run_meta(run, Schedule(checkpoint.step, schedule.eval_freq, schedule.eval_episodes), chain,
                    benchmark_command, threads)  # fmt: skip
    if target is None or checkpoint.step < target:  # at its target the run is done: these are its results
        goes_on = "goes on" if target is None else f"goes on to {_thousands(target)}"
        meta["snapshot"] = (f"the CSVs stop at the {_thousands(checkpoint.step)} checkpoint of a run that {goes_on} "
                            "('finished' is when they were written)")  # fmt: skip
    history = [row for row in dynamics_history(checkpoint.folder, run.env_id) if row["step"] <= checkpoint.step]
    written = Run(run.config, run.env_id, run.seed, into)
    replaced = replaced_runs(written, chain[0]["started"], replace)
    if replaced:
        meta["replaces"] = replaced
    write_results(written, rows, meta, history)
    return f"{run.name}: {len(rows)} evaluations to step {checkpoint.step} ({written.csv_path})"


def train_or_report(
    run: Run,
    schedule: Schedule,
    threads: int,
    device: str,
    benchmark_command: str,
    resume: Checkpoint | None = None,
    node: str | None = None,
) -> str | None:
    """:func:`train`, with an unexpected error turned into its message so the other runs go on."""
    try:
        return train(run, schedule, threads, device, benchmark_command, resume, node)
    except Exception as exc:  # one broken run (unreadable logs, a full disk) must not stop the others
        return f"{type(exc).__name__}: {exc}"


def result_csvs(env_id: str, out: Path) -> list[tuple[str, int]]:
    """(configuration name, seed) of every run's success CSV ``<env>_<config>_seed<s>.csv`` in ``out``."""
    pattern = re.compile(rf"{re.escape(env_id)}_(?P<config>.+)_seed(?P<seed>\d+)\.csv")
    matches = (pattern.fullmatch(path.name) for path in out.glob(f"{env_id}_*_seed*.csv"))
    return [(match["config"], int(match["seed"])) for match in matches if match]


def configs_with_results(env_id: str, out: Path, presets: Path | None) -> list[Config]:
    """The configurations that have a run's CSV for ``env_id`` in ``out`` (names of unknown presets are left out)."""
    names = sorted({name for name, _ in result_csvs(env_id, out)})
    found = []
    for name in names:
        try:
            found.append(find_config(name, presets))
        except PresetNotFoundError:
            continue
    return found


METHOD_NAMES = {**{name: method.label for name, method in METHODS.items()}, "td3_her": "TD3+HER", "td3": "TD3"}
"""How the plot and the results table name a method (a key of ``METHODS``) or a flat configuration."""
METHOD_COLOURS = {
    "HIRO": "tab:blue",
    "HRAC": "tab:purple",
    "HIGL": "tab:olive",
    "ACLG": "tab:orange",
    "GCMR": "tab:pink",
    "ACLG+GCMR": "tab:red",
    "ACLG+GCMR (fast)": "tab:green",
    "ACLG+GCMR (reference code)": "tab:brown",
    "TD3+HER": "tab:gray",
    "TD3": "black",
}
"""Each method's colour, the same in every plot."""
OTHER_COLOURS = ("tab:cyan", "darkslategray", "darkblue", "darkgoldenrod")
"""The colours of labels without one of their own (variants, unknown presets), in the order they are drawn."""
MODEL_FIXES = "2026-12-17"
"""The date of 0.2.0 (CHANGELOG.md), whose dynamics-model fixes change what a GCMR run computes: a run of a
method with a dynamics model whose JSON's ``started`` is before that day is not the method as it is now."""
PRE_FIX = "before the 0.2.0 model fixes"
OTHER_MODEL = "the dynamics model its JSON names"
METHOD_OFFSET = 0.015
"""The plot's vertical shift between neighbouring methods' curves, so that coinciding curves stay apart."""


def read_meta(path: Path) -> dict[str, Any]:
    """A run's JSON, ``{}`` where there is none."""
    return json.loads(path.read_text()) if path.is_file() else {}


def method_label(config: str, meta: dict[str, Any]) -> str:
    """The method a run of ``config`` (a preset name or a flat configuration) belongs to, with its JSON ``meta``.

    A preset is its method (``sb3_hrl.presets.PRESETS``), so precision variants are one method. A dynamics-model
    run that started before :data:`MODEL_FIXES`, or whose JSON names another ``dynamics_model``, trained another
    model than the method's and is labelled so.
    """
    method = PRESETS.get(config, config)
    name = METHOD_NAMES.get(method, config)
    if method in METHODS and "gcmr" in METHODS[method].groups:
        if "dynamics_model" in meta:
            return f"{name}, {OTHER_MODEL}"
        if meta.get("started", MODEL_FIXES) < MODEL_FIXES:
            return f"{name}, {PRE_FIX}"
    return name


def runs_by_method(env_id: str, out: Path) -> dict[str, list[tuple[str, int]]]:
    """(configuration, seed) of every run in ``out`` by :func:`method_label`, runs by seed; the methods in the
    order of ``METHOD_NAMES`` (each before its variants), then the other configurations."""
    runs: dict[str, list[tuple[str, int]]] = {}
    order: dict[str, tuple[int, str]] = {}
    names = list(METHOD_NAMES)
    for config, seed in sorted(result_csvs(env_id, out), key=lambda run: (run[1], run[0])):
        label = method_label(config, read_meta(out / f"{env_id}_{config}_seed{seed}.json"))
        method = PRESETS.get(config, config)
        order[label] = (names.index(method) if method in names else len(names), label)
        runs.setdefault(label, []).append((config, seed))
    return {label: runs[label] for label in sorted(runs, key=order.__getitem__)}


def mean_over_seeds(
    curves: list[tuple[np.ndarray, np.ndarray]],
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Steps, mean and std of the success rate over the seeds that have run to each step, and their number.

    :param curves: One ``(steps, success_rate)`` per seed, on one evaluation schedule, so that a shorter seed's
        steps are the start of the longest's.
    """
    steps = max((c[0] for c in curves), key=len)
    success = np.full((len(curves), len(steps)), np.nan)
    for row, (_, rate) in zip(success, curves):
        row[: len(rate)] = rate
    n_seeds = np.sum(~np.isnan(success), axis=0)
    return steps, np.nanmean(success, axis=0), np.nanstd(success, axis=0), n_seeds


@dataclass(frozen=True)
class Curve:
    """One run's success-rate curve, for the plot."""

    config: str
    seed: int
    steps: np.ndarray
    success_rate: np.ndarray


def method_curves(env_id: str, configs: list[Config], out: Path, schedule: Schedule) -> dict[str, list[Curve]]:
    """The finished runs of ``configs`` by method (see :func:`runs_by_method`), each cut at the schedule's steps,
    so that a run finished for a smaller ``--steps`` (a baseline stopped at 200k beside a method taken to 500k)
    is drawn to its own length rather than left out."""
    by_name = {config.name: config for config in configs}
    curves: dict[str, list[Curve]] = {}
    for label, runs in runs_by_method(env_id, out).items():
        for name, seed in runs:
            data = finished_curve(Run(by_name[name], env_id, seed, out), schedule) if name in by_name else None
            if data is not None:
                keep = data["steps"] <= schedule.steps
                curves.setdefault(label, []).append(Curve(name, seed, data["steps"][keep], data["success_rate"][keep]))
    return curves


def curves_figure(env_id: str, curves: dict[str, list[Curve]], schedule: Schedule) -> Any:
    """The success-rate figure of :func:`method_curves`: one colour per method, each seed a thin line and the mean
    over the seeds a thick one on top, solid as far as all seeds have run and dashed beyond, the mean of the seeds
    that have (see :func:`mean_over_seeds`).

    Each method's curves are shifted up or down by a multiple of :data:`METHOD_OFFSET`, the same for all its lines,
    so that methods with equal success (all at 0.0, or all at 1.0) are drawn side by side, not one over another;
    the axis reads 0-1 and the tables give the exact values.
    """
    from matplotlib.figure import Figure
    from matplotlib.ticker import FuncFormatter

    figure = Figure(figsize=(7, 4.5))
    axes = figure.subplots()
    others = iter(OTHER_COLOURS * len(curves))
    for index, (label, runs) in enumerate(curves.items()):
        shift = (index - (len(curves) - 1) / 2) * METHOD_OFFSET
        colour = METHOD_COLOURS[label] if label in METHOD_COLOURS else next(others)
        if len(runs) > 1:
            for run in runs:
                axes.plot(run.steps, run.success_rate + shift, color=colour, linewidth=0.8, alpha=0.45, zorder=2)
        steps, mean, _, n_seeds = mean_over_seeds([(run.steps, run.success_rate) for run in runs])
        every = int(np.sum(n_seeds == len(runs)))  # the curves share their first steps
        seeds = ", ".join(str(run.seed) for run in runs)
        dashed = "; dashed: fewer seeds" * (every < len(steps))
        text = f"{label} (seed{'s' * (len(runs) > 1)} {seeds}{dashed})"
        axes.plot(steps[:every], mean[:every] + shift, color=colour, linewidth=2, label=text, zorder=3)
        if every < len(steps):
            axes.plot(steps[every - 1 :], mean[every - 1 :] + shift, color=colour, linewidth=2, linestyle="--", zorder=3)
    limit = (len(curves) - 1) / 2 * METHOD_OFFSET
    axes.set_xlabel("env steps")
    axes.xaxis.set_major_formatter(FuncFormatter(lambda step, _: f"{step / 1000:g}k" if step else "0"))
    axes.set_ylabel("success rate")
    axes.set_ylim(-0.03 - limit, 1.03 + limit)
    axes.set_yticks(np.linspace(0, 1, 6))
    episodes = f"{schedule.eval_episodes} episode{'s' * (schedule.eval_episodes > 1)}"
    title = f"{env_id}: mean over seeds (thick), each seed (thin); {episodes} every {schedule.eval_freq} steps"
    if len(curves) > 1:
        title += f"\nmethods drawn {METHOD_OFFSET:g} apart so that equal curves stay visible"
    axes.set_title(title, fontsize=9)
    axes.grid(alpha=0.3)
    axes.legend(loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=2, fontsize=8, frameon=False)  # off the curves
    return figure


def plot(env_id: str, configs: list[Config], out: Path, schedule: Schedule) -> tuple[Path | None, list[str]]:
    """The success rate of the finished runs of ``configs`` by method (see :func:`curves_figure`), to
    ``<out>/<env>_success_rate.png``.

    :return: The PNG's path (``None`` when no configuration has a finished run) and the configurations drawn.
    """
    curves = method_curves(env_id, configs, out, schedule)
    if not curves:
        return None, []
    path = out / f"{env_id}_success_rate.png"
    curves_figure(env_id, curves, schedule).savefig(path, dpi=150, bbox_inches="tight")
    drawn = {run.config for runs in curves.values() for run in runs}
    return path, [config.name for config in configs if config.name in drawn]


def folder_schedule(env_id: str, out: Path, eval_freq: int, eval_episodes: int) -> Schedule:
    """The evaluation protocol to the end of the longest run in ``out``: a plot under it draws each run to its own
    end, where the schedule of one ``learn`` call would cut the folder's longer runs at that call's ``--steps``."""
    csvs = [out / f"{env_id}_{name}_seed{seed}.csv" for name, seed in result_csvs(env_id, out)]
    ends = [int(steps[-1]) for steps in (read_csv(path)["steps"] for path in csvs) if len(steps)]
    return Schedule(max(ends, default=eval_freq), eval_freq, eval_episodes)


def plot_folder(
    env_id: str, out: Path, eval_freq: int, eval_episodes: int, presets: Path | None = None
) -> tuple[Path | None, list[str]]:
    """:func:`plot` of every run in ``out`` under one evaluation protocol, each to its own end."""
    longest = folder_schedule(env_id, out, eval_freq, eval_episodes)
    return plot(env_id, configs_with_results(env_id, out, presets), out, longest)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--env", default="PointMazeU-v0", help="Task id (default: %(default)s).")
    parser.add_argument(
        "--configs",
        default=",".join(DEFAULT_CONFIGS),
        help="Comma-separated configurations: preset names of hyperparams/ (hier_td3, checkpointed at every "
        "evaluation and resumed when interrupted) or td3_her (plain zoo TD3, restarted when interrupted) "
        "(default: %(default)s).",
    )
    parser.add_argument("--seeds", type=int, default=3, help="Seeds per configuration (default: %(default)s).")
    parser.add_argument(
        "--first-seed",
        type=int,
        default=0,
        help="The seeds are S .. S+N-1 for --first-seed S and --seeds N: add seeds to a set without rerunning the "
        "first ones (default: %(default)s).",
    )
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
    parser.add_argument(
        "--launcher",
        choices=("local", "ray"),
        default="local",
        help="local: --jobs processes on this machine; ray: one Ray task per run with --threads CPUs, on the cluster "
        "of --ray-address (the output folder must be on storage every node sees) (default: %(default)s).",
    )
    parser.add_argument(
        "--ray-address",
        default=None,
        help="With --launcher ray: the cluster to join (auto: the one this machine is part of; host:port; default: "
        "start a local one).",
    )
    parser.add_argument(
        "--snapshot",
        type=Path,
        default=None,
        metavar="DIR",
        help="Train nothing: write the results of the runs in progress in --out, as far as each one's newest "
        "checkpoint, into DIR (CSV, JSON with a 'snapshot' entry, model-health CSV) and redraw DIR's plot. Give the "
        "training call's arguments; the runs may go on training meanwhile.",
    )
    parser.add_argument(
        "--replace",
        default=None,
        metavar="WHY",
        help="With --snapshot: overwrite the results in DIR of another run of the same command and seed (e.g. one "
        "whose logs were lost), keeping its summary and WHY in the new JSON's 'replaces' (default: refuse).",
    )


def report_runs(runs: list[Run], errors: list[str | None], failed: dict[str, str]) -> None:
    """Print each run's outcome; failures also go into ``failed``."""
    for run, error in zip(runs, errors):
        if error is None:
            print(f"{run.name}: done ({run.csv_path})")
        else:
            failed[run.name] = error
            print(f"{run.name}: FAILED: {error}", file=sys.stderr)


def write_snapshots(args: argparse.Namespace, runs: list[Run], schedule: Schedule, command: str) -> int:
    """``--snapshot``: each run's :func:`snapshot`, then the snapshot folder's plot with every CSV to its own end."""
    args.snapshot.mkdir(parents=True, exist_ok=True)
    status = 0
    for run in runs:
        try:
            print(snapshot(run, args.snapshot, schedule, command, args.threads, args.replace))
        except SnapshotError as exc:
            status = 1
            print(f"not written: {exc}", file=sys.stderr)
    png, drawn = plot_folder(args.env, args.snapshot, schedule.eval_freq, schedule.eval_episodes, args.hyperparams)
    print(f"plot: {png} ({', '.join(drawn)})" if png else "plot: no run to draw yet")
    return status


def main(args: argparse.Namespace) -> int:
    if min(args.seeds, args.steps, args.eval_freq, args.eval_episodes, args.threads) < 1 or args.eval_freq > args.steps:
        raise SystemExit("--seeds, --steps, --eval-freq, --eval-episodes and --threads must be >= 1, and --eval-freq "
                         "at most --steps.")
    if args.first_seed < 0:
        raise SystemExit(f"--first-seed must be >= 0, got {args.first_seed}.")
    if args.replace is not None and args.snapshot is None:
        raise SystemExit("--replace only applies to --snapshot: add --snapshot DIR, or drop --replace.")
    schedule = Schedule(args.steps, args.eval_freq, args.eval_episodes)
    if args.snapshot is None:
        args.out.mkdir(parents=True, exist_ok=True)
    failed: dict[str, str] = {}
    configs = []
    for name in args.configs.split(","):
        try:
            configs.append(find_config(name, args.hyperparams))
        except PresetNotFoundError as exc:
            failed[name] = str(exc)
            print(f"skipping {name}: {exc}", file=sys.stderr)
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    runs = [Run(config, args.env, seed, args.out) for config in configs for seed in seeds]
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
        + (["--first-seed", str(args.first_seed)] if args.first_seed else [])
        + (["--hyperparams", str(args.hyperparams)] if args.hyperparams is not None else [])
    )  # fmt: skip
    if args.snapshot is not None:
        return write_snapshots(args, runs, schedule, command) or (1 if failed else 0)
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    jobs = args.jobs or max(1, cores // args.threads)
    plans = {}
    for run in todo:
        plans[run], reason = plan(run, schedule)
        if reason is not None:
            print(f"{run.name}: {reason}")
    if todo and args.launcher == "ray":
        from sb3_hrl.benchmark import cluster

        print(f"training {len(todo)} run(s) as Ray tasks: {', '.join(run.name for run in todo)}")
        errors = cluster.launch(todo, schedule, args.threads, args.device, command, args.ray_address)
        report_runs(todo, [errors[run.name] for run in todo], failed)
    elif todo:
        print(f"training {len(todo)} run(s), {min(jobs, len(todo))} at a time: {', '.join(run.name for run in todo)}")
        with ThreadPoolExecutor(max_workers=jobs) as pool:
            errors = pool.map(
                lambda run: train_or_report(run, schedule, args.threads, args.device, command, plans[run]), todo
            )
            report_runs(todo, list(errors), failed)
    # The folder's set accumulates over calls, so the plot shows every configuration with results in it.
    earlier = [config for config in configs_with_results(args.env, args.out, args.hyperparams) if config not in configs]
    longest = folder_schedule(args.env, args.out, schedule.eval_freq, schedule.eval_episodes)
    png, drawn = plot(args.env, configs + earlier, args.out, longest)
    print(f"plot: {png} ({', '.join(drawn)})" if png else "plot: no complete run to draw yet")
    return 1 if failed else 0
