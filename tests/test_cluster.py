"""``learn --launcher ray`` on a real two-node Ray cluster on this machine (loopback only, one CPU per node)."""

from __future__ import annotations

import json
import os
import secrets
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from sb3_hrl.benchmark.__main__ import main
from sb3_hrl.benchmark.learn import CSV_COLUMNS, RECORD_NAME, evaluated_steps

ray = pytest.importorskip("ray", reason='the Ray launcher is an extra: pip install ".[ray]"')

ENV_ID = "PointMazeU-v0"
RAY = str(Path(sys.executable).with_name("ray"))
NODE = ["--node-ip-address", "127.0.0.1", "--num-cpus", "1", "--object-store-memory", "80000000", "--disable-usage-stats"]


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


@pytest.fixture
def cluster(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[str]:
    """A head and a worker node, each with one CPU; yields the head's address and stops both afterwards."""
    token = tmp_path / "ray_token"
    token.write_text(secrets.token_hex(32))  # Ray's token authentication, with a token of this test's own
    monkeypatch.setenv("RAY_AUTH_TOKEN_PATH", str(token))
    monkeypatch.setenv("RAY_USAGE_STATS_ENABLED", "0")
    address = f"127.0.0.1:{_free_port()}"
    try:
        subprocess.run([RAY, "start", "--head", "--port", address.split(":")[1], "--include-dashboard", "false", *NODE], check=True, capture_output=True)
        subprocess.run([RAY, "start", "--address", address, *NODE], check=True, capture_output=True)
        yield address
    finally:
        if ray.is_initialized():
            ray.shutdown()
        subprocess.run([RAY, "stop", "--force"], check=False, capture_output=True)


def _learn(out: Path, address: str, steps: int, eval_freq: int) -> list[str]:
    return [
        "learn", "--env", ENV_ID, "--configs", "hiro", "--seeds", "2", "--steps", str(steps), "--eval-freq", str(eval_freq),
        "--eval-episodes", "1", "--out", str(out), "--threads", "1", "--launcher", "ray", "--ray-address", address,
    ]  # fmt: skip


def _segments(out: Path, seed: int) -> list[dict]:
    return json.loads((out / "zoo_logs" / f"{ENV_ID}_hiro_seed{seed}" / RECORD_NAME).read_text())["segments"]


def _steps(out: Path, seed: int) -> list[int]:
    lines = (out / f"{ENV_ID}_hiro_seed{seed}.csv").read_text().splitlines()
    assert lines[0] == ",".join(CSV_COLUMNS)
    return [int(line.split(",")[0]) for line in lines[1:]]


def _raylet_of(node_id: str) -> int:
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            command = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if command and command[0].endswith(b"raylet") and f"--node_id={node_id}".encode() in command:
            return int(pid)
    raise AssertionError(f"no raylet of node {node_id}")


def test_runs_land_on_both_nodes_and_one_whose_node_dies_finishes_from_its_checkpoint(cluster: str, tmp_path: Path, capsys) -> None:
    """Two runs start on the two nodes; the worker node's raylet is killed (SIGKILL) once its run has checkpointed,
    and Ray's retry finishes that run on the head from the checkpoint, with a continuous CSV."""
    out = tmp_path / "results"
    result: dict[str, int] = {}
    learn = threading.Thread(target=lambda: result.setdefault("rc", main(_learn(out, cluster, steps=900, eval_freq=300))))
    learn.start()
    head = None
    deadline = time.time() + 600
    while learn.is_alive() and time.time() < deadline:
        if ray.is_initialized() and head is None:
            head = next(node["NodeID"] for node in ray.nodes() if node["Alive"] and node["Resources"].get("node:__internal_head__"))
        checkpoints = {}
        for seed in (0, 1):
            try:
                segment = _segments(out, seed)[-1]
            except (OSError, ValueError, IndexError):
                continue
            folder = out / "zoo_logs" / f"{ENV_ID}_hiro_seed{seed}" / "hier_td3" / segment["folder"]
            # resumable once its buffers and the evaluation at their step are both written, as usable_checkpoints asks
            ready = (folder / "rl_model_replay_buffer_300_steps.pkl").is_file() and 300 in evaluated_steps(folder)
            checkpoints[seed] = (segment.get("node"), ready)
        on_worker = [seed for seed, (node, ready) in checkpoints.items() if head and node and node != head and ready]
        if on_worker:
            victim = on_worker[0]
            os.kill(_raylet_of(checkpoints[victim][0]), signal.SIGKILL)
            break
        time.sleep(1)
    else:
        pytest.fail("no run reached its first checkpoint on the worker node")
    learn.join(900)
    assert result.get("rc") == 0
    first_nodes = {seed: _segments(out, seed)[0]["node"] for seed in (0, 1)}
    assert first_nodes[0] != first_nodes[1]  # one run per node: each task reserved the node's one CPU
    segments = _segments(out, victim)
    assert len(segments) >= 2 and segments[-1]["node"] == head and segments[-1]["start_step"] >= 300
    assert _steps(out, victim) == _steps(out, 1 - victim) == [300, 600, 900]  # continuous across the node's death
    printed = capsys.readouterr().out
    assert "finished on node" in printed and f"{ENV_ID}_hiro_seed{victim}: done" in printed
