"""Relabeling of high-level transitions: which subgoal a stored segment is replayed with.

A stored segment was produced by an older low-level policy, so its subgoal no longer explains the
low-level actions that followed it. The corrections here, selected by ``CORRECTIONS[name]``, are:

- ``"hiro"`` (Nachum et al. 2018): the candidate under which the *current* low-level policy is most likely
  to have produced the stored actions, evaluated on the stored states;
- ``"model"`` (GCMR): the same score, evaluated along a rollout of the current low-level policy through the
  dynamics model, blended toward the stored states;
- ``"hac"`` (hindsight, HAC): the subgoal the segment actually achieved;
- ``"foresight"`` (MapGo's foresight goal inference): the subgoal the current low-level policy would achieve
  under the stored subgoal, predicted by a model rollout;
- ``"none"``.

``soft_relabel`` (GCMR) then moves the stored subgoal only part of the way toward the relabeled one.
Candidates, rollouts and scores are computed for the whole batch in one tensor program; the only loop is
over the c time steps of a rollout.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import torch as th

from sb3_hrl.buffers import SegmentBatch
from sb3_hrl.dynamics import DynamicsEnsemble
from sb3_hrl.goals import SubgoalScheme

LowActor = Callable[[th.Tensor, th.Tensor], th.Tensor]
"""(observation, low-level goal) -> normalised action in [-1, 1]."""

ACTOR_CHUNK_ROWS = 2048
"""HIRO's batch x candidates x c rows (15,360 for 128 x 12 x 10) go through the actor in chunks of this many,
whose activations stay in cache: 1.4-1.7x faster on a 2-core CPU than one call."""


def correction_candidates(
    batch: SegmentBatch, scheme: SubgoalScheme, n_random: int, generator: th.Generator
) -> th.Tensor:
    """HIRO's candidate set, shape [batch, n_random + 2, goal_dim].

    Index 0 is the original subgoal, index 1 the subgoal the segment actually achieved, the rest Gaussian
    draws around the achieved one with std 0.5 x the subgoal range (half-width), all clipped to the range.
    """
    original = batch.subgoal
    achieved = scheme.clip(scheme.hindsight_subgoal(batch.achieved_goal, batch.next_achieved_goal))
    low, high = scheme.bounds(original.device)
    std = 0.5 * (high - low) / 2
    noise = th.randn((original.shape[0], n_random, original.shape[1]), generator=generator, device=generator.device)
    random = scheme.clip(achieved[:, None, :] + std * noise.to(original.device))
    return th.cat([original[:, None, :], achieved[:, None, :], random], dim=1)


def action_log_likelihood(batch: SegmentBatch, candidates: th.Tensor, scheme: SubgoalScheme, low_actor: LowActor) -> th.Tensor:
    """Gaussian log-likelihood (up to a constant) of the stored actions under each candidate, [batch, K].

    For candidate sg the low level at step t+j is conditioned on the displacement from ag_{t+j} to the
    candidate's target, exactly as it would have been during collection. Steps past the end of a
    truncated segment are masked out.
    """
    n, k, g = candidates.shape
    c = batch.actions.shape[1]
    target = scheme.target(candidates, batch.achieved_goal[:, None, :])  # [n, k, g]
    ag = batch.achieved_goals[:, None, :c, :]  # [n, 1, c, g]
    goal_seq = target[:, :, None, :] - ag  # SubgoalScheme.low_level_goal along the segment, both schemes
    obs = batch.observations[:, None, :c, :].expand(n, k, c, batch.observations.shape[-1])
    rows = zip(obs.reshape(n * k * c, -1).split(ACTOR_CHUNK_ROWS), goal_seq.reshape(n * k * c, g).split(ACTOR_CHUNK_ROWS))
    predicted = th.cat([low_actor(*chunk) for chunk in rows]).reshape(n, k, c, -1)
    sq_err = (predicted - batch.actions[:, None]).pow(2).sum(-1)  # [n, k, c]
    return -0.5 * (sq_err * batch.valid_steps[:, None, :]).sum(-1)


@dataclass
class RelabelContext:
    """What a correction may use besides the batch.

    :param scheme: The subgoal scheme.
    :param low_actor: The current deterministic low-level policy.
    :param generator: Source of every random draw.
    :param n_random: Gaussian candidates of the HIRO-style corrections.
    :param dynamics: The dynamics model, or ``None`` when no component uses one.
    :param rho: Base of the blend of a model rollout toward the stored states (``model_correction_rho``).
    """

    scheme: SubgoalScheme
    low_actor: LowActor
    generator: th.Generator
    n_random: int = 10
    dynamics: DynamicsEnsemble | None = None
    rho: float = 0.95

    @property
    def model_ready(self) -> bool:
        return self.dynamics is not None and self.dynamics.is_trained


@dataclass
class Rollout:
    """A low-level rollout through the model: the policy's actions [N, c, act] and achieved goals [N, c+1, g]."""

    actions: th.Tensor
    achieved_goals: th.Tensor


def model_rollout(
    observation: th.Tensor,
    achieved_goal: th.Tensor,
    target: th.Tensor,
    steps: int,
    low_actor: LowActor,
    dynamics: DynamicsEnsemble,
    generator: th.Generator,
    real_observations: th.Tensor | None = None,
    real_achieved_goals: th.Tensor | None = None,
    rho: float = 0.0,
) -> Rollout:
    """Roll the low-level policy toward the fixed goal-space point ``target`` for ``steps`` steps.

    Starts at the given real state. After the j-th model step (j = 1, 2, ...) the predicted state is blended
    toward the stored one, s_hat = (1 - rho^j) * model + rho^j * s_real: rho = 1 replays the stored states,
    rho = 0 is a pure model rollout. (The paper writes the weight as rho^(i-t) for the state s_hat_(i+1), which
    would discard the first model step entirely; the reference code uses rho^(i-t+1), as here.) Targets are
    fixed points, so relative subgoals evolve by h along the rollout: the low level sees target - ag_hat.

    :param observation: Start observations [N, obs].
    :param achieved_goal: Start achieved goals [N, g].
    :param target: Goal-space point each rollout aims at [N, g].
    :param steps: Number of low-level steps c.
    :param real_observations: Stored observations after each step [N, steps, obs] (needed when rho > 0).
    :param real_achieved_goals: Stored achieved goals after each step [N, steps, g] (needed when rho > 0).
    :raises FloatingPointError: when the model predicts a non-finite state.
    """
    obs_dim = observation.shape[-1]
    obs, ag = observation, achieved_goal
    actions, goals = [], [ag]
    for j in range(steps):
        action = low_actor(obs, target - ag)
        actions.append(action)
        state = dynamics.predict(th.cat([obs, ag], dim=-1), action, generator)
        if rho > 0:
            weight = rho ** (j + 1)
            real = th.cat([real_observations[:, j], real_achieved_goals[:, j]], dim=-1)
            state = (1.0 - weight) * state + weight * real
        obs, ag = state[:, :obs_dim], state[:, obs_dim:]
        goals.append(ag)
    rollout = Rollout(th.stack(actions, dim=1), th.stack(goals, dim=1))
    if not bool(th.isfinite(rollout.achieved_goals).all()):
        raise FloatingPointError(
            "The dynamics model predicted a non-finite state in a relabeling rollout; the batch was not used. "
            "Check the observations for extreme values or retrain the model."
        )
    return rollout


def model_action_log_likelihood(batch: SegmentBatch, candidates: th.Tensor, ctx: RelabelContext) -> th.Tensor:
    """GCMR's score [batch, K]: the stored actions' log-likelihood along blended model rollouts, one per candidate."""
    n, k, g = candidates.shape
    c = batch.actions.shape[1]

    def per_candidate(x: th.Tensor) -> th.Tensor:
        return x[:, None].expand(n, k, *x.shape[1:]).reshape(n * k, *x.shape[1:])

    target = ctx.scheme.target(candidates, batch.achieved_goal[:, None, :]).reshape(n * k, g)
    rollout = model_rollout(
        per_candidate(batch.observation),
        per_candidate(batch.achieved_goal),
        target,
        c,
        ctx.low_actor,
        ctx.dynamics,
        ctx.generator,
        real_observations=per_candidate(batch.observations[:, 1:]),
        real_achieved_goals=per_candidate(batch.achieved_goals[:, 1:]),
        rho=ctx.rho,
    )
    sq_err = (rollout.actions.reshape(n, k, c, -1) - batch.actions[:, None]).pow(2).sum(-1)
    return -0.5 * (sq_err * batch.valid_steps[:, None, :]).sum(-1)


def hiro_action_log_likelihood(batch: SegmentBatch, candidates: th.Tensor, ctx: RelabelContext) -> th.Tensor:
    """HIRO's score [batch, K], on the stored states."""
    return action_log_likelihood(batch, candidates, ctx.scheme, ctx.low_actor)


def _best_candidate(
    batch: SegmentBatch, ctx: RelabelContext, score: Callable[[SegmentBatch, th.Tensor, RelabelContext], th.Tensor]
) -> th.Tensor:
    candidates = correction_candidates(batch, ctx.scheme, ctx.n_random, ctx.generator)
    best = score(batch, candidates, ctx).argmax(dim=1)
    return candidates[th.arange(candidates.shape[0], device=best.device), best]


def relabel_none(batch: SegmentBatch, ctx: RelabelContext) -> th.Tensor:
    return batch.subgoal


def relabel_hiro(batch: SegmentBatch, ctx: RelabelContext) -> th.Tensor:
    return _best_candidate(batch, ctx, hiro_action_log_likelihood)


def relabel_model(batch: SegmentBatch, ctx: RelabelContext) -> th.Tensor:
    """GCMR's model-based correction; plain HIRO until the dynamics model has been trained once."""
    if not ctx.model_ready:
        return relabel_hiro(batch, ctx)
    return _best_candidate(batch, ctx, model_action_log_likelihood)


def relabel_hac(batch: SegmentBatch, ctx: RelabelContext) -> th.Tensor:
    """Hindsight: ag_(t+c) - ag_t (relative) or ag_(t+c) (absolute), clipped to the subgoal range."""
    return ctx.scheme.clip(ctx.scheme.hindsight_subgoal(batch.achieved_goal, batch.next_achieved_goal))


def relabel_foresight(batch: SegmentBatch, ctx: RelabelContext) -> th.Tensor:
    """Foresight: what the current low level would achieve under the stored subgoal, by a pure model rollout
    over the segment's length; hindsight (``"hac"``) until the model has been trained once."""
    if not ctx.model_ready:
        return relabel_hac(batch, ctx)
    target = ctx.scheme.target(batch.subgoal, batch.achieved_goal)
    rollout = model_rollout(
        batch.observation, batch.achieved_goal, target, batch.actions.shape[1], ctx.low_actor, ctx.dynamics, ctx.generator
    )
    final = rollout.achieved_goals[th.arange(target.shape[0], device=target.device), batch.length]
    return ctx.scheme.clip(ctx.scheme.hindsight_subgoal(batch.achieved_goal, final))


CORRECTIONS: dict[str, Callable[[SegmentBatch, RelabelContext], th.Tensor]] = {
    "none": relabel_none,
    "hiro": relabel_hiro,
    "model": relabel_model,
    "hac": relabel_hac,
    "foresight": relabel_foresight,
}
MODEL_CORRECTIONS = ("model", "foresight")
"""Corrections that need the dynamics model."""

SOFT_RELABEL_NORMS = ("sample", "batch")


def soft_relabel(
    original: th.Tensor, relabeled: th.Tensor, shift: float, scheme: SubgoalScheme, norm: str = "sample"
) -> th.Tensor:
    """GCMR's soft relabeling: move each subgoal by ``shift`` toward its relabeled value instead of replacing it.

    ``norm="sample"`` is the paper's sg + delta * D / ||D|| per sample, stopping at the relabeled value when
    it is nearer than ``shift`` (overshooting it would leave the segment's evidence behind; with the paper's
    delta = 20 on a +-10 range nearly every subgoal then reaches its relabeled value). ``norm="batch"`` is the
    reference code's: D divided by the Frobenius norm of the whole batch's D, so the shifts of all samples
    together have norm ``shift`` (each moves about shift / sqrt(batch) when all change alike); the paper's
    delta values were tuned with this one. ``shift = 0`` keeps the hard relabel. Results are clipped.
    """
    if norm not in SOFT_RELABEL_NORMS:
        raise ValueError(f"Unknown soft_relabel_norm={norm!r}: use one of {SOFT_RELABEL_NORMS}.")
    if shift == 0:
        return relabeled
    delta = relabeled - original
    if norm == "sample":
        distance = th.linalg.vector_norm(delta, dim=-1, keepdim=True)
        step = distance.clamp(max=shift) / distance.clamp_min(1e-12)
        return scheme.clip(original + step * delta)
    return scheme.clip(original + shift * delta / (th.linalg.vector_norm(delta) + 1e-7))
