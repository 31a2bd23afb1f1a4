"""``learn --launcher ray``: the learning benchmark's runs as Ray tasks, on whatever cluster ``ray.init`` joins.

Each (configuration, seed) is one task with ``--threads`` CPUs reserved. The task runs on its node exactly what
the local launcher runs (:func:`sb3_hrl.benchmark.learn.train_or_report`: the same zoo command, CSVs, resume and
skip logic), after planning its start from the run's logs there: a task retried by Ray after its node died
therefore resumes from the run's newest checkpoint, and calling the command again after a cluster loss adds
only what is missing. The output folder must be on storage every node sees (a shared file system); a task that
cannot write to it fails with a message that says so.

While it waits, the command prints every run's state (queued, running on a node, finished, failed) with its
latest evaluation.
"""

from __future__ import annotations

import os
import time
import uuid
import zipfile
from typing import Any

from sb3_hrl.benchmark.learn import Run, Schedule, evaluation_rows, plan, read_record, train_or_report

TASK_RETRIES = 3
"""Times Ray reruns a task whose node or worker died (each rerun resumes from the newest checkpoint)."""
PROGRESS_INTERVAL_S = 60.0
"""Seconds between progress reports while runs are in flight."""
INSTALL_HINT = 'The Ray launcher needs Ray: pip install "sb3-hrl[ray]" (or pip install ".[ray]" in a checkout).'


def import_ray() -> Any:
    """The ``ray`` module, or a SystemExit that says how to install it."""
    try:
        import ray
    except ImportError as error:
        raise SystemExit(f"--launcher ray: {INSTALL_HINT}") from error
    return ray


def check_writable(run: Run) -> None:
    """Raise a PermissionError naming the folder unless this node can write the run's results there."""
    probe = run.out / f".write_check_{uuid.uuid4().hex}"
    try:
        run.out.mkdir(parents=True, exist_ok=True)
        probe.write_text("ok")
        probe.unlink()
    except OSError as error:
        raise PermissionError(
            f"node {os.uname().nodename} cannot write to the output folder {run.out} ({error}): with --launcher ray "
            "the output folder must be on storage every node of the cluster sees, at the same path."
        ) from error


def train_on_node(run: Run, schedule: Schedule, threads: int, device: str, benchmark_command: str) -> dict[str, Any]:
    """The body of a run's Ray task: plan the run from its logs on this node, train it, report where it ran."""
    import ray

    node = ray.get_runtime_context().get_node_id()
    check_writable(run)
    resume, reason = plan(run, schedule)
    if reason is not None:
        print(f"{run.name}: {reason}", flush=True)
    error = train_or_report(run, schedule, threads, device, benchmark_command, resume, node=node)
    return {"node": node, "error": error}


def latest_evaluation(run: Run) -> str:
    """The run's newest evaluation in its newest zoo folder, e.g. ``step 15000: success 0.40``."""
    record = read_record(run)
    if not record or not record["segments"]:
        return "no evaluation yet"
    try:  # the zoo writes its files as it goes: none yet, or one cut short, is no evaluation yet
        rows = evaluation_rows(run.zoo_folder(record["segments"][-1]["folder"]))
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
        rows = []
    return f"step {int(rows[-1]['steps'])}: success {rows[-1]['success_rate']:.2f}" if rows else "no evaluation yet"


def run_state(run: Run, started: float) -> str:
    """``running on <node>`` once this call's task has opened a zoo folder for the run, else ``queued``."""
    record = read_record(run)
    segment = record["segments"][-1] if record and record["segments"] else None
    if segment is not None and segment.get("node") and segment.get("started_epoch", 0.0) >= started:
        return f"running on node {segment['node'][:8]}"
    return "queued"


def launch(
    runs: list[Run], schedule: Schedule, threads: int, device: str, benchmark_command: str, address: str | None
) -> dict[str, str | None]:
    """Run every run as a Ray task on the cluster at ``address`` (``"auto"``: the one this machine belongs to;
    None: a new local one) and wait for all of them; returns each run's error message, or None."""
    ray = import_ray()
    ray.init(address=address, logging_level="ERROR", log_to_driver=True)
    started = time.time()
    task = ray.remote(num_cpus=threads, max_retries=TASK_RETRIES)(train_on_node)
    pending = {task.remote(run, schedule, threads, device, benchmark_command): run for run in runs}
    results: dict[str, str | None] = {}
    states: dict[str, str] = {}
    while pending:
        ready, _ = ray.wait(list(pending), num_returns=1, timeout=PROGRESS_INTERVAL_S)
        for ref in ready:
            run = pending.pop(ref)
            try:
                outcome = ray.get(ref)
                results[run.name] = outcome["error"]
                states[run.name] = f"{'finished' if outcome['error'] is None else 'FAILED'} on node {outcome['node'][:8]}"
            except Exception as error:  # the task raised, or its retries ran out
                results[run.name] = f"{type(error).__name__}: {error}"
                states[run.name] = "FAILED"
        for run in pending.values():
            states[run.name] = run_state(run, started)
        report = [f"  {run.name}: {states[run.name]} ({latest_evaluation(run)})" for run in runs]
        print("\n".join([f"runs after {time.time() - started:.0f} s:", *report]), flush=True)
    ray.shutdown()
    return results
