"""Device placement: the algorithm never names a device itself, so ``device="cuda"`` moves all of it."""

import math
import re
from pathlib import Path

import numpy as np
import pytest
import torch as th

from goal_envs import PlaneGoalEnv
from sb3_hrl import HierarchicalTD3

PACKAGE = Path(__file__).resolve().parents[1] / "sb3_hrl"
HARD_CODED = re.compile(r"""device\s*=\s*["'](cpu|cuda)|\.cuda\(|\.to\(\s*["'](cpu|cuda)""")
# The one CPU object on purpose: the seeded generator (its draws are moved to the model's device), and reading a
# zip's data on the CPU before the model exists.
ALLOWED = {
    ("hier_td3/hier_td3.py", 'self._generator = th.Generator(device="cpu")'),
    ("hier_td3/hier_td3.py", 'data, params, _ = load_from_zip_file(path, device="cpu", custom_objects=custom_objects, load_data=True)'),
    ("adjacency.py", 'self, n: int, generator: th.Generator, device: th.device | str = "cpu"'),
}
TOOLS = ("benchmark/", "plot.py")  # command-line tools take --device and report on it


def test_no_tensor_is_placed_on_a_hard_coded_device() -> None:
    found = set()
    for path in PACKAGE.rglob("*.py"):
        name = path.relative_to(PACKAGE).as_posix()
        if name.startswith(TOOLS):
            continue
        for line in path.read_text().splitlines():
            if HARD_CODED.search(line):
                found.add((name, line.strip()))
    assert found <= ALLOWED, f"hard-coded devices: {sorted(found - ALLOWED)}"


def test_the_check_catches_a_hard_coded_device() -> None:
    assert HARD_CODED.search('x = th.zeros(3, device="cuda")') and HARD_CODED.search("x.cuda()")
    assert not HARD_CODED.search("x = th.zeros(3, device=self.device)")


@pytest.mark.skipif(not th.cuda.is_available(), reason="needs a CUDA GPU")
def test_every_feature_trains_on_cuda_and_keeps_its_state_there(tmp_path: Path) -> None:
    """ACLG+GCMR with every feature switched on early, on the GPU: networks, buffers, landmark graph and novelty
    queue all live there, the GCMR losses are finite, and a saved zip loads back onto the GPU."""
    model = HierarchicalTD3(
        "MultiInputPolicy", PlaneGoalEnv(), device="cuda", policy_kwargs=dict(net_arch=[16, 16]), batch_size=16,
        high_batch_size=8, subgoal_freq=4, learning_starts=50, seed=0, correction="model", soft_relabel_shift=1.0,
        gradient_penalty_coef=1.0, gradient_penalty_probes=2, rollout_planning_coef=1e-2, rollout_planning_freq=3,
        dynamics_start_step=150, dynamics_train_freq=100, gcmr_start_step=200,
        dynamics_kwargs=dict(hidden_size=16, max_epochs=3, batch_size=64), landmark_loss="aclg", adjacency_coef=1.0,
        adjacency_train_freq=200, adjacency_epochs=2, adjacency_pairs_per_epoch=256, landmark_start_step=150,
        landmark_refresh_freq=50, n_coverage_landmarks=8, n_novelty_landmarks=4, landmark_initial_samples=64,
    )  # fmt: skip
    model.learn(400, log_interval=10_000)
    logged = model.logger.name_to_value
    for key in ("gradient_penalty", "osrp_loss", "relabel_shift", "landmark_loss", "adjacency_loss"):
        assert math.isfinite(logged[f"train/{key}"]), key
    modules = (model.policy, model.dynamics, model.adjacency_network, model.rnd)
    tensors = {f"{type(m).__name__}.{n}": t for m in modules for n, t in (*m.named_parameters(), *m.named_buffers())}
    for level in ("low", "high"):
        tensors.update({f"{level}_buffer.{n}": t for n, t in getattr(model.replay_buffer, level).ring.data.items()})
    graph = model.landmark_graph
    tensors.update(landmarks=graph.landmark_ag, closure=graph.closure, novelty_queue=model.novelty_queue.observations)
    on_cpu = sorted(name for name, t in tensors.items() if t.device.type != "cuda")
    assert not on_cpu, f"left on the CPU: {on_cpu}"
    model.save(tmp_path / "model.zip")
    loaded = HierarchicalTD3.load(tmp_path / "model.zip", device="cuda")
    assert all(p.is_cuda for p in (*loaded.policy.parameters(), *loaded.dynamics.parameters()))
    action, _ = loaded.predict(PlaneGoalEnv().reset(seed=0)[0], deterministic=True)
    assert np.all(np.isfinite(action))
