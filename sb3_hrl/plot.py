"""Figures of the tasks and of trained models, drawn in the paper's frame of their task.

``python -m sb3_hrl.plot landmarks --model MODEL.zip --env PointMazeU-v0 --out landmarks.png`` draws the maze,
the landmark graph of a HIGL/ACLG model and the path its planner would follow from the start to the goal.
``python -m sb3_hrl.plot rollout --model MODEL.zip --env PointMazeU-v0 --out rollout.png`` runs deterministic
episodes to the evaluation goal and draws the maze, the trajectory, where each subgoal pointed (joined to the
position it was proposed at), the landmarks of a HIGL/ACLG model and the goal.
``MUJOCO_GL=egl python -m sb3_hrl.plot task --env AntMazeW-v0 --out AntMazeW-v0.png`` renders a task's scene
offscreen with MuJoCo (``MUJOCO_GL`` picks the OpenGL backend: ``egl`` or ``osmesa`` without a display).
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple

import gymnasium as gym
import mujoco
import numpy as np
import torch as th
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.image import imsave
from matplotlib.patches import Circle, Rectangle
from stable_baselines3.common.logger import Logger

from sb3_hrl.envs.base import GoalTaskEnv
from sb3_hrl.envs.tasks import TASKS, MazeSpec
from sb3_hrl.envs.wrappers import TimeFeatureWrapper
from sb3_hrl.hier_td3 import HierarchicalTD3
from sb3_hrl.landmarks import LandmarkGraph, ValueFn, prune_edges


class NoLandmarksError(RuntimeError):
    """The model has no landmark graph to draw; the message names how to get one."""


@th.no_grad()
def planned_path(
    graph: LandmarkGraph,
    obs: th.Tensor,
    ag: th.Tensor,
    goal: th.Tensor,
    value_fn: ValueFn,
    clip_value: float,
    goal_threshold: float,
) -> th.Tensor:
    """The landmarks the planner would visit, in order, on its way from one state to a goal.

    The first landmark is the one :meth:`LandmarkGraph.select` picks for the state. From landmark ``n`` the
    next hop is ``argmax_m edges[n, m] + best_path(m -> goal)``, with ``best_path(m -> goal) =
    max_k closure[m, k] + to_goal[k]`` and ``to_goal`` the landmark-goal values pruned as ``select`` prunes
    them; the walk stops when going straight to the goal is the best continuation (``to_goal[n]`` at least
    the best hop) or after ``L`` hops, which bounds the walk along cycles of value 0.

    :param graph: A built graph (``landmark_obs``, ``landmark_ag``, ``edges`` and ``closure`` set).
    :param obs: The state's observation [o].
    :param ag: Its achieved goal [g].
    :param goal: The final goal [g].
    :param value_fn: The low-level value the graph was built with (see :data:`ValueFn`).
    :param clip_value: Edge pruning threshold, as given to ``select``.
    :param goal_threshold: Direct value above which ``select`` heads for the goal itself.
    :return: The landmarks of the path [k, g]; ``k = 0`` when the planner heads straight for the goal.
    """
    landmarks = graph.landmark_ag
    first, _ = graph.select(obs[None], ag[None], goal[None], value_fn, clip_value, goal_threshold)
    is_first = (landmarks == first).all(dim=1)
    if not is_first.any():  # select chose the goal itself
        return landmarks[:0]
    to_goal = prune_edges(graph._pair_values(value_fn, graph.landmark_obs, landmarks, goal[None]), clip_value)[:, 0]
    best_path = (graph.closure + to_goal[None, :]).amax(dim=1)
    # Every landmark's best hop and whether the goal beats it, computed once so that the walk is a table lookup.
    hop_value, next_hop = (graph.edges + best_path[None, :]).max(dim=1)
    stop = (to_goal >= hop_value).tolist()
    next_hop = next_hop.tolist()
    path = [int(is_first.nonzero()[0])]
    while not stop[path[-1]] and len(path) <= graph.n_landmarks:
        path.append(next_hop[path[-1]])
    return landmarks[path]


def novelty_mask(model: HierarchicalTD3) -> th.Tensor:
    """Which of the graph's landmarks are novelty landmarks [L] (bool): those after the coverage ones."""
    graph = model.landmark_graph
    return th.arange(graph.n_landmarks, device=graph.landmark_ag.device) >= graph.n_coverage


def rebuild_landmarks(model: HierarchicalTD3, replay_buffer: str | Path) -> None:
    """Rebuild the landmark graph from a buffer saved by ``save_replay_buffer``, e.g. for a model saved early.

    :param model: A model trained with ``landmark_loss`` set.
    :param replay_buffer: Path of the saved buffer.
    :raises NoLandmarksError: When the model was trained without landmarks, so it has no graph to rebuild.
    """
    if model.landmark_graph is None:
        _check_graph(model)
    model.load_replay_buffer(replay_buffer)
    # refresh_landmarks records its counts; a loaded model has no logger until it learns, and one without
    # outputs writes nothing (SB3's configure() would create a log folder).
    model.set_logger(Logger(folder=None, output_formats=[]))
    model.refresh_landmarks()


def _check_graph(model: HierarchicalTD3) -> LandmarkGraph:
    """The model's landmark graph, or a :class:`NoLandmarksError` saying how to get one."""
    if model.landmark_graph is None:
        raise NoLandmarksError(
            f"The model has no landmark graph: it was trained with landmark_loss={model.landmark_loss!r}; "
            "train it with landmark_loss='aclg' or 'higl'."
        )
    if model.landmark_graph.n_landmarks == 0:
        raise NoLandmarksError(
            f"The model's landmark graph is empty: train it past landmark_start_step={model.landmark_start_step} "
            f"(it has {model.num_timesteps} steps), or pass --replay-buffer PATH (a buffer saved with "
            "model.save_replay_buffer) to rebuild the landmarks from it."
        )
    return model.landmark_graph


def maze_task(env_id: str, why: str) -> MazeSpec:
    """The maze spec of ``env_id``, or a ValueError that says ``why`` a maze is needed and names the maze ids."""
    task = TASKS[env_id].env
    if not isinstance(task, MazeSpec):
        mazes = ", ".join(sorted(name for name, entry in TASKS.items() if isinstance(entry.env, MazeSpec)))
        raise ValueError(f"{env_id} is not a maze task: {why}. Maze tasks: {mazes}.")
    return task


def model_env(model: HierarchicalTD3, env_id: str) -> gym.Env:
    """The task's evaluation env (its fixed evaluation goal), wrapped as the model saw it in training.

    :raises ValueError: When the model's observation space is not the env's, with or without the clock feature.
    """
    env = gym.make(env_id, evaluate=True)  # importing sb3_hrl registered the ids
    if env.observation_space != model.observation_space:
        # The zoo presets add the clock feature to the observation.
        env = TimeFeatureWrapper(env)
    if env.observation_space != model.observation_space:
        env.close()
        raise ValueError(f"The model was not trained on {env_id}: its observation space is {model.observation_space}.")
    return env


def _maze_axes(task: MazeSpec) -> tuple[Figure, Axes]:
    """A figure whose axes show every wall of the maze (grid cells and finer walls) in the task's frame."""
    fig = Figure(figsize=(6.4, 6.4))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    for wall in task.walls():
        width, height = wall.x_max - wall.x_min, wall.y_max - wall.y_min
        ax.add_patch(Rectangle((wall.x_min, wall.y_min), width, height, color="0.35", zorder=0))
    extent = task.extent()
    ax.set_xlim(extent.x_min, extent.x_max)
    ax.set_ylim(extent.y_min, extent.y_max)
    ax.set_aspect("equal")
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    return fig, ax


def _draw_landmarks(ax: Axes, model: HierarchicalTD3, size: float = 1.0, alpha: float = 1.0) -> None:
    """Scatter the graph's coverage and novelty landmarks (``size`` scales the markers)."""
    landmarks = model.landmark_graph.landmark_ag.cpu().numpy()
    novelty = novelty_mask(model).cpu().numpy()
    coverage_label, novelty_label = f"coverage ({(~novelty).sum()})", f"novelty ({novelty.sum()})"
    ax.scatter(*landmarks[~novelty].T, s=25 * size, c="tab:blue", marker="o", zorder=3, alpha=alpha, label=coverage_label)
    ax.scatter(*landmarks[novelty].T, s=40 * size, c="tab:orange", marker="^", zorder=3, alpha=alpha, label=novelty_label)


def _draw_goal(ax: Axes, goal: Sequence[float], success_radius: float) -> None:
    """The goal as a star inside the dashed circle of positions that count as reaching it."""
    ax.add_patch(Circle(goal, success_radius, fill=False, linestyle="--", color="tab:green", zorder=2))
    ax.scatter(*goal, s=260, c="tab:green", marker="*", zorder=5, label="goal")


def _save(fig: Figure, out_path: str | Path) -> Path:
    """Put the legend beside the axes and write the figure as a PNG."""
    fig.axes[0].legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize="small")
    out_path = Path(out_path)
    fig.savefig(out_path, dpi=120, bbox_inches="tight")
    return out_path


def plot_landmarks(
    model: HierarchicalTD3,
    env_id: str,
    out_path: str | Path,
    start: Sequence[float] | None = None,
    goal: Sequence[float] | None = None,
    seed: int = 0,
) -> Path:
    """Draw the maze, the landmarks, the surviving graph edges and the planned path, and save it as a PNG.

    :param model: A HIGL/ACLG model with a built landmark graph.
    :param env_id: The maze task the model was trained on (its walls, start and goal are drawn).
    :param out_path: Where the PNG goes.
    :param start: Start xy fed to the planner as the achieved goal; defaults to the reset's (the task start
        plus its start noise). The rest of the start observation always comes from the reset.
    :param goal: Goal xy; defaults to the task's evaluation goal.
    :param seed: Seed of the reset, which draws the start noise.
    :return: ``out_path``.
    :raises NoLandmarksError: When the model has no landmarks yet.
    :raises ValueError: When ``env_id`` is not a maze task or not the model's task (its observation space differs).
    """
    graph = _check_graph(model)
    task = maze_task(env_id, "landmark plots draw the landmarks over a maze's walls")
    goal = task.eval_goal if goal is None else goal
    env = model_env(model, env_id)
    reset_obs, _ = env.reset(seed=seed, options={"goal": goal})
    env.close()
    if start is not None:
        reset_obs["achieved_goal"] = np.asarray(start, dtype=np.float64)
    device = graph.landmark_ag.device
    obs, ag, goal_t = (
        th.as_tensor(reset_obs[key], dtype=graph.landmark_ag.dtype, device=device)
        for key in ("observation", "achieved_goal", "desired_goal")
    )
    args = (model.landmark_value, model.landmark_clip_value, model.landmark_goal_threshold)
    path = planned_path(graph, obs, ag, goal_t, *args)
    _, plan = graph.select(obs[None], ag[None], goal_t[None], *args)

    landmarks = graph.landmark_ag.cpu().numpy()
    fig, ax = _maze_axes(task)
    src, dst = th.isfinite(graph.edges).nonzero(as_tuple=True)
    segments = np.stack([landmarks[src.cpu().numpy()], landmarks[dst.cpu().numpy()]], axis=1)
    ax.add_collection(LineCollection(segments, colors="tab:gray", linewidths=0.5, alpha=0.25, zorder=1))
    _draw_landmarks(ax, model)
    route = np.concatenate([reset_obs["achieved_goal"][None], path.cpu().numpy(), np.asarray(goal)[None]])
    ax.plot(*route.T, color="tab:red", linewidth=2, marker="o", markersize=4, zorder=4, label="planned path")
    ax.scatter(*route[0], s=160, c="black", marker="s", zorder=5, label="start")
    _draw_goal(ax, goal, task.success_radius)
    ax.set_title(
        f"{env_id}: {graph.n_landmarks} landmarks, {path.shape[0]} on the path, "
        f"path value {float(plan.path_value):.2f}"
    )
    return _save(fig, out_path)


class Rollout(NamedTuple):
    """One deterministic episode of a model, in goal space.

    ``positions[0]`` is the achieved goal at the reset and ``positions[t]`` the one after step ``t``; the
    ``k``-th subgoal decision was taken at ``decision_steps[k]`` (an index into ``positions``), where the
    achieved goal was ``positions[decision_steps[k]]``, and pointed at ``targets[k]`` (``ag + sg`` for
    relative subgoals, ``sg`` for absolute ones).
    """

    positions: np.ndarray
    decision_steps: np.ndarray
    targets: np.ndarray
    goal: np.ndarray
    success: bool

    @property
    def decision_points(self) -> np.ndarray:
        """Where each subgoal was proposed [D, g]."""
        return self.positions[self.decision_steps]


def rollout_data(
    model: HierarchicalTD3, env_id: str, episodes: int = 1, seed: int = 0, goal: Sequence[float] | None = None
) -> list[Rollout]:
    """Run the model deterministically on the task's evaluation env and record where its subgoals pointed.

    A step is a decision when the policy's ``HierarchicalState.steps`` is 1 after ``predict``: the subgoal in
    the returned state was proposed then, from the achieved goal the step was chosen at.

    :param model: A HierarchicalTD3 trained on ``env_id`` (with the zoo's clock feature or without).
    :param env_id: A task of ``TASKS``.
    :param episodes: Episodes to run; only the first reset is seeded, so later ones draw new start noise.
    :param seed: Seed of the first reset.
    :param goal: The goal (in the units of ``reset(options={"goal": ...})``); defaults to the evaluation goal.
    :return: One :class:`Rollout` per episode.
    :raises ValueError: When ``episodes`` is below 1 or the model was not trained on ``env_id``.
    """
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}.")
    env = model_env(model, env_id)
    options = None if goal is None else {"goal": goal}
    rollouts = []
    for episode in range(episodes):
        obs, _ = env.reset(seed=seed if episode == 0 else None, options=options)
        positions, decision_steps, targets = [obs["achieved_goal"]], [], []
        state, episode_start, done, info = None, np.ones(1, dtype=bool), False, {}
        while not done:
            action, state = model.predict(obs, state=state, episode_start=episode_start, deterministic=True)
            if state.steps[0] == 1:
                decision_steps.append(len(positions) - 1)
                targets.append(model.subgoal_scheme.target(state.subgoal[0], state.achieved_goal[0]))
            obs, _, terminated, truncated, info = env.step(action)
            positions.append(obs["achieved_goal"])
            episode_start, done = np.zeros(1, dtype=bool), terminated or truncated
        success = bool(info.get("is_success", False))
        rollouts.append(Rollout(np.array(positions), np.array(decision_steps), np.array(targets), obs["desired_goal"], success))
    env.close()
    return rollouts


ROLLOUT_NEEDS_MAZE = "rollout pictures draw the trajectory over a maze's walls (the xy plane)"
EPISODE_COLOURS = ("tab:red", "tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:cyan")
"""One colour per episode, none of them the landmarks' blue and orange or the goal's green."""


def rollout_figure(model: HierarchicalTD3, env_id: str, rollouts: Sequence[Rollout]) -> Figure:
    """The maze with each rollout's trajectory, its subgoal targets joined to where they were proposed, the
    landmarks (when the model has a graph) and the goal.

    The subgoal targets of all rollouts are one scatter labelled ``"subgoal targets"``, one marker per
    decision; the axes grow past the maze to show targets the high level placed outside it.

    :raises ValueError: When ``env_id`` is not a maze task.
    """
    task = maze_task(env_id, ROLLOUT_NEEDS_MAZE)
    fig, ax = _maze_axes(task)
    if model.landmark_graph is not None and model.landmark_graph.n_landmarks > 0:
        _draw_landmarks(ax, model, size=0.6, alpha=0.6)
    colours = [EPISODE_COLOURS[i % len(EPISODE_COLOURS)] for i in range(len(rollouts))]
    for i, (rollout, colour) in enumerate(zip(rollouts, colours)):
        first = i == 0  # one legend entry per kind of mark, not per episode
        ax.plot(*rollout.positions.T, color=colour, linewidth=1.5, zorder=4, label="trajectory" if first else None)
        rays = np.stack([rollout.decision_points, rollout.targets], axis=1)
        ax.add_collection(LineCollection(rays, colors=colour, linewidths=0.8, linestyles="dotted", zorder=4))
        ax.scatter(*rollout.decision_points.T, s=12, c=colour, zorder=5, label="proposed at" if first else None)
        ax.scatter(*rollout.positions[0], s=160, c="black", marker="s", zorder=6, label="start" if first else None)
    targets = np.concatenate([rollout.targets for rollout in rollouts])
    target_colours = np.repeat(colours, [len(rollout.targets) for rollout in rollouts])
    ax.scatter(*targets.T, s=45, c=target_colours, marker="X", zorder=5, label="subgoal targets")
    for goal in np.unique([rollout.goal for rollout in rollouts], axis=0):
        _draw_goal(ax, goal, task.success_radius)
    points = np.concatenate([targets, *(rollout.positions for rollout in rollouts)])
    extent = task.extent()
    ax.set_xlim(min(extent.x_min, points[:, 0].min() - 0.5), max(extent.x_max, points[:, 0].max() + 0.5))
    ax.set_ylim(min(extent.y_min, points[:, 1].min() - 0.5), max(extent.y_max, points[:, 1].max() + 0.5))
    successes = sum(rollout.success for rollout in rollouts)
    steps = sum(len(rollout.positions) - 1 for rollout in rollouts)
    ax.set_title(f"{env_id}: {successes}/{len(rollouts)} episodes reached the goal, {steps} steps, {len(targets)} subgoals")
    return fig


def plot_rollout(
    model: HierarchicalTD3,
    env_id: str,
    out_path: str | Path,
    episodes: int = 1,
    seed: int = 0,
    goal: Sequence[float] | None = None,
) -> Path:
    """Run ``episodes`` deterministic episodes (see :func:`rollout_data`) and save their picture as a PNG.

    :raises ValueError: When ``env_id`` is not a maze task or not the model's task.
    """
    maze_task(env_id, ROLLOUT_NEEDS_MAZE)  # before the episodes are run
    fig = rollout_figure(model, env_id, rollout_data(model, env_id, episodes, seed, goal))
    return _save(fig, out_path)


def render_task(env_id: str, out_path: str | Path, size: int = 400, seed: int = 0) -> Path:
    """Render a task's scene after a reset offscreen with MuJoCo and save it as a PNG.

    The camera is the task's ``overview_camera`` (the whole maze, the arm and its table, the Fetch table), and
    the goal marker shows the reset's goal (a maze's evaluation goal).

    :param env_id: A task of ``TASKS``.
    :param out_path: Where the PNG goes.
    :param size: Width and height in pixels.
    :param seed: Seed of the reset.
    :return: ``out_path``.
    :raises RuntimeError: When MuJoCo cannot create an OpenGL context (set ``MUJOCO_GL``).
    """
    env: GoalTaskEnv = gym.make(env_id, evaluate=True).unwrapped
    env.reset(seed=seed)
    model = env.model
    model.vis.global_.offwidth = max(model.vis.global_.offwidth, size)
    model.vis.global_.offheight = max(model.vis.global_.offheight, size)
    try:
        renderer = mujoco.Renderer(model, size, size)
    except Exception as error:
        env.close()
        raise RuntimeError(
            f"MuJoCo could not create an offscreen OpenGL context ({error!r}): set MUJOCO_GL=egl (or osmesa) "
            "before Python starts, e.g. MUJOCO_GL=egl python -m sb3_hrl.plot task ..."
        ) from error
    try:
        renderer.update_scene(env.data, camera=env.overview_camera())
        pixels = renderer.render()
    finally:
        renderer.close()
        env.close()
    out_path = Path(out_path)
    imsave(out_path, pixels)
    return out_path


def main(argv: Sequence[str] | None = None) -> None:
    """Command-line entry: ``python -m sb3_hrl.plot {landmarks,rollout,task} ...``."""
    parser = argparse.ArgumentParser(prog="python -m sb3_hrl.plot", description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="command", required=True)
    of_a_model = argparse.ArgumentParser(add_help=False)  # what the pictures of a trained model share
    of_a_model.add_argument("--model", required=True, type=Path, help="model saved by HierarchicalTD3.save")
    of_a_model.add_argument("--env", required=True, choices=sorted(TASKS), help="maze task the model was trained on")
    of_a_model.add_argument("--out", required=True, type=Path, help="PNG to write")
    of_a_model.add_argument("--goal", nargs=2, type=float, metavar=("X", "Y"), help="goal xy (default: eval goal)")
    of_a_model.add_argument("--seed", type=int, default=0, help="seed of the (first) env reset, which draws the start noise")
    of_a_model.add_argument("--device", default="auto", help="torch device to load the model on")
    landmarks = commands.add_parser(
        "landmarks", parents=[of_a_model], help="maze, landmark graph and planned path of a HIGL/ACLG model"
    )
    landmarks.add_argument("--start", nargs=2, type=float, metavar=("X", "Y"), help="start xy (default: task start)")
    landmarks.add_argument("--replay-buffer", type=Path, help="saved replay buffer to rebuild the landmarks from")
    rollout = commands.add_parser(
        "rollout", parents=[of_a_model], help="maze, trajectory, subgoal targets, landmarks and goal of episodes"
    )
    rollout.add_argument("--episodes", type=int, default=1, help="deterministic episodes to draw")
    task = commands.add_parser("task", help="image of a task's scene, rendered offscreen with MuJoCo")
    task.add_argument("--env", required=True, choices=sorted(TASKS), help="task to render")
    task.add_argument("--out", required=True, type=Path, help="PNG to write")
    task.add_argument("--size", type=int, default=400, help="width and height in pixels")
    task.add_argument("--seed", type=int, default=0, help="seed of the env reset")
    args = parser.parse_args(argv)

    if args.command == "task":
        try:
            out = render_task(args.env, args.out, args.size, args.seed)
        except RuntimeError as error:
            parser.exit(1, f"error: {error}\n")
        print(out)
        return
    model = HierarchicalTD3.load(args.model, device=args.device)
    try:
        if args.command == "rollout":
            out = plot_rollout(model, args.env, args.out, args.episodes, args.seed, args.goal)
        else:
            if args.replay_buffer is not None:
                rebuild_landmarks(model, args.replay_buffer)
            out = plot_landmarks(model, args.env, args.out, args.start, args.goal, args.seed)
    except (NoLandmarksError, ValueError) as error:
        parser.exit(1, f"error: {error}\n")
    print(out)


if __name__ == "__main__":
    main()
