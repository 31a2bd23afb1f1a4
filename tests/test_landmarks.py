import itertools
import pickle
import time

import torch as th
from torch import nn

from sb3_hrl.benchmark.dispatch import DispatchCounter
from sb3_hrl.landmarks import (
    LandmarkGraph,
    NoveltyQueue,
    RandomNetworkDistillation,
    farthest_point_sampling,
    max_plus_closure,
    prune_edges,
    pseudo_landmark,
    select_coverage_landmarks,
)

CLIP = -38.0
GOAL_THRESHOLD = -10.0


def wall_value(obs: th.Tensor, ag: th.Tensor, target: th.Tensor) -> th.Tensor:
    """-distance in a plane, with a wall on x = 5, |y| < 4: a crossing segment costs 1000."""
    dx = target[:, 0] - ag[:, 0]
    crosses = (ag[:, 0] - 5.0) * (target[:, 0] - 5.0) < 0
    t = (5.0 - ag[:, 0]) / th.where(dx == 0, th.ones_like(dx), dx)
    blocked = crosses & ((ag[:, 1] + t * (target[:, 1] - ag[:, 1])).abs() < 4.0)
    return -th.linalg.vector_norm(target - ag, dim=-1) - 1000.0 * blocked


def test_fps_picks_the_corners_and_stops_on_duplicates() -> None:
    corners = th.tensor([[0.0, 0.0], [1.0, 1.0], [1.0, 0.0], [0.0, 1.0]])
    interior = th.rand(20, 2, generator=th.Generator().manual_seed(0)) * 0.6 + 0.2
    points = th.cat([corners[:1], interior[:10], corners[1:], interior[10:]])
    idx = farthest_point_sampling(points, 4)
    assert idx[0] == 0
    assert sorted(map(tuple, points[idx].tolist())) == sorted(map(tuple, corners.tolist()))

    a, b = [0.0, 0.0], [3.0, 4.0]
    duplicates = th.tensor([a, a, b, b, a, b])
    idx = farthest_point_sampling(duplicates, 5)
    assert idx.tolist() == [0, 2]
    obs = th.arange(6.0)[:, None]
    obs_k, ag_k = select_coverage_landmarks(obs, duplicates, 5)
    assert obs_k.flatten().tolist() == [0.0, 2.0] and th.equal(ag_k, duplicates[[0, 2]])


def test_select_goes_around_the_wall_through_the_known_landmark() -> None:
    # A -> goal and cur -> B cross the wall, so the only route is cur -> A -> B -> goal: A must be chosen
    # (a one-hop planner would find no surviving landmark -> goal edge from a reachable landmark).
    landmarks = th.tensor([[2.0, 6.0], [8.0, 6.0], [5.0, -30.0], [-20.0, 0.0]])
    graph = LandmarkGraph()
    graph.build(landmarks, landmarks, wall_value, CLIP)
    assert graph.n_landmarks == 4 and th.equal(graph.landmarks, landmarks)
    cur = th.tensor([[0.0, 0.0], [8.0, -1.0], [0.0, -200.0]])
    goal = th.tensor([[10.0, 0.0], [10.0, 0.0], [10.0, 0.0]])
    chosen, stats = graph.select(cur, cur, goal, wall_value, CLIP, GOAL_THRESHOLD)
    assert th.equal(chosen[0], landmarks[0])  # through A, not its neighbour B nor the far D
    assert th.equal(chosen[1], goal[1])  # goal within the threshold
    assert th.equal(chosen[2], goal[2])  # every current -> landmark edge pruned
    assert th.isclose(stats.goal_fraction, th.tensor(2 / 3))
    via_a = 2 * 40**0.5 + 6.0
    expected = (-via_a - 5**0.5 - (200**2 + 10**2) ** 0.5) / 3
    assert abs(stats.path_value.item() - expected) < 1e-3


def test_closure_matches_brute_force_paths() -> None:
    gen = th.Generator().manual_seed(1)
    n = 5
    values = -10 * th.rand(n, n, generator=gen)
    values[th.rand(n, n, generator=gen) < 0.4] = -th.inf
    closure = max_plus_closure(values)
    for i, j in itertools.product(range(n), range(n)):
        best = 0.0 if i == j else -float("inf")
        others = [m for m in range(n) if m not in (i, j)]
        for length in range(len(others) + 1):
            for middle in itertools.permutations(others, length):
                path = (i, *middle, j)
                best = max(best, sum(values[a, b].item() for a, b in zip(path[:-1], path[1:])))
        assert abs(closure[i, j].item() - best) < 1e-5 or closure[i, j].item() == best == -float("inf")


def test_pruning_keeps_each_nodes_best_incoming_edge() -> None:
    values = th.tensor(
        [
            [-th.inf, -50.0, -60.0],
            [-45.0, -th.inf, -10.0],
            [-40.0, -70.0, -th.inf],
        ]
    )
    pruned = prune_edges(values, CLIP)
    # Column 0: all below clip, best (-40) kept; column 1: only -50 (its best); column 2: -10 >= clip.
    keep = th.tensor([[False, True, False], [False, False, True], [True, False, False]])
    assert th.equal(th.isfinite(pruned), keep)
    assert th.equal(pruned[keep], values[keep])
    assert th.equal(th.isfinite(prune_edges(values, CLIP, keep_best=False)), values >= CLIP)

    # Through build: self-edges (value 0) must not count as a landmark's best incoming edge.
    table = values.nan_to_num(neginf=0.0)
    eye = th.eye(3)
    graph = LandmarkGraph()
    graph.build(eye, eye, lambda o, a, t: table[a.argmax(-1), t.argmax(-1)], CLIP)
    assert th.equal(th.isfinite(graph.edges), keep)
    assert th.equal(graph.closure.diagonal(), th.zeros(3))


def test_novelty_queue_top_k_drops_revisited_and_dedupes() -> None:
    queue = NoveltyQueue(capacity=3, obs_dim=2, goal_dim=2, close_threshold=0.2)
    assert len(queue) == 0
    points = th.tensor([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0], [4.0, 0.0]])
    queue.update(points, points, th.tensor([1.0, 5.0, 3.0, 4.0, 2.0]))
    assert queue.achieved_goals[:, 0].tolist() == [1.0, 3.0, 2.0]

    episode = th.tensor([[3.1, 0.0], [10.0, 0.0], [10.0, 0.0]])
    queue.update(episode, episode, th.tensor([0.5, 9.0, 9.0]))
    # (3, 0) dropped as revisited (0.1 from (3.1, 0)); the duplicated (10, 0) kept once.
    assert queue.achieved_goals[:, 0].tolist() == [10.0, 1.0, 2.0]
    assert th.equal(queue.observations, queue.achieved_goals)
    assert len(queue) == 3

    restored = pickle.loads(pickle.dumps(queue))
    restored.to(th.device("cpu"))
    assert th.equal(restored.observations, queue.observations) and len(restored) == 3


def test_rnd_novelty_falls_on_trained_states_only() -> None:
    th.manual_seed(0)
    rnd = RandomNetworkDistillation(obs_dim=4)
    seen = 0.1 * th.randn(512, 4)
    unseen = 3.0 + th.randn(256, 4)
    before = rnd.novelty(seen).mean()
    for _ in range(100):
        loss = rnd.train_step(seen[th.randint(512, (128,))])
    after = rnd.novelty(seen).mean()
    assert isinstance(loss, float)
    assert after < 0.2 * before
    assert rnd.novelty(unseen).mean() > 5 * after
    assert not any(p.requires_grad for p in rnd.target.parameters())


def test_pseudo_landmark_is_shift_away_towards_the_landmark() -> None:
    gen = th.Generator().manual_seed(2)
    ag, landmark = 5 * th.randn(16, 2, generator=gen), 5 * th.randn(16, 2, generator=gen)
    landmark[3] = ag[3]
    out = pseudo_landmark(ag, landmark, 2.0)
    moved = th.cat([th.arange(3), th.arange(4, 16)])
    step, direction = out[moved] - ag[moved], landmark[moved] - ag[moved]
    assert th.allclose(th.linalg.vector_norm(step, dim=-1), th.full((15,), 2.0))
    assert th.allclose(nn.functional.cosine_similarity(step, direction), th.ones(15))
    assert th.equal(out[3], ag[3])


class _LowLevel(nn.Module):
    """TD3-sized low level: actor and twin critics with two 300-unit hidden layers."""

    def __init__(self, obs_dim: int, goal_dim: int, action_dim: int) -> None:
        super().__init__()

        def mlp(n_in: int, n_out: int) -> nn.Sequential:
            return nn.Sequential(nn.Linear(n_in, 300), nn.ReLU(), nn.Linear(300, 300), nn.ReLU(), nn.Linear(300, n_out))

        self.actor = nn.Sequential(mlp(obs_dim + goal_dim, action_dim), nn.Tanh())
        self.q1, self.q2 = mlp(obs_dim + goal_dim + action_dim, 1), mlp(obs_dim + goal_dim + action_dim, 1)

    def forward(self, obs: th.Tensor, ag: th.Tensor, target: th.Tensor) -> th.Tensor:
        x = th.cat([obs, target - ag], dim=-1)
        xa = th.cat([x, self.actor(x)], dim=-1)
        return th.minimum(self.q1(xa), self.q2(xa)).squeeze(-1)


def test_timing_build_and_select() -> None:
    th.manual_seed(0)
    n_threads = th.get_num_threads()
    th.set_num_threads(1)
    try:
        value_fn = _LowLevel(29, 2, 8)
        n_landmarks, batch = 120, 128
        lm_obs, lm_ag = th.randn(n_landmarks, 29), 10 * th.randn(n_landmarks, 2)
        obs, ag, goal = th.randn(batch, 29), 10 * th.randn(batch, 2), 10 * th.randn(batch, 2)
        graph = LandmarkGraph()
        start = time.perf_counter()
        graph.build(lm_obs, lm_ag, value_fn, CLIP)
        build_ms = 1000 * (time.perf_counter() - start)
        start = time.perf_counter()
        chosen, _ = graph.select(obs, ag, goal, value_fn, CLIP, GOAL_THRESHOLD)
        select_ms = 1000 * (time.perf_counter() - start)
    finally:
        th.set_num_threads(n_threads)
    assert chosen.shape == (batch, 2)
    print(f"\nbuild (L={n_landmarks}): {build_ms:.1f} ms, select (B={batch}): {select_ms:.1f} ms, 1 thread")


def test_fps_reads_the_host_once() -> None:
    """The picks stay on the device; only the final count of kept landmarks is read (one sync on a GPU)."""
    points = th.rand(200, 2, generator=th.Generator().manual_seed(0))
    counter = DispatchCounter()
    with counter:
        idx = farthest_point_sampling(points, 20)
    assert len(idx) == 20 and dict(counter.syncs) == {"all": 1}
