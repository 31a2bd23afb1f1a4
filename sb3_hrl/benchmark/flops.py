"""The arithmetic floor of an env step: the floating-point operations a configuration's settings require.

Counting model (everything per env step, one env):

- A dense layer costs ``2 * in * out`` FLOPs per sample (one multiply and one add per weight), so an MLP's
  forward pass costs ``F = 2 * sum(in * out)`` over its layers. Biases, activations, losses, Adam steps and
  Polyak averaging are left out: they are O(parameters) or O(width) per update, a few percent here.
- Backward through a network that is being trained (gradients for weights and inputs): ``2F``.
- Backward through a network that only passes the gradient on to its input (a critic judging an actor, the
  dynamics model inside the planning loss, an ``autograd.grad`` w.r.t. an input): ``F``.
- A gradient penalty on ``||grad_a Q||`` trained into Q (double backprop): ``6F`` = forward ``F``, the input
  gradient built with ``create_graph`` ``F``, then the backward of both graphs, weights included, ``2 * 2F``.
- A low-level value ``V(s, g) = min_i Q_i(s, g, pi(s, g))`` (landmark planning): actor plus twin-critic forwards.
- The dynamics ensemble routes each sample to one member, so a prediction costs one member's ``F``; training
  shows every training row to every member.
- Max-plus path closures count 2 FLOPs (an add and a max) per element operation.

The floor is these FLOPs divided by the peak matmul rate measured on the machine (:func:`matmul_rate`): what
the step would cost if every FLOP ran at the speed of a well-shaped matmul. Small-batch updates, Python and
launch overheads, memory traffic and the env's physics are what a measured step spends above it.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any

import torch as th


def mlp_flops(sizes: Sequence[int]) -> int:
    """Forward FLOPs of one sample through a dense MLP with these layer widths (input first, output last)."""
    return 2 * sum(a * b for a, b in zip(sizes[:-1], sizes[1:]))


def td3_update_flops(actor: int, critic: int, batch: int, n_critics: int, actor_updates: float) -> float:
    """One TD3 critic update and ``actor_updates`` actor updates on ``batch`` samples.

    Target: target actor and target critics forward; critic update: each critic forward and backward;
    actor update: actor forward and backward, Q1 forward and input-gradient backward.

    :param actor: Forward FLOPs of the actor per sample.
    :param critic: Forward FLOPs of one critic per sample.
    """
    target = actor + n_critics * critic
    critic_update = n_critics * 3 * critic
    actor_update = 3 * actor + 2 * critic
    return batch * (target + critic_update + actor_updates * actor_update)


def td3_step_flops(
    input_dim: int,
    action_dim: int,
    net_arch: Sequence[int] = (400, 300),
    n_critics: int = 2,
    batch_size: int = 256,
    policy_delay: int = 2,
    train_freq: int = 1,
    gradient_steps: int = 1,
) -> dict[str, float]:
    """FLOPs per env step of SB3's ``TD3`` (defaults: SB3's), by component.

    :param input_dim: Size of the flattened observation (for ``MultiInputPolicy``: all Dict entries).
    """
    actor = mlp_flops([input_dim, *net_arch, action_dim])
    critic = mlp_flops([input_dim + action_dim, *net_arch, 1])
    updates = gradient_steps / train_freq
    return {"act": actor, "update": updates * td3_update_flops(actor, critic, batch_size, n_critics, 1 / policy_delay)}


def hierarchical_step_flops(
    obs_dim: int,
    goal_dim: int,
    action_dim: int,
    *,
    net_arch: Sequence[int] | dict[str, Sequence[int]] = (300, 300),
    n_critics: int = 2,
    batch_size: int = 128,
    high_batch_size: int = 128,
    train_freq: int = 1,
    gradient_steps: int = 1,
    policy_delay: int = 1,
    high_train_freq: int = 10,
    high_policy_delay: int = 1,
    subgoal_freq: int = 10,
    correction: str = "hiro",
    n_correction_candidates: int = 10,
    adjacency_coef: float = 0.0,
    adjacency_train_freq: int = 50_000,
    adjacency_epochs: int = 25,
    adjacency_pairs_per_epoch: int = 8192,
    landmark_loss: str | None = None,
    n_coverage_landmarks: int = 60,
    n_novelty_landmarks: int = 60,
    landmark_batch_size: int | None = None,
    landmark_refresh_freq: int = 10,
    landmark_initial_samples: int = 1000,
    rnd_batch_size: int = 128,
    gradient_penalty_coef: float = 0.0,
    gradient_penalty_freq: int = 5,
    gradient_penalty_probes: int = 16,
    critic_updates_per_step: int = 5,
    rollout_planning_coef: float = 0.0,
    rollout_planning_freq: int = 10,
    planning_goals_per_state: int = 10,
    planning_subgoals_per_goal: int = 10,
    dynamics_kwargs: dict[str, Any] | None = None,
    dynamics_train_freq: int = 2000,
    dynamics_rows: int = 60_000,
) -> dict[str, float]:
    """FLOPs per env step of ``HierarchicalTD3`` with every configured feature switched on, by component.

    Arguments carry ``HierarchicalTD3``'s names and defaults (the paper's settings), plus: ``obs_dim``,
    ``goal_dim``, ``action_dim`` (the env's observation, goal and action sizes); ``rnd_batch_size`` (the
    ``LandmarkGraphCallback``'s); ``planning_goals_per_state`` x ``planning_subgoals_per_goal`` (rows of the
    planning loss per high-level sample: 128 x 10 x 10 = 12,800); ``dynamics_rows`` (rows of a full
    dynamics training round: the latest 10,000 plus 50,000 drawn, once the data has grown that large).
    The landmark counts are those of a full graph. ``"dynamics_training"`` is the amortised cost of the model's
    training rounds at ``dynamics_rows``, up to ``max_epochs`` epochs or ``max_updates`` minibatches each, whichever
    is less (early stopping may end a round sooner).
    """
    arch = net_arch if isinstance(net_arch, dict) else {"high": net_arch, "low": net_arch}
    low_in, high_in = obs_dim + goal_dim, obs_dim + 2 * goal_dim
    low_actor = mlp_flops([low_in, *arch["low"], action_dim])
    low_critic = mlp_flops([low_in + action_dim, *arch["low"], 1])
    high_actor = mlp_flops([high_in, *arch["high"], goal_dim])
    high_critic = mlp_flops([high_in + goal_dim, *arch["high"], 1])
    low_value = low_actor + n_critics * low_critic
    dyn = {
        "n_members": 5, "hidden_size": 256, "max_epochs": 50, "max_updates": 1000, "batch_size": 512, "holdout_fraction": 0.2,
        **(dynamics_kwargs or {}),
    }  # fmt: skip
    state_dim = obs_dim + goal_dim
    dynamics = mlp_flops([state_dim + action_dim, dyn["hidden_size"], dyn["hidden_size"], 2 * state_dim])
    psi = mlp_flops([goal_dim, 128, 128, 128, 32])  # the adjacency network
    rnd = mlp_flops([obs_dim, 128, 128, 128])  # RND predictor and target
    n_landmarks = n_coverage_landmarks + n_novelty_landmarks
    uses_adjacency = adjacency_coef > 0 or landmark_loss == "higl"
    gradient_penalty_on = gradient_penalty_coef > 0

    low_updates = gradient_steps / train_freq
    critic_updates = low_updates * (critic_updates_per_step if gradient_penalty_on else 1)
    actor_updates = low_updates / policy_delay
    high_updates = 1 / high_train_freq
    high_actor_updates = high_updates / high_policy_delay

    flops = {
        "act": low_actor + high_actor / subgoal_freq,
        "low_critic": critic_updates * batch_size * (low_value + n_critics * 3 * low_critic),
        "low_actor": actor_updates * batch_size * (3 * low_actor + 2 * low_critic),
        "high_update": high_updates
        * td3_update_flops(high_actor, high_critic, high_batch_size, n_critics, 1 / high_policy_delay),
    }
    candidates = n_correction_candidates + 2  # the original subgoal, the achieved one, the Gaussian draws
    per_segment = {
        "none": 0,
        "hac": 0,
        "hiro": candidates * subgoal_freq * low_actor,
        "model": candidates * subgoal_freq * (low_actor + dynamics),
        "foresight": subgoal_freq * (low_actor + dynamics),
    }
    if correction not in per_segment:
        raise ValueError(f"No FLOP model for correction={correction!r}: use one of {tuple(per_segment)}.")
    flops["correction"] = high_updates * high_batch_size * per_segment[correction]
    if adjacency_coef > 0:  # psi(ag) and psi(ag + sg) forward, input gradient back to the actor
        flops["adjacency_constraint"] = high_actor_updates * high_batch_size * 3 * psi
    if uses_adjacency:
        flops["adjacency_refit"] = adjacency_epochs * adjacency_pairs_per_epoch * 2 * 3 * psi / adjacency_train_freq
    if landmark_loss is not None and n_landmarks > 0:
        k = landmark_batch_size or high_batch_size
        # V(current -> goal), V(landmark -> goal) and V(current -> landmark) per sample; best path over L x L x k.
        selection = k * (2 * n_landmarks + 1) * low_value + 2 * n_landmarks**2 * k
        if landmark_loss == "higl":
            selection += k * 3 * psi
        flops["landmark_selection"] = high_actor_updates * selection
        farthest_point = n_coverage_landmarks * landmark_initial_samples * 3 * goal_dim
        refresh = n_landmarks**2 * low_value + 2 * n_landmarks**3 + farthest_point
        flops["landmark_refresh"] = refresh / landmark_refresh_freq
        # One predictor step (target forward, predictor forward and backward) per env step; each visited state
        # scored once (both networks forward) at its episode's end.
        flops["rnd"] = rnd_batch_size * 4 * rnd + 2 * rnd
    if gradient_penalty_on:
        probes = batch_size * gradient_penalty_probes
        # Double backprop through every critic; the reward's Lipschitz estimate: dynamics forward + input gradient.
        per_penalty = probes * (n_critics * 6 * low_critic + 2 * dynamics)
        flops["gradient_penalty"] = critic_updates / gradient_penalty_freq * per_penalty
    if rollout_planning_coef > 0:
        pairs = high_batch_size * planning_goals_per_state
        rows = pairs * planning_subgoals_per_goal
        # pi_hi(s, g) once per (state, goal) pair without gradient; per row: low actor trained, dynamics and
        # pi_hi(s', g) passing the gradient, two evaluations of the high twin critic passing it.
        per_row = 3 * low_actor + 2 * dynamics + 2 * high_actor + 2 * n_critics * 2 * high_critic
        per_planning = pairs * high_actor + rows * per_row
        flops["rollout_planning"] = actor_updates / rollout_planning_freq * per_planning
    if correction in ("model", "foresight") or gradient_penalty_on or rollout_planning_coef > 0:
        train_rows = dynamics_rows * (1 - dyn["holdout_fraction"])
        rows_per_round = dyn["max_epochs"] * train_rows
        if dyn["max_updates"] is not None:
            rows_per_round = min(rows_per_round, dyn["max_updates"] * dyn["batch_size"])
        per_round = rows_per_round * dyn["n_members"] * 3 * dynamics
        flops["dynamics_training"] = per_round / dynamics_train_freq
    return flops


def seconds_per_call(call: Callable[[], Any], device: th.device, min_seconds: float, calls_per_round: int) -> float:
    """Mean wall time of ``call()`` over rounds of ``calls_per_round`` calls for at least ``min_seconds``, after a
    warm-up round; on CUDA each round ends with a synchronize, so the device's work is counted."""

    def sync() -> None:
        if device.type == "cuda":
            th.cuda.synchronize(device)

    for _ in range(calls_per_round):
        call()
    sync()
    calls, start = 0, time.perf_counter()
    while True:
        for _ in range(calls_per_round):
            call()
        calls += calls_per_round
        sync()
        elapsed = time.perf_counter() - start
        if elapsed >= min_seconds:
            return elapsed / calls


def matmul_rate(
    rows: int = 2048, inner: int = 300, cols: int = 300, device: th.device | str = "cpu", min_seconds: float = 0.3
) -> float:
    """FLOP/s of a float32 ``[rows, inner] @ [inner, cols]`` matmul on ``device`` with the current torch threads.

    The default shape is the 2048-sample gradient penalty through a 300-wide layer, the best-shaped matmul
    of the paper's settings, so the rate is close to the machine's peak for these networks.
    """
    device = th.device(device)
    a = th.full((rows, inner), 0.5, device=device)
    b = th.full((inner, cols), 0.5, device=device)
    out = th.empty((rows, cols), device=device)
    return 2 * rows * inner * cols / seconds_per_call(lambda: th.mm(a, b, out=out), device, min_seconds, 10)
