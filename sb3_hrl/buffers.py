"""Two-buffer hierarchical replay: single low-level steps and c-step high-level segments.

Storage is torch tensors on the training device, sampled with an explicit generator, so a training step
never goes back to numpy. Both buffers are rings over named fields; batches come back as dataclasses whose
fields are read by name.

Episode ends: an end by time limit is a truncation, stored as non-terminal, so both levels bootstrap
through it (the reference code treats the 500-step cut as terminal; an unobserved time feature makes that
a non-Markov target). Only a true termination of the env is terminal.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
import torch as th


def zeros_on_demand(shape: tuple[int, ...], dtype: th.dtype, device: th.device) -> th.Tensor:
    """A zero tensor whose CPU memory becomes resident only as it is written, like SB3's numpy buffers.

    ``th.zeros`` fills its memory at once, so a 200k-row buffer would hold its full size from the first step;
    numpy's calloc-backed zeros leave the untouched pages to the kernel. On an accelerator ``th.zeros`` is used.
    """
    if device.type != "cpu":
        return th.zeros(shape, dtype=dtype, device=device)
    return th.from_numpy(np.zeros(shape, dtype=th.empty(0, dtype=dtype).numpy().dtype))


class TensorRing:
    """A ring buffer of named tensor fields with a common first (row) dimension.

    :param capacity: Number of rows kept; the oldest rows are overwritten.
    :param fields: Name -> (shape of one row, dtype).
    :param device: Device of the storage.
    """

    def __init__(self, capacity: int, fields: dict[str, tuple[tuple[int, ...], th.dtype]], device: th.device) -> None:
        if capacity < 1:
            raise ValueError(f"Buffer capacity must be >= 1, got {capacity}.")
        self.capacity, self.device = capacity, th.device(device)
        self.data = {name: zeros_on_demand((capacity, *shape), dtype, self.device) for name, (shape, dtype) in fields.items()}
        self.pos, self.full = 0, False

    def __len__(self) -> int:
        return self.capacity if self.full else self.pos

    def add(self, rows: dict[str, np.ndarray | th.Tensor]) -> None:
        """Append ``n`` rows; every field of the buffer must be given, with a leading dimension ``n``."""
        missing = self.data.keys() - rows.keys()
        if missing:
            raise KeyError(f"Missing buffer fields: {sorted(missing)}")
        n = len(next(iter(rows.values())))
        idx = (self.pos + th.arange(n, device=self.device)) % self.capacity
        for name, store in self.data.items():
            store[idx] = th.as_tensor(rows[name], device=self.device).to(store.dtype)
        self.full = self.full or self.pos + n >= self.capacity
        self.pos = (self.pos + n) % self.capacity

    def sample_indices(self, batch_size: int, generator: th.Generator) -> th.Tensor:
        """Uniform indices with replacement (like SB3 and the reference)."""
        if len(self) == 0:
            raise RuntimeError("Cannot sample from an empty buffer.")
        return th.randint(len(self), (batch_size,), generator=generator, device=generator.device).to(self.device)

    def latest_indices(self, n: int) -> th.Tensor:
        """Indices of the ``n`` most recently added rows (fewer if the ring holds fewer)."""
        n = min(n, len(self))
        return (self.pos - 1 - th.arange(n, device=self.device)) % self.capacity

    def rows(self, idx: th.Tensor) -> dict[str, th.Tensor]:
        return {name: store[idx] for name, store in self.data.items()}

    def rewind(self, n: int) -> None:
        """Hold only the first ``n`` rows ever added (their data stays, so rewinding forward restores the rest):
        the buffer as it was earlier in a run. Only for a ring that has not wrapped around."""
        if self.full or not 0 <= n <= self.capacity:
            raise ValueError(f"Cannot rewind a ring of {len(self)} rows (full: {self.full}) to {n} rows.")
        self.pos = n

    def to(self, device: th.device) -> None:
        self.device = th.device(device)
        self.data = {name: store.to(self.device) for name, store in self.data.items()}


@dataclass
class StepBatch:
    """Low-level transitions: the subgoal is the one held at time t (not the evolved one)."""

    observation: th.Tensor
    achieved_goal: th.Tensor
    subgoal: th.Tensor
    action: th.Tensor
    next_observation: th.Tensor
    next_achieved_goal: th.Tensor
    terminal: th.Tensor

    def chunks(self, n: int) -> list[StepBatch]:
        """Split into ``n`` equal consecutive minibatches (one sample draw serves several updates)."""
        parts = [getattr(self, field.name).chunk(n) for field in fields(self)]
        return [StepBatch(*chunk) for chunk in zip(*parts)]


@dataclass
class SegmentBatch:
    """High-level transitions: whole segments of up to c low-level steps.

    ``observations``/``achieved_goals`` hold c+1 entries and ``actions`` c; entries past ``length`` (an
    episode that ended mid-segment) repeat the last valid one and are masked by ``valid_steps``.
    """

    observations: th.Tensor
    achieved_goals: th.Tensor
    actions: th.Tensor
    desired_goal: th.Tensor
    subgoal: th.Tensor
    reward: th.Tensor
    terminal: th.Tensor
    length: th.Tensor

    @property
    def observation(self) -> th.Tensor:
        return self.observations[:, 0]

    @property
    def achieved_goal(self) -> th.Tensor:
        return self.achieved_goals[:, 0]

    def _at_end(self, seq: th.Tensor) -> th.Tensor:
        return seq[th.arange(seq.shape[0], device=seq.device), self.length]

    @property
    def next_observation(self) -> th.Tensor:
        return self._at_end(self.observations)

    @property
    def next_achieved_goal(self) -> th.Tensor:
        return self._at_end(self.achieved_goals)

    @property
    def valid_steps(self) -> th.Tensor:
        """Mask [batch, c]: which of the c low-level steps of each segment happened."""
        c = self.actions.shape[1]
        return th.arange(c, device=self.length.device)[None, :] < self.length[:, None]


class StepBuffer:
    """Low-level buffer of single env steps."""

    def __init__(self, capacity: int, obs_dim: int, goal_dim: int, action_dim: int, device: th.device) -> None:
        f32 = th.float32
        self.ring = TensorRing(
            capacity,
            {
                "observation": ((obs_dim,), f32),
                "achieved_goal": ((goal_dim,), f32),
                "subgoal": ((goal_dim,), f32),
                "action": ((action_dim,), f32),
                "next_observation": ((obs_dim,), f32),
                "next_achieved_goal": ((goal_dim,), f32),
                "terminal": ((), f32),
            },
            device,
        )

    def __len__(self) -> int:
        return len(self.ring)

    def add(self, **rows: np.ndarray) -> None:
        self.ring.add(rows)

    def batch(self, idx: th.Tensor) -> StepBatch:
        return StepBatch(**self.ring.rows(idx))

    def sample(self, batch_size: int, generator: th.Generator) -> StepBatch:
        return self.batch(self.ring.sample_indices(batch_size, generator))


class SegmentBuffer:
    """High-level buffer of c-step segments, with everything the off-policy correction needs."""

    def __init__(self, capacity: int, segment_len: int, obs_dim: int, goal_dim: int, action_dim: int, device: th.device) -> None:
        f32 = th.float32
        c = segment_len
        self.ring = TensorRing(
            capacity,
            {
                "observations": ((c + 1, obs_dim), f32),
                "achieved_goals": ((c + 1, goal_dim), f32),
                "actions": ((c, action_dim), f32),
                "desired_goal": ((goal_dim,), f32),
                "subgoal": ((goal_dim,), f32),
                "reward": ((), f32),
                "terminal": ((), f32),
                "length": ((), th.long),
            },
            device,
        )

    def __len__(self) -> int:
        return len(self.ring)

    def add(self, **rows: np.ndarray) -> None:
        self.ring.add(rows)

    def batch(self, idx: th.Tensor) -> SegmentBatch:
        return SegmentBatch(**self.ring.rows(idx))

    def sample(self, batch_size: int, generator: th.Generator) -> SegmentBatch:
        return self.batch(self.ring.sample_indices(batch_size, generator))


class HierarchicalReplayBuffer:
    """Both levels' buffers in one object, so SB3's ``save_replay_buffer``/``load_replay_buffer`` cover both."""

    def __init__(
        self,
        low_capacity: int,
        high_capacity: int,
        segment_len: int,
        obs_dim: int,
        goal_dim: int,
        action_dim: int,
        device: th.device,
    ) -> None:
        self.low = StepBuffer(low_capacity, obs_dim, goal_dim, action_dim, device)
        self.high = SegmentBuffer(high_capacity, segment_len, obs_dim, goal_dim, action_dim, device)
        self.segment_len = segment_len

    @property
    def layout(self) -> dict[str, int]:
        """What a model and its buffers must agree on: c and the sizes of the stored rows (the number of envs
        is not among them: rows are stored one per env step, whichever env they came from)."""
        low = self.low.ring.data
        return {
            "subgoal_freq": self.segment_len,
            "observation size": low["observation"].shape[1],
            "goal size": low["achieved_goal"].shape[1],
            "action size": low["action"].shape[1],
        }

    def mismatch(self, other: HierarchicalReplayBuffer) -> dict[str, tuple[int, int]]:
        """The entries of :attr:`layout` that differ, as (this buffer's, the other's)."""
        mine, theirs = self.layout, other.layout
        return {key: (mine[key], theirs[key]) for key in mine if mine[key] != theirs[key]}

    @property
    def device(self) -> th.device:
        return self.low.ring.device

    @device.setter
    def device(self, device: th.device) -> None:
        self.low.ring.to(device)
        self.high.ring.to(device)


class SegmentRecorder:
    """Per-env accumulator of the segment in progress; emits a finished segment row by row.

    It sees every env step (observation, achieved goal, the low-level action and the env reward) and
    closes a segment after c steps or at the end of an episode.

    :param n_envs: Number of parallel envs, each with its own segment clock.
    """

    def __init__(self, n_envs: int, segment_len: int, obs_dim: int, goal_dim: int, action_dim: int) -> None:
        c = segment_len
        self.segment_len = c
        self.observations = np.zeros((n_envs, c + 1, obs_dim), dtype=np.float32)
        self.achieved_goals = np.zeros((n_envs, c + 1, goal_dim), dtype=np.float32)
        self.actions = np.zeros((n_envs, c, action_dim), dtype=np.float32)
        self.desired_goal = np.zeros((n_envs, goal_dim), dtype=np.float32)
        self.subgoal = np.zeros((n_envs, goal_dim), dtype=np.float32)
        self.reward = np.zeros(n_envs, dtype=np.float32)
        self.length = np.zeros(n_envs, dtype=np.int64)

    def start(self, envs: np.ndarray, obs: dict[str, np.ndarray], subgoal: np.ndarray) -> None:
        """Open a new segment in the envs ``envs`` (indices) at the current observation."""
        self.observations[envs, 0] = obs["observation"][envs]
        self.achieved_goals[envs, 0] = obs["achieved_goal"][envs]
        self.desired_goal[envs] = obs["desired_goal"][envs]
        self.subgoal[envs] = subgoal[envs]
        self.reward[envs] = 0.0
        self.length[envs] = 0

    def step(self, action: np.ndarray, reward: np.ndarray, next_obs: dict[str, np.ndarray]) -> None:
        """Record one step of every env."""
        envs = np.arange(len(self.length))
        k = self.length
        self.actions[envs, k] = action
        self.observations[envs, k + 1] = next_obs["observation"]
        self.achieved_goals[envs, k + 1] = next_obs["achieved_goal"]
        self.reward += reward
        self.length += 1

    def finished(self, dones: np.ndarray) -> np.ndarray:
        """Indices of the envs whose segment closes now: c steps done, or the episode ended."""
        return np.flatnonzero((self.length >= self.segment_len) | dones)

    def emit(self, envs: np.ndarray, terminal: np.ndarray, reward_scale: float) -> dict[str, np.ndarray]:
        """Rows for the segment buffer; unused tail entries repeat the last valid one."""
        c = self.segment_len
        length = self.length[envs]
        steps = np.arange(c + 1)[None, :]
        obs_idx = np.minimum(steps, length[:, None])
        act_idx = np.minimum(steps[:, :c], np.maximum(length[:, None] - 1, 0))
        rows = envs[:, None]
        return {
            "observations": self.observations[rows, obs_idx],
            "achieved_goals": self.achieved_goals[rows, obs_idx],
            "actions": self.actions[rows, act_idx],
            "desired_goal": self.desired_goal[envs],
            "subgoal": self.subgoal[envs],
            "reward": self.reward[envs] * reward_scale,
            "terminal": terminal.astype(np.float32),
            "length": length,
        }
