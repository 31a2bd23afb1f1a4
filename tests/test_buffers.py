from pathlib import Path

import numpy as np
import pytest
import torch as th

from sb3_hrl.buffers import SegmentBuffer, SegmentRecorder, StepBuffer, TensorRing


def test_ring_wraps_and_overwrites_oldest() -> None:
    ring = TensorRing(3, {"x": ((), th.float32)}, th.device("cpu"))
    ring.add({"x": np.array([1.0, 2.0])})
    ring.add({"x": np.array([3.0, 4.0])})
    assert len(ring) == 3 and ring.full
    assert ring.data["x"].tolist() == [4.0, 2.0, 3.0]


def resident_mib() -> float:
    return int(Path("/proc/self/statm").read_text().split()[1]) * 4096 / 2**20


def test_ring_rewinds_to_an_earlier_length_and_back() -> None:
    ring = TensorRing(5, {"x": ((), th.float32)}, th.device("cpu"))
    ring.add({"x": th.arange(4.0)})
    ring.rewind(2)
    assert len(ring) == 2 and ring.latest_indices(5).tolist() == [1, 0]
    ring.rewind(4)
    assert ring.rows(ring.latest_indices(4))["x"].tolist() == [3.0, 2.0, 1.0, 0.0]
    ring.add({"x": th.arange(2.0)})
    with pytest.raises(ValueError, match=r"Cannot rewind a ring of 5 rows \(full: True\)"):
        ring.rewind(3)


@pytest.mark.skipif(not Path("/proc/self/statm").exists(), reason="reads the resident set from /proc")
def test_ring_memory_becomes_resident_only_as_rows_are_written() -> None:
    before = resident_mib()
    ring = TensorRing(1_000_000, {"x": ((50,), th.float32), "done": ((), th.bool), "n": ((), th.int64)}, th.device("cpu"))
    allocated = resident_mib()
    assert allocated - before < 20  # 209 MiB of fields, none of them touched yet
    ring.add({"x": np.ones((250_000, 50)), "done": np.ones(250_000, dtype=bool), "n": np.arange(250_000)})
    assert resident_mib() - allocated > 45  # the 250k rows written: 50 MiB of x
    assert {name: t.dtype for name, t in ring.data.items()} == {"x": th.float32, "done": th.bool, "n": th.int64}
    assert not ring.data["x"][250_000:].any() and not ring.data["done"][250_000:].any()


def test_step_buffer_samples_named_fields() -> None:
    buf = StepBuffer(10, obs_dim=3, goal_dim=2, action_dim=1, device=th.device("cpu"))
    buf.add(
        observation=np.ones((2, 3)),
        achieved_goal=np.zeros((2, 2)),
        subgoal=np.full((2, 2), 5.0),
        action=np.full((2, 1), 0.5),
        next_observation=np.ones((2, 3)),
        next_achieved_goal=np.ones((2, 2)),
        terminal=np.array([True, False]),
    )
    batch = buf.sample(7, th.Generator().manual_seed(0))
    assert batch.observation.shape == (7, 3) and batch.subgoal.shape == (7, 2)
    assert th.all(batch.subgoal == 5.0)
    assert set(batch.terminal.tolist()) <= {0.0, 1.0}


def _obs(n: int, value: float) -> dict[str, np.ndarray]:
    return {"observation": np.full((n, 1), value), "achieved_goal": np.full((n, 2), value), "desired_goal": np.full((n, 2), 9.0)}


def test_recorder_closes_full_and_truncated_segments_with_padding() -> None:
    c = 3
    rec = SegmentRecorder(n_envs=2, segment_len=c, obs_dim=1, goal_dim=2, action_dim=1)
    rec.start(np.array([0, 1]), _obs(2, 0.0), np.array([[1.0, 1.0], [2.0, 2.0]]))
    done = np.array([False, False])
    for t in range(1, 3):
        rec.step(np.full((2, 1), 0.1 * t), np.array([-1.0, -1.0]), _obs(2, float(t)))
        assert rec.finished(done).size == 0
    # env 1's episode ends after 2 steps; env 0 completes its third step.
    rec.step(np.full((2, 1), 0.3), np.array([-1.0, -1.0]), _obs(2, 3.0))
    assert rec.finished(done).tolist() == [0, 1]
    rows = rec.emit(np.array([0, 1]), np.array([False, True]), reward_scale=0.1)
    np.testing.assert_allclose(rows["observations"][0, :, 0], [0, 1, 2, 3])
    np.testing.assert_allclose(rows["actions"][0, :, 0], [0.1, 0.2, 0.3])
    np.testing.assert_allclose(rows["reward"], [-0.3, -0.3])
    np.testing.assert_array_equal(rows["terminal"], [0.0, 1.0])


def test_segment_of_an_episode_that_ended_early_is_masked() -> None:
    c = 4
    rec = SegmentRecorder(n_envs=1, segment_len=c, obs_dim=1, goal_dim=2, action_dim=1)
    rec.start(np.array([0]), _obs(1, 0.0), np.zeros((1, 2)))
    for t in (1, 2):
        rec.step(np.full((1, 1), float(t)), np.array([-1.0]), _obs(1, float(t)))
    assert rec.finished(np.array([True])).tolist() == [0]
    rows = rec.emit(np.array([0]), np.array([True]), reward_scale=1.0)
    np.testing.assert_allclose(rows["observations"][0, :, 0], [0, 1, 2, 2, 2])
    np.testing.assert_allclose(rows["actions"][0, :, 0], [1, 2, 2, 2])
    buf = SegmentBuffer(5, c, obs_dim=1, goal_dim=2, action_dim=1, device=th.device("cpu"))
    buf.add(**rows)
    batch = buf.sample(1, th.Generator().manual_seed(0))
    assert batch.length.item() == 2
    assert batch.next_observation.item() == 2.0 and batch.next_achieved_goal.tolist() == [[2.0, 2.0]]
    assert batch.valid_steps.tolist() == [[True, True, False, False]]
