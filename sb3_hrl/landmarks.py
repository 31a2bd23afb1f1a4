"""Landmarks for the high level: coverage and novelty landmarks, a value-weighted graph and a planner over it.

HIGL (Kim et al., 2021) and ACLG guide the high-level policy towards a landmark on the best path from the
current state to the final goal. Landmarks are states of the low-level replay that cover the visited part of
the goal space (farthest-point sampling) or that are novel (random network distillation). Edges are weighted
by the low-level value ``V_lo(s_i, goal j)``, the (negative) expected cost of reaching node ``j`` from node
``i``; a path's value is the sum of its edge values, and larger (closer to 0) is better.

Everything is a batched torch operation on the device of its inputs; the value function is called once per
block of node pairs.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch as th
from torch import nn

ValueFn = Callable[[th.Tensor, th.Tensor, th.Tensor], th.Tensor]
"""``value_fn(obs [N, o], ag [N, g], target [N, g]) -> [N]``: the low-level value of reaching ``target`` from
``(obs, ag)``, i.e. ``min(Q1, Q2)`` at the low-level policy's action for the goal ``target - ag``."""


def farthest_point_sampling(points: th.Tensor, k: int, min_distance: float = 1e-3) -> th.Tensor:
    """Greedy farthest-point sampling: each pick is the point farthest from all earlier picks.

    The first pick is index 0. Picking stops early once the farthest remaining point is closer than
    ``min_distance`` to a pick, so a set with fewer than ``k`` distinct points gives no duplicates.

    :param points: Points [N, g] (achieved goals).
    :param k: Largest number of picks.
    :param min_distance: Distance under which the remaining points count as already covered.
    :return: Indices of the picks, in pick order, [<= k].
    """
    n = points.shape[0]
    if n == 0 or k <= 0:
        return th.zeros(0, dtype=th.long, device=points.device)
    k = min(k, n)
    picks = th.zeros(k, dtype=th.long, device=points.device)
    gaps = th.zeros(k, dtype=points.dtype, device=points.device)
    gaps[0] = th.inf
    nearest = th.full((n,), th.inf, dtype=points.dtype, device=points.device)
    # Every pick is computed without a host sync (the last pick indexes as a 1-element tensor: a 0-d index would
    # be read to the host); the early stop is applied once at the end, since the picks after the first gap
    # below min_distance only repeat covered points.
    for t in range(1, k):
        nearest = th.minimum(nearest, th.linalg.vector_norm(points - points[picks[t - 1 : t]], dim=-1))
        gaps[t], picks[t] = nearest.max(dim=0)
    n_kept = int((gaps >= min_distance).cumprod(0).sum())
    return picks[:n_kept]


def select_coverage_landmarks(obs: th.Tensor, achieved_goal: th.Tensor, k: int) -> tuple[th.Tensor, th.Tensor]:
    """Coverage landmarks: the farthest-point sample of ``k`` states by achieved goal.

    :param obs: Observations [N, o] of transitions sampled from the low-level buffer.
    :param achieved_goal: Their achieved goals [N, g], the space the coverage is measured in.
    :param k: Number of landmarks (fewer when the sample has fewer distinct goals).
    :return: The landmarks' observations [<= k, o] and achieved goals [<= k, g].
    """
    idx = farthest_point_sampling(achieved_goal, k)
    return obs[idx], achieved_goal[idx]


def _mlp(in_dim: int, hidden_dim: int, out_dim: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Linear(in_dim, hidden_dim),
        nn.ReLU(),
        nn.Linear(hidden_dim, hidden_dim),
        nn.ReLU(),
        nn.Linear(hidden_dim, out_dim),
    )


class RandomNetworkDistillation(nn.Module):
    """Novelty by random network distillation: the error of a predictor regressed onto a frozen random network.

    States the predictor has been trained on (visited often) have a small error; rarely visited states a large
    one.

    :param obs_dim: Observation size.
    :param hidden_dim: Width of the two hidden layers of both networks.
    :param output_dim: Size of the random embedding.
    :param learning_rate: Adam learning rate of the predictor.
    """

    def __init__(self, obs_dim: int, hidden_dim: int = 128, output_dim: int = 128, learning_rate: float = 1e-3) -> None:
        super().__init__()
        self.predictor = _mlp(obs_dim, hidden_dim, output_dim)
        self.target = _mlp(obs_dim, hidden_dim, output_dim)
        self.target.requires_grad_(False)
        self.optimizer = th.optim.Adam(self.predictor.parameters(), lr=learning_rate)

    @th.no_grad()
    def novelty(self, obs: th.Tensor) -> th.Tensor:
        """Novelty ``0.5 * ||predictor(s) - target(s)||^2`` of each state [N, o] -> [N]."""
        return 0.5 * (self.predictor(obs) - self.target(obs)).pow(2).sum(dim=-1)

    def train_step(self, obs: th.Tensor) -> float:
        """One Adam step of the predictor's MSE on a batch of observations [N, o]; returns the loss."""
        loss = nn.functional.mse_loss(self.predictor(obs), self.target(obs))
        self.optimizer.zero_grad()
        loss.backward()
        self.optimizer.step()
        return loss.item()


class NoveltyQueue:
    """The ``capacity`` most novel states seen so far, refreshed at each episode end.

    An update first drops the stored states whose achieved goal lies within ``close_threshold`` of any
    achieved goal of the new episode (that region has just been visited again, so it is no longer novel, and
    the new episode's own states carry fresh novelty scores for it), then adds the episode's states, keeps one
    copy of identical observations (the most novel) and keeps the top ``capacity`` by novelty.

    :param capacity: Number of states kept (the number of novelty landmarks).
    :param obs_dim: Observation size.
    :param goal_dim: Achieved-goal size.
    :param close_threshold: Goal-space distance under which a stored state counts as revisited.
    """

    def __init__(self, capacity: int, obs_dim: int, goal_dim: int, close_threshold: float) -> None:
        if capacity < 1:
            raise ValueError(f"Queue capacity must be >= 1, got {capacity}.")
        self.capacity, self.close_threshold = capacity, close_threshold
        self._obs = th.zeros((0, obs_dim))
        self._ag = th.zeros((0, goal_dim))
        self._novelty = th.zeros(0)

    def __len__(self) -> int:
        return self._novelty.shape[0]

    @property
    def observations(self) -> th.Tensor:
        return self._obs

    @property
    def achieved_goals(self) -> th.Tensor:
        return self._ag

    @property
    def novelties(self) -> th.Tensor:
        return self._novelty

    def to(self, device: th.device) -> None:
        self._obs, self._ag, self._novelty = self._obs.to(device), self._ag.to(device), self._novelty.to(device)

    def update(self, obs: th.Tensor, achieved_goal: th.Tensor, novelty: th.Tensor) -> None:
        """Merge one finished episode into the queue.

        :param obs: The episode's observations [T, o].
        :param achieved_goal: Their achieved goals [T, g].
        :param novelty: Their novelty scores [T].
        """
        device = self._obs.device
        obs, achieved_goal, novelty = obs.to(device), achieved_goal.to(device), novelty.to(device)
        if len(self) > 0 and obs.shape[0] > 0:
            kept = ~(th.cdist(self._ag, achieved_goal) < self.close_threshold).any(dim=1)
            self._obs, self._ag, self._novelty = self._obs[kept], self._ag[kept], self._novelty[kept]
        all_obs = th.cat([self._obs, obs.to(self._obs.dtype)])
        all_ag = th.cat([self._ag, achieved_goal.to(self._ag.dtype)])
        all_novelty = th.cat([self._novelty, novelty.to(self._novelty.dtype)])
        if all_novelty.shape[0] == 0:
            return
        # Sort by novelty first so that, among identical observations, the earliest position is the most novel.
        order = all_novelty.argsort(descending=True)
        unique_obs, group = th.unique(all_obs[order], dim=0, return_inverse=True)
        positions = th.arange(order.shape[0], device=device)
        first = th.full((unique_obs.shape[0],), order.shape[0], device=device).scatter_reduce(0, group, positions, "amin")
        best = order[first.sort().values[: self.capacity]]
        self._obs, self._ag, self._novelty = all_obs[best], all_ag[best], all_novelty[best]


def prune_edges(values: th.Tensor, clip_value: float, keep_best: bool = True) -> th.Tensor:
    """Remove unreliable edges (set them to -inf); values far below ``clip_value`` are critic extrapolation.

    With ``keep_best``, column ``j`` uses the threshold ``min(max_{i != j} values[i, j], clip_value)``, so
    an edge survives when its value is at least ``clip_value`` and every node keeps its best incoming edge
    (no node is cut off from the graph). Without it, the plain threshold ``clip_value`` is used.

    :param values: Edge values [N, M] from row node ``i`` to column node ``j``, -inf for edges that do not
        exist (self-edges among landmarks, which must not count as a node's best incoming edge).
    :param clip_value: The value under which edges are distrusted.
    :param keep_best: Whether each column keeps its best edge.
    :return: The pruned values, -inf where removed.
    """
    if not keep_best:
        return values.masked_fill(values < clip_value, -th.inf)
    threshold = values.max(dim=0).values.clamp(max=clip_value)
    return values.masked_fill(values < threshold, -th.inf)


def max_plus_closure(values: th.Tensor) -> th.Tensor:
    """All-pairs best path values by Floyd-Warshall in the (max, +) semiring.

    ``closure[i, j]`` is the largest sum of edge values over the paths from ``i`` to ``j`` (-inf when none),
    with ``closure[i, i] = 0``. Edge values must be <= 0 (no positive cycles), which the clamped low-level
    values are. The official HIGL code approximates the same closure with 20 steps of a "soft value iteration":
    it repeatedly squares the matrix in the (max, +) semiring (``D <- max_m D[:, m] + D[m, :]``) but replaces
    the max with a softmax-weighted mean (heat 0.9), a smoothed max that lies below the true one; with an
    exact max the squaring would converge to this closure after ``ceil(log2 L)`` steps. Floyd-Warshall gives
    the exact closure in L pivot steps of O(L^2) each.

    :param values: Edge values [L, L], -inf for missing edges.
    :return: The closure [L, L].
    """
    closure = values.clone()
    closure.diagonal().zero_()
    for pivot in range(closure.shape[0]):
        th.maximum(closure, closure[:, pivot : pivot + 1] + closure[pivot : pivot + 1, :], out=closure)
    return closure


def pseudo_landmark(achieved_goal: th.Tensor, landmark: th.Tensor, shift: float) -> th.Tensor:
    """The point at distance ``shift`` from ``achieved_goal`` towards ``landmark`` (row-wise).

    HIGL pulls subgoals towards this pseudo-landmark rather than the landmark itself, so the guided subgoal
    stays a step the low level can make. Rows where ``landmark == achieved_goal`` return ``achieved_goal``.

    :param achieved_goal: Current achieved goals [B, g].
    :param landmark: Selected landmarks [B, g] (goal units).
    :param shift: Distance of the pseudo-landmark from the achieved goal.
    """
    direction = landmark - achieved_goal
    norm = th.linalg.vector_norm(direction, dim=-1, keepdim=True)
    step = th.where(norm > 0, direction * (shift / norm.clamp(min=th.finfo(norm.dtype).tiny)), 0.0)
    return achieved_goal + step


@dataclass
class PlanStats:
    """Cheap diagnostics of one selection (0-d tensors, so reading them is the caller's choice of sync).

    :param path_value: Mean value of the chosen option: the best path through the chosen landmark, or the
        direct value when the goal is chosen (always finite, as direct values are never pruned).
    :param goal_fraction: Fraction of samples that chose the goal itself.
    """

    path_value: th.Tensor
    goal_fraction: th.Tensor


VALUE_CHUNK_ROWS = 1024
"""Rows per call of the value network when evaluating landmark pairs."""


class LandmarkGraph:
    """Landmark graph and planner: picks, per sample, the landmark on the best path to its final goal.

    Nodes are the landmarks plus the batch's final goals; goals are sinks. :meth:`build` evaluates and prunes
    the landmark-landmark edges and caches their max-plus closure, which stays valid until the landmarks are
    refreshed. :meth:`select` then only evaluates the edges that depend on the batch.

    After :meth:`build`, ``edges`` [L, L] holds the pruned landmark-landmark values (-inf where pruned and on
    the diagonal) and ``closure`` [L, L] their best path values (0 on the diagonal).
    """

    def __init__(self) -> None:
        self.landmark_obs: th.Tensor | None = None
        self.landmark_ag: th.Tensor | None = None
        self.n_coverage = 0
        self.edges: th.Tensor | None = None
        self.closure: th.Tensor | None = None

    @property
    def n_landmarks(self) -> int:
        return 0 if self.landmark_ag is None else self.landmark_ag.shape[0]

    @property
    def landmarks(self) -> th.Tensor | None:
        """Landmarks in goal units [L, g]."""
        return self.landmark_ag

    @staticmethod
    def _pair_values(value_fn: ValueFn, obs: th.Tensor, ag: th.Tensor, targets: th.Tensor) -> th.Tensor:
        """Values [N, M] from each source ``(obs[i], ag[i])`` to each target ``targets[j]``.

        The N x M rows (15,000 and more) go through the value network in chunks of ``VALUE_CHUNK_ROWS``,
        whose activations stay in cache: 1.5-2x faster on a 2-core CPU than one call of 15,360 rows.
        """
        n, m = obs.shape[0], targets.shape[0]
        rows = (obs.repeat_interleave(m, dim=0), ag.repeat_interleave(m, dim=0), targets.repeat(n, 1))
        chunks = zip(*(part.split(VALUE_CHUNK_ROWS) for part in rows))
        values = th.cat([value_fn(*chunk) for chunk in chunks])
        return values.reshape(n, m).clamp(max=0.0)

    @th.no_grad()
    def build(
        self, landmark_obs: th.Tensor, landmark_ag: th.Tensor, value_fn: ValueFn, clip_value: float, n_coverage: int = 0
    ) -> None:
        """Evaluate, prune and close the landmark-landmark graph.

        :param landmark_obs: Landmark observations [L, o] (coverage and novelty landmarks).
        :param landmark_ag: Their achieved goals [L, g].
        :param value_fn: The low-level value (see :data:`ValueFn`).
        :param clip_value: Edges below it are pruned, except each landmark's best incoming edge.
        :param n_coverage: How many of the landmarks, first in order, are coverage landmarks (for plots and logs).
        """
        self.landmark_obs, self.landmark_ag, self.n_coverage = landmark_obs, landmark_ag, n_coverage
        values = self._pair_values(value_fn, landmark_obs, landmark_ag, landmark_ag)
        values.diagonal().fill_(-th.inf)
        self.edges = prune_edges(values, clip_value)
        self.closure = max_plus_closure(self.edges)

    @th.no_grad()
    def select(
        self,
        obs: th.Tensor,
        achieved_goal: th.Tensor,
        goal: th.Tensor,
        value_fn: ValueFn,
        clip_value: float,
        goal_threshold: float,
    ) -> tuple[th.Tensor, PlanStats]:
        """Per sample, the landmark with the best path from the current state through it to the goal.

        ``total[b, n] = V(cur_b -> n) + best_path(n -> goal_b)``, with the current-state edges pruned at
        ``clip_value`` and the landmark-goal edges pruned per goal like the landmark edges. A sample chooses
        its goal instead when the goal is directly reachable (``V(cur_b -> goal_b) > goal_threshold``), and
        also when every path is pruned, since no landmark is then known to lead towards it.

        :param obs: Current observations [B, o].
        :param achieved_goal: Current achieved goals [B, g].
        :param goal: Final goals [B, g].
        :param value_fn: The low-level value (see :data:`ValueFn`).
        :param clip_value: Pruning threshold of the edges.
        :param goal_threshold: Direct value above which the goal itself is chosen.
        :return: The chosen landmark or goal per sample, in goal units [B, g], and diagnostics.
        """
        if self.closure is None:
            raise RuntimeError("LandmarkGraph.select() called before build().")
        direct = value_fn(obs, achieved_goal, goal).clamp(max=0.0)
        if self.n_landmarks == 0:
            total = direct.new_full((obs.shape[0], 1), -th.inf)
        else:
            to_goal = prune_edges(self._pair_values(value_fn, self.landmark_obs, self.landmark_ag, goal), clip_value)
            from_current = prune_edges(
                self._pair_values(value_fn, obs, achieved_goal, self.landmark_ag), clip_value, keep_best=False
            )
            # best_path[n, b] = max_m closure[n, m] + to_goal[m, b], built as [L, L, B] then reduced over m.
            best_path = (self.closure[:, :, None] + to_goal[None, :, :]).amax(dim=1)
            total = from_current + best_path.T
        best_value, best_idx = total.max(dim=1)
        choose_goal = (direct > goal_threshold) | th.isneginf(best_value)
        landmarks = goal if self.n_landmarks == 0 else self.landmark_ag[best_idx]
        chosen = th.where(choose_goal[:, None], goal, landmarks)
        stats = PlanStats(
            path_value=th.where(choose_goal, direct, best_value).mean(),
            goal_fraction=choose_goal.float().mean(),
        )
        return chosen, stats
