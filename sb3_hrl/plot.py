"""Figures of the tasks and of trained models, drawn in the paper's frame of their task.

``python -m sb3_hrl.plot landmarks --model MODEL.zip --env PointMazeU-v0 --out landmarks.png`` draws the maze,
the landmark graph of a HIGL/ACLG model and the path its planner would follow from the start to the goal.
``MUJOCO_GL=egl python -m sb3_hrl.plot task --env AntMazeW-v0 --out AntMazeW-v0.png`` renders a task's scene
offscreen with MuJoCo (``MUJOCO_GL`` picks the OpenGL backend: ``egl`` or ``osmesa`` without a display).
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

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
from sb3_contrib.common.wrappers import TimeFeatureWrapper
from stable_baselines3.common.logger import Logger

from sb3_hrl.envs.base import GoalTaskEnv
from sb3_hrl.envs.tasks import TASKS, MazeSpec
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


def _draw_walls(ax: Axes, task: MazeSpec) -> None:
    """Fill every wall of the maze (grid cells and finer walls) in the task's frame."""
    for wall in task.walls():
        width, height = wall.x_max - wall.x_min, wall.y_max - wall.y_min
        ax.add_patch(Rectangle((wall.x_min, wall.y_min), width, height, color="0.35", zorder=0))
    extent = task.extent()
    ax.set_xlim(extent.x_min, extent.x_max)
    ax.set_ylim(extent.y_min, extent.y_max)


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
    task = TASKS[env_id].env
    if not isinstance(task, MazeSpec):
        raise ValueError(f"{env_id} is not a maze task: landmark plots draw the landmarks over a maze's walls.")
    goal = task.eval_goal if goal is None else goal
    env = gym.make(env_id, evaluate=True)  # importing sb3_hrl registered the ids
    if env.observation_space != model.observation_space:
        # The zoo presets add sb3-contrib's clock feature to the observation.
        env = TimeFeatureWrapper(env)
    if env.observation_space != model.observation_space:
        env.close()
        raise ValueError(f"The model was not trained on {env_id}: its observation space is {model.observation_space}.")
    reset_obs, _ = env.reset(seed=seed, options={"goal": goal})
    env.close()
    if start is not None:
        reset_obs["achieved_goal"] = np.asarray(start, dtype=np.float64)
    device = graph.landmark_ag.device
    obs, ag, goal_t = (
        th.as_tensor(reset_obs[key], dtype=graph.landmark_ag.dtype, device=device)
        for key in ("observation", "achieved_goal", "desired_goal")
    )
    args = (model.low_level_value, model.landmark_clip_value, model.landmark_goal_threshold)
    path = planned_path(graph, obs, ag, goal_t, *args)
    _, plan = graph.select(obs[None], ag[None], goal_t[None], *args)

    landmarks = graph.landmark_ag.cpu().numpy()
    novelty = novelty_mask(model).cpu().numpy()
    fig = Figure(figsize=(6.4, 6.4))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    _draw_walls(ax, task)
    src, dst = th.isfinite(graph.edges).nonzero(as_tuple=True)
    segments = np.stack([landmarks[src.cpu().numpy()], landmarks[dst.cpu().numpy()]], axis=1)
    ax.add_collection(LineCollection(segments, colors="tab:gray", linewidths=0.5, alpha=0.25, zorder=1))
    ax.scatter(*landmarks[~novelty].T, s=25, c="tab:blue", marker="o", zorder=3, label=f"coverage ({(~novelty).sum()})")
    ax.scatter(*landmarks[novelty].T, s=40, c="tab:orange", marker="^", zorder=3, label=f"novelty ({novelty.sum()})")
    route = np.concatenate([reset_obs["achieved_goal"][None], path.cpu().numpy(), np.asarray(goal)[None]])
    ax.plot(*route.T, color="tab:red", linewidth=2, marker="o", markersize=4, zorder=4, label="planned path")
    ax.add_patch(Circle(goal, task.success_radius, fill=False, linestyle="--", color="tab:green", zorder=2))
    ax.scatter(*route[0], s=160, c="black", marker="s", zorder=5, label="start")
    ax.scatter(*route[-1], s=260, c="tab:green", marker="*", zorder=5, label="goal")
    ax.set_aspect("equal")
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_title(
        f"{env_id}: {graph.n_landmarks} landmarks, {path.shape[0]} on the path, "
        f"path value {float(plan.path_value):.2f}"
    )
    ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize="small")
    out_path = Path(out_path)
    fig.savefig(out_path, dpi=120, bbox_inches="tight")
    return out_path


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
    """Command-line entry: ``python -m sb3_hrl.plot {landmarks,task} ...``."""
    parser = argparse.ArgumentParser(prog="python -m sb3_hrl.plot", description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="command", required=True)
    landmarks = commands.add_parser("landmarks", help="maze, landmark graph and planned path of a HIGL/ACLG model")
    landmarks.add_argument("--model", required=True, type=Path, help="model saved by HierarchicalTD3.save")
    landmarks.add_argument("--env", required=True, choices=sorted(TASKS), help="task the model was trained on")
    landmarks.add_argument("--out", required=True, type=Path, help="PNG to write")
    landmarks.add_argument("--start", nargs=2, type=float, metavar=("X", "Y"), help="start xy (default: task start)")
    landmarks.add_argument("--goal", nargs=2, type=float, metavar=("X", "Y"), help="goal xy (default: eval goal)")
    landmarks.add_argument("--seed", type=int, default=0, help="seed of the env reset (start noise)")
    landmarks.add_argument("--replay-buffer", type=Path, help="saved replay buffer to rebuild the landmarks from")
    landmarks.add_argument("--device", default="auto", help="torch device to load the model on")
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
        if args.replay_buffer is not None:
            rebuild_landmarks(model, args.replay_buffer)
        out = plot_landmarks(model, args.env, args.out, args.start, args.goal, args.seed)
    except (NoLandmarksError, ValueError) as error:
        parser.exit(1, f"error: {error}\n")
    print(out)


if __name__ == "__main__":
    main()
