"""``python -m sb3_hrl.benchmark estimates``: what each of GCMR's sample sizes keeps when it is made smaller, measured on
a run's own data before any training with it.

GCMR's terms are Monte-Carlo estimates whose sample sizes come from the authors' code: 16 probe actions per critic
state for the gradient penalty (2,048 rows), 10 goals x 10 subgoals per state for the planning term (12,800 rows),
5 critic updates per env step while the penalty is on, 10 Gaussian candidates for the model-based correction. The
command loads a run's model and replay buffer into a GCMR model of the same task (``--method``; the two levels'
networks and optimisers come from the run, which may be an ACLG run), with a dynamics model fitted to that buffer
(``python -m sb3_hrl.benchmark refit --save-dynamics``), and compares each term at reduced sizes against its full
size on the same fixed batches:

- ``penalty``: the bound's L_r, the penalty and its gradient in the low-level critic (alone, and with the TD loss's,
  as the critic's update sees it) at each ``--probes``;
- ``planning``: the planning gradient in the low-level actor (alone, and with the actor's own gradient, as the
  actor's update sees it) at each ``--planning-rows`` (goals x subgoals per state), and the gradient that a window of
  50 actor updates accumulates at a lower ``rollout_planning_freq``;
- ``critic_updates``: ``--critic-steps`` env steps of low-level training from the run's weights with 5, 2 or 1 critic
  updates per step (the penalty once per step in each, and a control without it), then the TD error, the critic's
  drift and the penalty on held-out rows;
- ``correction``: the soft-relabelled subgoals at each ``--candidates``.

A gradient estimate is judged by the variance a smaller sample adds to it. ``noise_ratio`` is the mean squared
distance of the reduced estimate from the full size's (the mean of ``--reference-draws`` draws on the same batch)
over the mean squared distance between the full size's estimates of different batches, the variance that
minibatch sampling already puts into every update: at 1 the reduction doubles the term's variance, as halving
its batch would. Scalars are given as the median ratio to the full size's, beside the full size's own
coefficient of variation from batch to batch. It writes ``<out>.json`` (command,
settings, machine, every table) and prints the tables.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import torch as th
from torch import nn

from sb3_hrl import gcmr
from sb3_hrl.benchmark import saved_file
from sb3_hrl.benchmark.speed import machine
from sb3_hrl.buffers import SegmentBatch, StepBatch
from sb3_hrl.hier_td3 import HierarchicalTD3
from sb3_hrl.hier_td3.hier_td3 import CRITIC_LOSSES
from sb3_hrl.methods import METHODS
from sb3_hrl.relabel import CORRECTIONS, RelabelContext, hiro_action_log_likelihood, soft_relabel

Estimator = Callable[[Any, Any], tuple[dict[str, th.Tensor], dict[str, float]]]
"""(size, batch) -> (named flat gradients, named scalars): one draw of a term at one sample size."""

PLANNING_WINDOW = 50
"""Actor updates over which the planning term's accumulated gradient is compared at lower frequencies."""
CRITIC_VARIANTS: dict[str, dict[str, float]] = {
    "5 updates, penalty on the 5th": {"critic_updates_per_step": 5, "gradient_penalty_freq": 5},
    "2 updates, penalty on the 2nd": {"critic_updates_per_step": 2, "gradient_penalty_freq": 2},
    "1 update, penalty on it": {"critic_updates_per_step": 1, "gradient_penalty_freq": 1},
    "1 update, penalty on it, 2 probes": {"critic_updates_per_step": 1, "gradient_penalty_freq": 1, "gradient_penalty_probes": 2},
    "1 update, penalty on it, 1 probe": {"critic_updates_per_step": 1, "gradient_penalty_freq": 1, "gradient_penalty_probes": 1},
    "1 update, penalty on every 2nd, 2 probes": {
        "critic_updates_per_step": 1,
        "gradient_penalty_freq": 2,
        "gradient_penalty_probes": 2,
    },
    "1 update, penalty on every 5th, 2 probes": {
        "critic_updates_per_step": 1,
        "gradient_penalty_freq": 5,
        "gradient_penalty_probes": 2,
    },
    "1 update, no penalty": {"critic_updates_per_step": 1, "gradient_penalty_freq": 1, "gradient_penalty_coef": 0.0},
}
"""The low level's critic schedules compared (the first is the paper's; the last is ACLG's, the control)."""


def load_gcmr_model(
    env_id: str, method: str, model_path: Path, buffer_path: Path, dynamics_path: Path, seed: int
) -> HierarchicalTD3:
    """A ``method`` model on ``env_id`` with the run's networks, optimisers and buffers, and the fitted dynamics model,
    at the run's step, with GCMR's terms on whatever that step (``gcmr_start_step`` 0)."""
    model = HierarchicalTD3("MultiInputPolicy", env_id, method=method, seed=seed, device="cpu")
    if not model.uses_dynamics:
        raise ValueError(f"--method {method} has no dynamics model: use a GCMR method.")
    model.set_parameters(str(model_path), exact_match=False, device="cpu")
    model.load_replay_buffer(buffer_path)
    model.dynamics.load_state_dict(th.load(dynamics_path, map_location="cpu"))
    model.num_timesteps = len(model.replay_buffer.low.ring)
    model.gcmr_start_step = 0
    if not model.gcmr_active:
        raise ValueError(f"{dynamics_path} holds an untrained dynamics model: save one with refit --save-dynamics.")
    return model


def flat_grad(loss: th.Tensor, params: list[nn.Parameter]) -> th.Tensor:
    """d loss / d params as one vector (zeros for parameters the loss does not reach)."""
    grads = th.autograd.grad(loss, params, allow_unused=True)
    return th.cat([th.zeros_like(p).reshape(-1) if g is None else g.reshape(-1) for p, g in zip(params, grads)])


def cosine(a: th.Tensor, b: th.Tensor) -> float:
    return float(th.nn.functional.cosine_similarity(a, b, dim=0))


def compare(
    estimate: Estimator, sizes: Iterable[Any], full: Any, batches: list[Any], draws: int, reference_draws: int
) -> dict[str, dict[str, Any]]:
    """Each size's estimates against the full size's on the same batches (see the module's ``noise_ratio``; ``None``
    where the full size's estimate is the same on every batch), and the full size's batch-to-batch coefficient of
    variation of each scalar (``<name>_batch_cv``), the spread against which a smaller size's bias is judged.

    Per batch, the reference is the mean of ``reference_draws`` full-size draws, independent of the ``draws``
    evaluated (the full size is evaluated too, so its row is the noise floor of one draw).
    """
    sizes = list(sizes)
    added: dict[str, dict[str, list[float]]] = {str(s): {} for s in sizes}
    cosines: dict[str, dict[str, list[float]]] = {str(s): {} for s in sizes}
    ratios: dict[str, dict[str, list[float]]] = {str(s): {} for s in sizes}
    means: dict[str, list[th.Tensor]] = {}
    scalar_means: dict[str, list[float]] = {}
    for batch in batches:
        reference = [estimate(full, batch) for _ in range(reference_draws)]
        mean = {name: th.stack([g[name] for g, _ in reference]).mean(0) for name in reference[0][0]}
        scalar = {name: statistics.fmean(s[name] for _, s in reference) for name in reference[0][1]}
        for name, vector in mean.items():
            means.setdefault(name, []).append(vector)
        for name, value in scalar.items():
            scalar_means.setdefault(name, []).append(value)
        for size in sizes:
            for _ in range(draws):
                gradients, scalars = estimate(size, batch)
                for name, vector in gradients.items():
                    added[str(size)].setdefault(name, []).append(float((vector - mean[name]).pow(2).sum()))
                    cosines[str(size)].setdefault(name, []).append(cosine(vector, mean[name]))
                for name, value in scalars.items():
                    if scalar[name] != 0:
                        ratios[str(size)].setdefault(name, []).append(value / scalar[name])
    spread = {name: batch_variance(vectors) for name, vectors in means.items()}
    table = {}
    for size in sizes:
        row: dict[str, float | None] = {}
        for name in spread:  # None where every batch's estimate is the same (a penalty that is zero everywhere)
            row[f"{name}_noise_ratio"] = statistics.fmean(added[str(size)][name]) / spread[name] if spread[name] > 0 else None
            row[f"{name}_cosine"] = statistics.fmean(cosines[str(size)][name])
        for name, values in ratios[str(size)].items():
            row[f"{name}_ratio"] = statistics.median(values)
        table[str(size)] = row
    spread_of_scalars = {
        f"{name}_batch_cv": statistics.stdev(v) / abs(statistics.fmean(v))
        for name, v in scalar_means.items()
        if statistics.fmean(v)
    }
    return {"sizes": table, "full_size": spread_of_scalars}


def batch_variance(vectors: list[th.Tensor]) -> float:
    """Mean squared distance of each batch's estimate from the mean over batches (unbiased)."""
    stacked = th.stack(vectors)
    return float((stacked - stacked.mean(0)).pow(2).sum(-1).sum() / (len(vectors) - 1))


def low_batches(model: HierarchicalTD3, n: int, generator: th.Generator) -> list[StepBatch]:
    return [model.replay_buffer.low.sample(model.batch_size, generator) for _ in range(n)]


def high_batches(model: HierarchicalTD3, n: int, generator: th.Generator) -> list[SegmentBatch]:
    return [model.replay_buffer.high.sample(model.high_batch_size, generator) for _ in range(n)]


def td_loss(model: HierarchicalTD3, batch: StepBatch, target: th.Tensor) -> th.Tensor:
    """The low level's TD loss, as its critic update computes it."""
    loss_fn = CRITIC_LOSSES[model.critic_loss]
    return sum(loss_fn(q.squeeze(1), target) for q in model.policy.low.critic(model._low_inputs(batch), batch.action))


def penalty_study(
    model: HierarchicalTD3, probes: list[int], batches: list[StepBatch], draws: int, reference_draws: int
) -> dict[str, Any]:
    """The penalty at each number of probe actions per state against ``gradient_penalty_probes`` (the full size)."""
    params = list(model.policy.low.critic.parameters())
    targets = [model._low_targets(batch)[1] for batch in batches]
    td_grads = {id(batch): flat_grad(td_loss(model, batch, target), params) for batch, target in zip(batches, targets)}
    full = model.gradient_penalty_probes

    def estimate(size: int, batch: StepBatch) -> tuple[dict[str, th.Tensor], dict[str, float]]:
        model.gradient_penalty_probes = size
        stats: dict[str, list[float]] = {}
        penalty = model.gradient_penalty_coef * model._gradient_penalty(batch, model._low_inputs(batch), stats)
        gradient = flat_grad(penalty, params)
        scalars = {"reward_lipschitz": stats["reward_lipschitz_bound"][0], "penalty": stats["gradient_penalty"][0]}
        return {"penalty_gradient": gradient, "critic_gradient": td_grads[id(batch)] + gradient}, scalars

    try:
        table = compare(estimate, probes, full, batches, draws, reference_draws)
    finally:
        model.gradient_penalty_probes = full
    return {"full": full, "table": table["sizes"], "full_size": table["full_size"]}


def planning_study(
    model: HierarchicalTD3,
    rows: list[tuple[int, int]],
    batches: list[tuple[SegmentBatch, StepBatch]],
    draws: int,
    reference_draws: int,
) -> dict[str, Any]:
    """The planning gradient at each (goals, subgoals) per state against the model's, alone and added to the actor's
    own gradient on a low-level batch (the actor's update), and at lower frequencies."""
    params = list(model.policy.low.actor.parameters())
    full = (model.rollout_planning_goals, model.rollout_planning_subgoals)
    actor = {id(high): actor_gradient(model, low) for high, low in batches}

    def estimate(size: tuple[int, int], pair: tuple[SegmentBatch, StepBatch]) -> tuple[dict[str, th.Tensor], dict[str, float]]:
        for p in params:
            p.grad = None
        loss = gcmr.planning_gradient(
            model.policy,
            model.dynamics,
            pair[0],
            params,
            model._generator,
            coef=model.rollout_planning_coef,
            goals_per_state=size[0],
            subgoals_per_goal=size[1],
            target_noise=model.high_target_policy_noise,
            target_noise_clip=model.high_target_noise_clip,
            autocast=model._gcmr_autocast,
            check=model._checked,
        )
        gradient = th.cat([p.grad.reshape(-1) for p in params])
        for p in params:
            p.grad = None
        return {"planning_gradient": gradient, "actor_gradient": actor[id(pair[0])] + gradient}, {"loss": float(loss)}

    table = compare(estimate, rows, full, batches, draws, reference_draws)
    full_gradients = [estimate(full, pair)[0]["planning_gradient"] for pair in batches]
    ratio = statistics.median(float(g.norm()) for g in full_gradients) / statistics.median(
        float(g.norm()) for g in actor.values()
    )
    return {
        "full": list(full),
        "rows_per_state": {str(r): r[0] * r[1] for r in rows},
        "table": table["sizes"],
        "full_size": table["full_size"],
        "frequency": frequency_table(full_gradients, model.rollout_planning_freq),
        "planning_to_actor_gradient_norm": ratio,
    }


def actor_gradient(model: HierarchicalTD3, batch: StepBatch) -> th.Tensor:
    """The low-level actor's own gradient (-Q1) on a batch, to which the planning term's is added."""
    low = model.policy.low
    inputs = model._low_inputs(batch)
    return flat_grad(-low.critic.q1(inputs, low.actor(inputs)).mean(), list(low.actor.parameters()))


def frequency_table(gradients: list[th.Tensor], freq: int) -> dict[str, float]:
    """Cosine of the planning gradient a window of ``PLANNING_WINDOW`` actor updates accumulates, at each
    ``rollout_planning_freq`` from ``freq`` up that divides the window, to the mean gradient of the batches outside it."""
    table = {}
    for every in (f for f in range(freq, PLANNING_WINDOW + 1) if PLANNING_WINDOW % f == 0):
        k = PLANNING_WINDOW // every
        values = []
        for start in range(0, len(gradients) - k, k):
            window = th.stack(gradients[start : start + k]).sum(0)
            rest = th.stack(gradients[:start] + gradients[start + k :]).mean(0)
            values.append(cosine(window, rest))
        if values:
            table[str(every)] = statistics.fmean(values)
    return table


def critic_study(
    model: HierarchicalTD3, model_path: Path, steps: int, seeds: int, held: list[StepBatch], probe_seed: int
) -> dict[str, Any]:
    """Low-level training from the run's weights under each of ``CRITIC_VARIANTS``, then the TD error, the drift of
    Q1 and the penalty (16 probes, the same draws for every variant) on held-out batches."""
    keys = (
        "critic_updates_per_step",
        "gradient_penalty_freq",
        "gradient_penalty_coef",
        "gradient_penalty_probes",
        "rollout_planning_coef",
    )
    saved = {key: getattr(model, key) for key in keys}
    before = held_q(model, held)
    dynamics = {key: value.clone() for key, value in model.dynamics.state_dict().items()}
    table: dict[str, dict[str, float]] = {}
    try:
        for name, variant in CRITIC_VARIANTS.items():
            runs = []
            for seed in range(seeds):
                restore_run(model, model_path, dynamics)
                model.__dict__.update({**saved, "rollout_planning_coef": 0.0, **variant})
                model._n_low_critic_updates = model._n_low_actor_updates = 0
                model._generator.manual_seed(seed)
                started = time.perf_counter()
                for step in range(steps):
                    model._train_low(model.batch_size, (step + 1) % model.policy_delay == 0, {})
                seconds = time.perf_counter() - started
                model.__dict__.update(saved)
                runs.append(held_metrics(model, held, before, probe_seed) | {"ms_per_step": 1000 * seconds / steps})
            table[name] = {key: statistics.fmean(run[key] for run in runs) for key in runs[0]}
            table[name] |= {f"{key}_spread": max(run[key] for run in runs) - min(run[key] for run in runs) for key in runs[0]}
    finally:
        model.__dict__.update(saved)
        restore_run(model, model_path, dynamics)
    return {"steps": steps, "seeds": seeds, "variants": CRITIC_VARIANTS, "table": table}


def restore_run(model: HierarchicalTD3, model_path: Path, dynamics: dict[str, th.Tensor]) -> None:
    """The run's networks and optimisers again, and the fitted dynamics model (a GCMR run's zip holds its own)."""
    model.set_parameters(str(model_path), exact_match=False, device="cpu")
    model.dynamics.load_state_dict(dynamics)


def held_q(model: HierarchicalTD3, held: list[StepBatch]) -> th.Tensor:
    with th.no_grad():
        return th.cat([model.policy.low.critic.q1(model._low_inputs(batch), batch.action).squeeze(1) for batch in held])


def held_metrics(model: HierarchicalTD3, held: list[StepBatch], before: th.Tensor, probe_seed: int) -> dict[str, float]:
    """TD error (TD3's targets, the same smoothing noise for every variant), relative drift of Q1 from the run's, and
    the penalty, on the held rows."""
    low = model.policy.low
    errors, penalties = [], []
    generator = th.Generator().manual_seed(probe_seed)
    model._generator.manual_seed(probe_seed)  # the same target smoothing noise for every variant
    for batch in held:
        with th.no_grad():
            _, target = model._low_targets(batch)
            q = low.critic.q1(model._low_inputs(batch), batch.action).squeeze(1)
        errors.append((q - target).abs())
        penalty, _ = gcmr.penalty(
            low.critic,
            model.dynamics,
            model.subgoal_scheme,
            batch,
            model._low_inputs(batch),
            generator,
            probes=16,
            probe_scale=model.gradient_penalty_probe_scale,
            bound_scale=model.gradient_penalty_bound_scale,
            gamma=model.gamma,
            reward_scale=model.low_reward_scale,
        )
        penalties.append(float(penalty.detach()))
    after = held_q(model, held)
    return {
        "td_error": float(th.cat(errors).mean()),
        "drift": float((after - before).abs().mean() / before.abs().mean()),
        "held_penalty": statistics.fmean(penalties),
    }


def correction_study(model: HierarchicalTD3, candidates: list[int], batches: list[SegmentBatch], draws: int) -> dict[str, Any]:
    """The correction at each number of Gaussian candidates against ``n_correction_candidates``.

    Its aim is the subgoal under which the current low level best explains the stored actions, so each choice is
    judged by that log-likelihood on the stored states (HIRO's score, deterministic, so every size is judged
    alike): ``gain_kept`` is the mean gain over the stored subgoal's score at a size, over the full size's (its own
    row: another draw's). ``distance_to_full`` is the mean distance of the soft-relabelled subgoals (what the critic
    is trained on) from a full-size draw's, ``shift`` their mean move.
    """
    full = model.n_correction_candidates
    correct = CORRECTIONS[model.correction]
    table: dict[str, dict[str, float | None]] = {}

    def relabel(n: int, batch: SegmentBatch) -> tuple[th.Tensor, th.Tensor]:
        model.n_correction_candidates = n
        context = model.relabel_context()
        with th.no_grad(), model._gcmr_autocast():
            choice = correct(batch, context).float()
            gain = score(batch, choice, context) - score(batch, batch.subgoal, context)
        softened = soft_relabel(batch.subgoal, choice, model.soft_relabel_shift, model.subgoal_scheme, model.soft_relabel_norm)
        return softened, gain

    try:
        for n in candidates:
            distances, shifts, gains, full_gains = [], [], [], []
            for batch in batches:
                for _ in range(draws):
                    reference, full_gain = relabel(full, batch)
                    subgoal, gain = relabel(n, batch)
                    distances.append(float(th.linalg.vector_norm(subgoal - reference, dim=-1).mean()))
                    shifts.append(float(th.linalg.vector_norm(subgoal - batch.subgoal, dim=-1).mean()))
                    gains.append(float(gain.mean()))
                    full_gains.append(float(full_gain.mean()))
            full_gain = statistics.fmean(full_gains)
            table[str(n)] = {
                "gain_kept": statistics.fmean(gains) / full_gain if full_gain else None,
                "distance_to_full": statistics.fmean(distances),
                "shift": statistics.fmean(shifts),
            }
    finally:
        model.n_correction_candidates = full
    return {"full": full, "table": table}


def score(batch: SegmentBatch, subgoal: th.Tensor, context: RelabelContext) -> th.Tensor:
    """HIRO's log-likelihood of the stored actions under ``subgoal``, per segment."""
    return hiro_action_log_likelihood(batch, subgoal[:, None, :], context)[:, 0].float()


def parse_rows(text: str) -> list[tuple[int, int]]:
    """``"10x10,5x2"`` -> [(10, 10), (5, 2)]."""
    try:
        rows = [tuple(int(n) for n in item.split("x")) for item in text.split(",")]
    except ValueError:
        rows = []
    if not rows or any(len(r) != 2 or min(r) < 1 for r in rows):
        raise argparse.ArgumentTypeError(f"{text!r}: give goals x subgoals per state, e.g. 10x10,5x2.")
    return rows  # type: ignore[return-value]


def parse_counts(text: str) -> list[int]:
    """``"1,2,4"`` -> [1, 2, 4], each >= 1."""
    try:
        counts = [int(n) for n in text.split(",")]
    except ValueError:
        counts = []
    if not counts or min(counts) < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: give counts >= 1 separated by commas, e.g. 1,2,4.")
    return counts


def number(value: float | None, digits: int = 3) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def spread(full_size: dict[str, float]) -> str:
    return ", ".join(f"{name.removesuffix('_batch_cv')} {value:.3f}" for name, value in full_size.items())


def format_tables(report: dict[str, Any]) -> str:
    """The report's tables as Markdown."""
    lines = []
    penalty = report["penalty"]
    lines += [f"Gradient penalty, probes per state (full: {penalty['full']})", ""]
    lines += [
        "| probes | L_r ratio | penalty ratio | penalty gradient noise ratio / cosine | critic gradient noise ratio / cosine |"
    ]
    lines += ["|---|---|---|---|---|"]
    for size, row in penalty["table"].items():
        lines.append(
            f"| {size} | {number(row.get('reward_lipschitz_ratio'))} | {number(row.get('penalty_ratio'))} | "
            f"{number(row['penalty_gradient_noise_ratio'])} / {row['penalty_gradient_cosine']:.3f} | "
            f"{number(row['critic_gradient_noise_ratio'], 4)} / {row['critic_gradient_cosine']:.4f} |"
        )
    lines += ["", f"Full size, batch-to-batch coefficient of variation: {spread(penalty['full_size'])}"]
    planning = report["planning"]
    lines += ["", f"Planning, goals x subgoals per state (full: {planning['full'][0]}x{planning['full'][1]})", ""]
    lines += [
        "| goals x subgoals (rows per state) | loss ratio | planning gradient noise ratio / cosine | actor gradient noise ratio / cosine |"
    ]
    lines += ["|---|---|---|---|"]
    for size, row in planning["table"].items():
        goals, subgoals = size.strip("()").split(", ")
        lines.append(
            f"| {goals}x{subgoals} ({planning['rows_per_state'][size]}) | {number(row.get('loss_ratio'))} | "
            f"{number(row['planning_gradient_noise_ratio'])} / {row['planning_gradient_cosine']:.3f} | "
            f"{number(row['actor_gradient_noise_ratio'], 4)} / {row['actor_gradient_cosine']:.4f} |"
        )
    lines += [f"Full size, batch-to-batch coefficient of variation: {spread(planning['full_size'])}"]
    frequency = ", ".join(f"every {k}: {v:.3f}" for k, v in planning["frequency"].items())
    lines += ["", f"Planning gradient of a {PLANNING_WINDOW}-update window, cosine to the expected one: {frequency}"]
    lines += [f"Planning gradient norm / the actor's own: {planning['planning_to_actor_gradient_norm']:.3g}"]
    critic = report["critic_updates"]
    lines += ["", f"Critic updates per env step, {critic['steps']} steps x {critic['seeds']} seeds from the run's weights", ""]
    lines += ["| schedule | TD error | drift | held-out penalty | ms per step |", "|---|---|---|---|---|"]
    for name, row in critic["table"].items():
        lines.append(
            f"| {name} | {row['td_error']:.4f} +- {row['td_error_spread'] / 2:.4f} | "
            f"{row['drift']:.4f} +- {row['drift_spread'] / 2:.4f} | "
            f"{row['held_penalty']:.4g} | {row['ms_per_step']:.1f} |"
        )
    correction = report["correction"]
    lines += ["", f"Model-based correction, Gaussian candidates (full: {correction['full']})", ""]
    lines += ["| candidates | likelihood gain kept | distance to a full-size draw | mean shift |", "|---|---|---|---|"]
    for size, row in correction["table"].items():
        lines.append(f"| {size} | {number(row['gain_kept'])} | {row['distance_to_full']:.4f} | {row['shift']:.4f} |")
    return "\n".join(lines)


def command_line(args: argparse.Namespace) -> str:
    words = ["python -m sb3_hrl.benchmark estimates", f"--env {args.env}", f"--method {args.method}"]
    words += [f"--model {args.model}", f"--replay-buffer {args.replay_buffer}", f"--dynamics {args.dynamics}"]
    words += [
        f"--probes {','.join(map(str, args.probes))}",
        f"--planning-rows {','.join(f'{g}x{s}' for g, s in args.planning_rows)}",
    ]
    words += [f"--candidates {','.join(map(str, args.candidates))}", f"--batches {args.batches}", f"--draws {args.draws}"]
    words += [f"--reference-draws {args.reference_draws}", f"--critic-steps {args.critic_steps}", f"--seeds {args.seeds}"]
    words += [f"--seed {args.seed}", f"--threads {args.threads}", f"--out {args.out}"]
    return " ".join(words)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--env", required=True, help="The run's task id.")
    parser.add_argument(
        "--method",
        default="aclg_gcmr",
        choices=[m for m in METHODS if "gcmr" in m],
        help="The GCMR method (default: %(default)s).",
    )
    parser.add_argument(
        "--model", type=saved_file("zip"), required=True, help="The run's model zip (any method on the same task and sizes)."
    )
    parser.add_argument("--replay-buffer", type=saved_file("pkl"), required=True, help="The buffer saved with that model.")
    parser.add_argument(
        "--dynamics", type=saved_file("pt"), required=True, help="A dynamics model fitted to it (refit --save-dynamics)."
    )
    parser.add_argument(
        "--probes", type=parse_counts, default=[1, 2, 4, 8, 16], help="Probe actions per state (default: 1,2,4,8,16)."
    )
    parser.add_argument(
        "--planning-rows",
        type=parse_rows,
        default=parse_rows("10x10,5x5,5x2,2x2,1x1"),
        help="Goals x subgoals per state (default: 10x10,5x5,5x2,2x2,1x1).",
    )
    parser.add_argument(
        "--candidates", type=parse_counts, default=[10, 6, 4, 2, 1], help="Correction candidates (default: 10,6,4,2,1)."
    )
    parser.add_argument("--batches", type=int, default=16, help="Fixed batches per term (default: %(default)s).")
    parser.add_argument("--draws", type=int, default=4, help="Draws per batch and size (default: %(default)s).")
    parser.add_argument(
        "--reference-draws", type=int, default=4, help="Full-size draws averaged as a batch's reference (default: %(default)s)."
    )
    parser.add_argument(
        "--critic-steps", type=int, default=300, help="Env steps of low-level training per schedule (default: %(default)s)."
    )
    parser.add_argument("--seeds", type=int, default=3, help="Seeds per schedule (default: %(default)s).")
    parser.add_argument("--seed", type=int, default=0, help="Seed of the batches and draws (default: %(default)s).")
    parser.add_argument("--threads", type=int, default=1, help="torch.set_num_threads (default: %(default)s).")
    parser.add_argument("--out", type=Path, required=True, help="Output prefix: writes <out>.json.")


def main(args: argparse.Namespace) -> int:
    th.set_num_threads(args.threads)
    for name in ("batches", "draws", "reference_draws", "critic_steps", "seeds"):
        if getattr(args, name) < (2 if name == "batches" else 1):
            raise SystemExit(f"--{name.replace('_', '-')} must be >= {2 if name == 'batches' else 1}, got {getattr(args, name)}.")
    try:
        model = load_gcmr_model(args.env, args.method, args.model, args.replay_buffer, args.dynamics, args.seed)
    except (ValueError, FileNotFoundError, RuntimeError) as error:
        raise SystemExit(f"error: {error}") from None
    started, start_machine = time.time(), machine()
    generator = th.Generator().manual_seed(args.seed)
    model._generator.manual_seed(args.seed)
    report: dict[str, Any] = {"command": command_line(args), "step": model.num_timesteps}
    report["penalty"] = penalty_study(
        model, args.probes, low_batches(model, args.batches, generator), args.draws, args.reference_draws
    )
    pairs = list(zip(high_batches(model, args.batches, generator), low_batches(model, args.batches, generator)))
    report["planning"] = planning_study(model, args.planning_rows, pairs, args.draws, args.reference_draws)
    held = low_batches(model, 4, generator)
    report["critic_updates"] = critic_study(model, args.model, args.critic_steps, args.seeds, held, args.seed)
    report["correction"] = correction_study(model, args.candidates, high_batches(model, args.batches, generator), args.draws)
    report |= {"wall_s": time.time() - started, "machine": {**start_machine, "load_average_end": os.getloadavg()}}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.with_suffix(".json").write_text(json.dumps(report, indent=2, default=str) + "\n")
    print(format_tables(report))
    return 0
