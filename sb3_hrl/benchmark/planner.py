"""``python -m sb3_hrl.benchmark planner``: what the landmark planner of a HIGL/ACLG model does where its policy ends
an evaluation episode, measured against the maze's walls.

A run whose high level proposes subgoals inside a wall may be following its planner: ``LandmarkGraph.select``
heads for the final goal itself when its direct value passes ``landmark_goal_threshold`` or when every path is
pruned, and ``prune_edges`` keeps each node's best incoming edge, however low its value. Where the low-level
critic has never seen the far side of a wall, its values ignore the wall, and the goal's best incoming edge may
be one straight across it. The report says, at that state:

- ``choice``: the landmark on the best path, or the goal and why (directly reachable, or every path pruned);
- ``path``: the landmarks the planner would visit (``sb3_hrl.plot.planned_path``) and how many legs of
  state -> landmarks -> goal are blocked: the way through the maze is over 1.5x the straight line, so the low
  level, walking toward its subgoal, cannot make them;
- ``landmarks``: how many there are and how many are closer to the goal through the maze than the state;
- ``edges``: how many landmark-landmark edges survived the pruning and how many of them are blocked, and the
  goal's best incoming edge (kept by the pruning whatever its value): where from, its value, whether blocked;
- ``subgoals``: whether the high level followed the planner over the episode: the median offset of its subgoals,
  the median cosine between each offset and the direction to the planner's choice at that state, and how far the
  achieved goal moved while each subgoal was held (in all, and along the subgoal). A policy can walk slowly
  along a wall with a sound plan when its subgoals point elsewhere, e.g. into that wall;
- ``critic``: what the high-level actor's loss asks of a subgoal's direction at those decisions, for subgoals at the
  pseudo-landmark's distance (``landmark_shift``) in every direction: how far the high-level critic's Q1 varies
  with the direction and where it is highest (against the directions to the goal and to the planner's choice),
  and how far the landmark term varies. A critic that has not yet learned the maze is nearly flat and highest
  straight toward the goal, and the landmark term alone sets what the actor's loss asks for;
- ``reach`` (with ``--reach R``): what the low level alone makes of subgoals there. From the same state, replayed,
  it holds subgoals ``R`` away in each of 8 compass directions, a new one every ``subgoal_freq`` steps, and reports
  how far the achieved goal moves along each direction per subgoal. A high level that asks for a direction its low
  level cannot walk from there (into a wall's corner, say) stalls however sound its plan.

Example, on a zoo checkpoint::

    python -m sb3_hrl.benchmark planner --env AntMazeU-v0 \\
        --model logs/hier_td3/AntMazeU-v0_1/rl_model_200000_steps.zip
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import torch as th

from sb3_hrl.benchmark import saved_file
from sb3_hrl.benchmark.explore import MazeDistance
from sb3_hrl.envs.tasks import TASKS, MazeSpec
from sb3_hrl.guidance import landmark_guidance
from sb3_hrl.hier_td3 import HierarchicalTD3
from sb3_hrl.landmarks import LandmarkGraph, ValueFn, prune_edges
from sb3_hrl.plot import NoLandmarksError, maze_task, model_env, planned_path, rebuild_landmarks

BLOCKED_RATIO = 1.5
"""A leg is blocked when the way through the maze is longer than this many times the straight line: the low level,
which walks toward its subgoal, cannot make it straight (a leg that only clips a wall's corner is not)."""


@dataclass(frozen=True)
class PlanCheck:
    """The planner at one state (see the module docstring)."""

    state: np.ndarray
    goal: np.ndarray
    direct_value: float
    choice: str
    path: np.ndarray
    blocked_legs: int
    n_landmarks: int
    landmarks_ahead: int
    n_edges: int
    blocked_edges: int
    goal_edge_from: np.ndarray
    goal_edge_value: float
    goal_edge_blocked: bool


@dataclass(frozen=True)
class SubgoalCheck:
    """The high level's subgoals over an episode against the planner's choices (see the module docstring)."""

    n_subgoals: int
    offset: np.ndarray
    length: float
    cosine: float
    moved: float
    along: float


@dataclass(frozen=True)
class CriticCheck:
    """How the high-level actor's loss terms vary with a subgoal's direction (see the module docstring)."""

    radius: float
    q_spread: float
    best_direction: np.ndarray
    goal_cosine: float
    choice_cosine: float
    landmark_spread: float


COMPASS = ("E", "NE", "N", "NW", "W", "SW", "S", "SE")
"""The reach check's directions, counter-clockwise from east."""


@dataclass(frozen=True)
class ReachCheck:
    """How far the low level alone moves along subgoals held in each :data:`COMPASS` direction (module docstring)."""

    state: np.ndarray
    radius: float
    n_subgoals: int
    along: np.ndarray


@dataclass(frozen=True)
class Episode:
    """An evaluation episode run to the checked state: the env, left there, and the high level's decisions."""

    env: gym.Env
    obs: dict[str, np.ndarray]
    steps: int
    decisions: list[dict[str, np.ndarray]]
    targets: list[np.ndarray]


SubgoalValueFn = Callable[[th.Tensor, th.Tensor, th.Tensor, th.Tensor], th.Tensor]
"""``(obs [N, o], ag [N, g], goal [N, g], target [N, g]) -> [N]``: the high level's Q1 of asking for ``target``."""
GuidanceFn = Callable[[th.Tensor, th.Tensor, th.Tensor], th.Tensor]
"""``(ag [N, g], choice [N, g], target [N, g]) -> []``: the weighted landmark term of the actor's loss (a mean)."""


def blocked(starts: np.ndarray, ends: np.ndarray, task: MazeSpec) -> np.ndarray:
    """Whether each leg ``starts[i] -> ends[i]`` ([n, 2]) is blocked (see :data:`BLOCKED_RATIO`); a leg whose end
    lies in a wall's footprint, where no maze distance is defined, counts as not blocked.

    The maze distance is first reduced by a grid square's diagonal, its rounding from the start to its square's
    centre and along the grid, so that a leg a square or two long beside a wall is not counted for that rounding."""
    out = np.zeros(len(starts), dtype=bool)
    for end in np.unique(ends, axis=0):
        rows = np.all(ends == end, axis=1)
        try:
            distance = MazeDistance(task, tuple(end))
        except ValueError:
            continue
        through_maze = distance(starts[rows]) - np.sqrt(2.0) * distance.step
        out[rows] = through_maze > BLOCKED_RATIO * np.linalg.norm(starts[rows] - end, axis=1)
    return out


@th.no_grad()
def check_plan(
    graph: LandmarkGraph,
    obs: th.Tensor,
    ag: th.Tensor,
    goal: th.Tensor,
    value_fn: ValueFn,
    clip_value: float,
    goal_threshold: float,
    task: MazeSpec,
) -> PlanCheck:
    """The planner's decision at one state ``(obs [o], ag [2])`` for ``goal [2]``, measured against ``task``'s walls.

    :param graph: A built landmark graph.
    :param value_fn: The low-level value the graph was built with (``HierarchicalTD3.landmark_value``).
    :param clip_value: The model's ``landmark_clip_value``.
    :param goal_threshold: The model's ``landmark_goal_threshold``.
    """
    direct = float(value_fn(obs[None], ag[None], goal[None]).clamp(max=0.0)[0])
    _, stats = graph.select(obs[None], ag[None], goal[None], value_fn, clip_value, goal_threshold)
    if float(stats.goal_fraction) == 0.0:
        choice = "a landmark on the best path"
    elif direct > goal_threshold:
        choice = f"the goal: its direct value {direct:.1f} is above landmark_goal_threshold={goal_threshold}"
    else:
        choice = "the goal: every path through a landmark is pruned"
    path = planned_path(graph, obs, ag, goal, value_fn, clip_value, goal_threshold).cpu().numpy().astype(float)
    state, target = ag.cpu().numpy().astype(float), goal.cpu().numpy().astype(float)
    stops = np.concatenate([state[None], path, target[None]])
    landmarks = graph.landmark_ag.cpu().numpy().astype(float)
    rows, columns = np.nonzero(np.isfinite(graph.edges.cpu().numpy()))
    to_goal = prune_edges(graph._pair_values(value_fn, graph.landmark_obs, graph.landmark_ag, goal[None]), clip_value)[:, 0]
    best = int(to_goal.argmax())
    maze_distance = MazeDistance(task, tuple(target))
    return PlanCheck(
        state=state,
        goal=target,
        direct_value=direct,
        choice=choice,
        path=path,
        blocked_legs=int(blocked(stops[:-1], stops[1:], task).sum()),
        n_landmarks=len(landmarks),
        landmarks_ahead=int((maze_distance(landmarks) < maze_distance(state[None])[0]).sum()),
        n_edges=len(rows),
        blocked_edges=int(blocked(landmarks[rows], landmarks[columns], task).sum()),
        goal_edge_from=landmarks[best],
        goal_edge_value=float(to_goal[best]),
        goal_edge_blocked=bool(blocked(landmarks[best : best + 1], target[None], task)[0]),
    )


@th.no_grad()
def check_subgoals(choice: th.Tensor, ag: th.Tensor, target: th.Tensor, reached: th.Tensor) -> SubgoalCheck:
    """Medians over an episode's ``D`` subgoal decisions of how each subgoal relates to the planner and to the motion
    (``torch.median``: the lower of the two middle values when ``D`` is even).

    :param choice: The planner's choice at each decision [D, g] (``LandmarkGraph.select``).
    :param ag: The achieved goals at the decisions [D, g].
    :param target: Where each subgoal pointed, in goal units [D, g] (``SubgoalScheme.target``).
    :param reached: The achieved goal when the subgoal was replaced or the episode ended [D, g].
    """
    offset = target - ag
    length = th.linalg.vector_norm(offset, dim=1)
    unit = offset / length.clamp(min=1e-6)[:, None]
    cosine = th.nn.functional.cosine_similarity(offset, choice - ag, dim=1, eps=1e-6)
    motion = reached - ag
    return SubgoalCheck(
        n_subgoals=len(ag),
        offset=offset.median(dim=0).values.cpu().numpy().astype(float),
        length=float(length.median()),
        cosine=float(cosine.median()),
        moved=float(th.linalg.vector_norm(motion, dim=1).median()),
        along=float((motion * unit).sum(dim=1).median()),
    )


def directions(n: int) -> np.ndarray:
    """``n`` unit vectors [n, 2], evenly spaced counter-clockwise from east (for ``n = 8``: :data:`COMPASS`), in
    float32 like the tensors they are used with."""
    angles = np.arange(n, dtype=np.float32) * np.float32(2.0 * np.pi / n)
    return np.stack([np.cos(angles), np.sin(angles)], axis=1)


@th.no_grad()
def check_critic(
    value_fn: SubgoalValueFn,
    guidance_fn: GuidanceFn,
    obs: th.Tensor,
    ag: th.Tensor,
    goal: th.Tensor,
    choice: th.Tensor,
    radius: float,
    n_directions: int = 16,
) -> CriticCheck:
    """The actor's loss terms over a ring of ``n_directions`` subgoal targets at ``radius`` around each of ``D``
    decisions (maze goals: 2-D), averaged over the decisions: the spread (max - min over the ring) of Q1 and of the
    landmark term, and the direction where Q1 is highest, against the decisions' mean directions to the goal and to
    the planner's choice.

    :param value_fn: The high level's Q1 of a subgoal target (:func:`subgoal_value`).
    :param guidance_fn: The weighted landmark term (``landmark_coef`` times :func:`sb3_hrl.guidance.landmark_guidance`).
    :param obs: The observations at the decisions [D, o].
    :param ag: The achieved goals there [D, 2].
    :param goal: The final goals [D, 2].
    :param choice: The planner's choice at each decision [D, 2] (``LandmarkGraph.select``).
    """
    ring = th.as_tensor(directions(n_directions), dtype=ag.dtype)
    targets = ag[:, None] + radius * ring[None]  # [D, K, 2]
    n, k = targets.shape[:2]

    def repeat(x: th.Tensor) -> th.Tensor:
        return x.repeat_interleave(k, dim=0)

    q = value_fn(repeat(obs), repeat(ag), repeat(goal), targets.reshape(n * k, -1)).reshape(n, k).mean(dim=0)
    guidance = th.stack([guidance_fn(ag, choice, targets[:, i]) for i in range(k)])
    best = ring[q.argmax()]

    def cosine(to: th.Tensor) -> float:
        mean = th.nn.functional.normalize(to - ag, dim=1).mean(dim=0)
        return float(th.nn.functional.cosine_similarity(best, mean, dim=0, eps=1e-6))

    return CriticCheck(
        radius=float(radius),
        q_spread=float(q.max() - q.min()),
        best_direction=best.cpu().numpy().astype(float),
        goal_cosine=cosine(goal),
        choice_cosine=cosine(choice),
        landmark_spread=float(guidance.max() - guidance.min()),
    )


def hold_subgoals(
    model: HierarchicalTD3, env: gym.Env, obs: dict[str, np.ndarray], offset: np.ndarray, n: int
) -> dict[str, np.ndarray]:
    """Drive ``env`` with the model's low level alone for ``n`` subgoals, each at ``ag + offset`` when it is set and
    held for ``subgoal_freq`` steps as the policy holds its own (``SubgoalScheme.transition``); the last observation.

    :raises ValueError: When the episode's time limit comes first (the clock feature would leave its range).
    """
    policy, scheme = model.policy, model.subgoal_scheme
    tensor, _ = policy.float_obs(obs)
    shift = th.as_tensor(offset, dtype=th.float32)[None]
    for held in range(n):
        ag = tensor["achieved_goal"]
        subgoal = shift if scheme.relative else ag + shift
        for step_in_subgoal in range(model.subgoal_freq):
            with th.no_grad():
                action = policy.unscale_action(policy.act(tensor, subgoal).cpu().numpy())[0]
            obs, _, _, truncated, _ = env.step(action)
            if truncated and (held, step_in_subgoal) != (n - 1, model.subgoal_freq - 1):
                raise ValueError(
                    f"the episode's time limit ends the hold after {held} of {n} subgoals: check an earlier state "
                    f"(--steps), leaving {n * model.subgoal_freq} steps for the hold."
                )
            previous = ag
            tensor, _ = policy.float_obs(obs)
            ag = tensor["achieved_goal"]
            subgoal = scheme.transition(subgoal, previous, ag)
    return obs


StartFn = Callable[[], tuple[gym.Env, dict[str, np.ndarray]]]
"""``() -> (env, obs)``: a fresh env at the checked state, and its observation there."""


def check_reach(model: HierarchicalTD3, start: StartFn, radius: float, n_subgoals: int = 5) -> ReachCheck:
    """The low level's motion per subgoal along each :data:`COMPASS` direction, holding ``n_subgoals`` subgoals
    ``radius`` away from the state ``start`` leaves a fresh env in.

    :raises ValueError: When ``radius`` is beyond the model's subgoal range, or ``start`` is not deterministic.
    """
    if model.subgoal_scheme.relative and radius > float(np.min(model.subgoal_scheme.high)):
        raise ValueError(
            f"--reach {radius} is beyond the model's subgoal range {model.subgoal_scheme.high.tolist()}: pass a "
            "smaller radius (the high level cannot propose such a subgoal)."
        )
    along, state = [], None
    for direction in directions(len(COMPASS)):
        env, obs = start()
        origin = obs["achieved_goal"].astype(float)
        if state is not None and not np.allclose(origin, state, atol=1e-6):
            env.close()
            raise ValueError(f"replaying the episode reached {origin} after {state}: the env is not deterministic.")
        state = origin
        try:
            obs = hold_subgoals(model, env, obs, radius * direction, n_subgoals)
        finally:
            env.close()
        along.append(float(np.dot(obs["achieved_goal"] - origin, direction)) / n_subgoals)
    return ReachCheck(state=state, radius=float(radius), n_subgoals=n_subgoals, along=np.array(along))


def run_episode(model: HierarchicalTD3, env_id: str, seed: int, goal: list[float] | None, steps: int | None) -> Episode:
    """A deterministic evaluation episode to its end, or to ``steps`` steps, with the high level's decisions."""
    env = model_env(model, env_id)
    obs, _ = env.reset(seed=seed, options=None if goal is None else {"goal": goal})
    state, start, done, done_steps = None, np.ones(1, dtype=bool), False, 0
    decisions, targets = [], []
    while not done and (steps is None or done_steps < steps):
        action, state = model.predict(obs, state=state, episode_start=start, deterministic=True)
        if state.steps[0] == 1:
            decisions.append({key: np.array(value) for key, value in obs.items()})
            targets.append(model.subgoal_scheme.target(state.subgoal[0], state.achieved_goal[0]))
        obs, _, terminated, truncated, _ = env.step(action)
        start, done, done_steps = np.zeros(1, dtype=bool), terminated or truncated, done_steps + 1
    return Episode(env=env, obs=obs, steps=done_steps, decisions=decisions, targets=targets)


def subgoal_value(model: HierarchicalTD3) -> SubgoalValueFn:
    """The model's high-level Q1 of asking for a subgoal target (its actor's objective without the guidance terms)."""
    scheme, policy = model.subgoal_scheme, model.policy

    def value(obs: th.Tensor, ag: th.Tensor, goal: th.Tensor, target: th.Tensor) -> th.Tensor:
        subgoal = target - ag if scheme.relative else target
        return policy.high.critic.q1(policy.high_input(obs, ag, goal), scheme.to_unit(subgoal)).squeeze(-1)

    return value


def landmark_term(model: HierarchicalTD3) -> GuidanceFn:
    """The model's weighted landmark term, as its high-level actor's loss adds it."""
    kind, shift, coef = model.landmark_loss, model.landmark_shift, model.landmark_coef
    psi, zeta = getattr(model, "adjacency_network", None), model.adjacency_zeta

    def term(ag: th.Tensor, choice: th.Tensor, target: th.Tensor) -> th.Tensor:
        return coef * landmark_guidance(kind, ag, choice, target, shift, psi, zeta)

    return term


def report_critic(check: CriticCheck) -> str:
    """The critic check as a line of text."""
    direction = ", ".join(f"{value:.2f}" for value in check.best_direction)
    return (
        f"critic: over subgoals at distance {check.radius:.2f} in every direction, Q1 spans {check.q_spread:.2f} and "
        f"is highest toward ({direction}) (cosine {check.goal_cosine:.2f} to the goal, {check.choice_cosine:.2f} to the "
        f"planner's choice); the landmark term spans {check.landmark_spread:.2f}"
    )


def report_reach(check: ReachCheck) -> str:
    """The reach check as a line of text."""
    along = ", ".join(f"{name} {value:.2f}" for name, value in zip(COMPASS, check.along))
    return (
        f"reach: the low level alone, from ({check.state[0]:.2f}, {check.state[1]:.2f}) with {check.n_subgoals} "
        f"subgoals held {check.radius:.2f} away, moves per subgoal along {along}"
    )


def report_subgoals(check: SubgoalCheck) -> str:
    """The subgoal check as a line of text."""
    offset = ", ".join(f"{value:.2f}" for value in check.offset)
    return (
        f"subgoals: {check.n_subgoals}, median offset ({offset}) of length {check.length:.2f}, median cosine to the "
        f"planner's choice {check.cosine:.2f}; moved {check.moved:.2f} per subgoal, {check.along:.2f} along it"
    )


def report(check: PlanCheck) -> str:
    """The check as lines of text."""
    def xy(point: np.ndarray) -> str:
        return f"({point[0]:.2f}, {point[1]:.2f})"

    path = " -> ".join(xy(point) for point in check.path) or "none"
    return "\n".join(
        [
            f"state {xy(check.state)}, goal {xy(check.goal)}: direct value {check.direct_value:.1f}",
            f"chooses {check.choice}",
            f"path: {path}; blocked legs of state -> path -> goal: {check.blocked_legs}",
            f"landmarks: {check.n_landmarks}, of which {check.landmarks_ahead} are closer to the goal through the maze",
            f"landmark edges kept: {check.n_edges}, blocked: {check.blocked_edges}",
            f"the goal's best incoming edge: from {xy(check.goal_edge_from)}, value "
            f"{check.goal_edge_value:.1f}, blocked: {check.goal_edge_blocked}",
        ]
    )


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--env", required=True, choices=sorted(TASKS), help="Maze task the model trained on.")
    parser.add_argument(
        "--model", type=saved_file("zip"), required=True, help="A HierarchicalTD3 zip trained with landmarks."
    )
    parser.add_argument(
        "--replay-buffer", type=saved_file("pkl"), help="Rebuild the landmarks from this buffer (saved with the model)."
    )
    parser.add_argument("--steps", type=int, default=None, help="Check the state after this many steps (default: the episode's end).")
    parser.add_argument("--seed", type=int, default=0, help="Seed of the evaluation episode's reset.")
    parser.add_argument(
        "--goal",
        type=float,
        nargs=2,
        metavar=("X", "Y"),
        help="Run the episode toward this goal (default: the task's evaluation goal).",
    )
    parser.add_argument(
        "--reach",
        type=float,
        metavar="R",
        help="Also hold subgoals R away in 8 directions from the checked state and report the low level's motion.",
    )


def main(args: argparse.Namespace) -> int:
    if args.steps is not None and args.steps < 1:
        raise SystemExit(f"error: --steps must be at least 1 (the first step proposes the first subgoal), got {args.steps}.")
    if args.reach is not None and args.reach <= 0:
        raise SystemExit(f"error: --reach must be a positive distance, got {args.reach}.")
    try:
        task = maze_task(args.env, "the check measures the plan against the maze's walls")
        model = HierarchicalTD3.load(args.model, device="cpu")
        if args.replay_buffer is not None:
            rebuild_landmarks(model, args.replay_buffer)
        if model.landmark_graph is None or model.landmark_graph.n_landmarks == 0:
            raise NoLandmarksError(f"{args.model} has no landmark graph: pass --replay-buffer to rebuild it.")
        episode = run_episode(model, args.env, args.seed, args.goal, args.steps)
        episode.env.close()
        reach = None
        if args.reach is not None:
            def start() -> tuple[gym.Env, dict[str, np.ndarray]]:
                again = run_episode(model, args.env, args.seed, args.goal, episode.steps)
                return again.env, again.obs

            reach = check_reach(model, start, args.reach)
    except (ValueError, NoLandmarksError) as error:
        raise SystemExit(f"error: {error}") from None
    obs, decisions, targets, steps = episode.obs, episode.decisions, episode.targets, episode.steps
    tensor = {key: th.as_tensor(value, dtype=th.float32) for key, value in obs.items()}
    at = {key: th.as_tensor(np.stack([d[key] for d in decisions]), dtype=th.float32) for key in obs}
    at_obs, at_ag, at_goal = at["observation"], at["achieved_goal"], at["desired_goal"]
    choice, _ = model.landmark_graph.select(
        at_obs, at_ag, at_goal, model.landmark_value, model.landmark_clip_value, model.landmark_goal_threshold
    )
    reached = th.cat([at_ag[1:], tensor["achieved_goal"][None]])
    subgoals = check_subgoals(choice, at_ag, th.as_tensor(np.stack(targets), dtype=th.float32), reached)
    critic = check_critic(
        subgoal_value(model), landmark_term(model), at_obs, at_ag, at_goal, choice, radius=model.landmark_shift
    )
    check = check_plan(
        model.landmark_graph,
        tensor["observation"],
        tensor["achieved_goal"],
        tensor["desired_goal"],
        model.landmark_value,
        model.landmark_clip_value,
        model.landmark_goal_threshold,
        task,
    )
    print(f"{args.env}, {args.model} at step {steps} of an evaluation episode:")
    print(report(check))
    print(report_subgoals(subgoals))
    print(report_critic(critic))
    if reach is not None:
        print(report_reach(reach))
    return 0
