import numpy as np
import torch as th

from sb3_hrl.buffers import SegmentBatch
from sb3_hrl.goals import SubgoalScheme
from sb3_hrl.relabel import (
    CORRECTIONS,
    RelabelContext,
    action_log_likelihood,
    correction_candidates,
    model_action_log_likelihood,
    model_rollout,
    relabel_hiro,
    soft_relabel,
)

C, G = 5, 2


def low_actor(obs: th.Tensor, goal: th.Tensor) -> th.Tensor:
    """A fixed low-level policy: steer toward the goal, saturating at 10 goal units."""
    return th.tanh(goal / 10.0)


def make_batch(true_target_offset: th.Tensor, original_subgoal: th.Tensor, length: int = C) -> SegmentBatch:
    """Segments whose stored actions were produced by ``low_actor`` for subgoal ``true_target_offset``."""
    n = true_target_offset.shape[0]
    steps = th.arange(C + 1, dtype=th.float32)[None, :, None]
    ag = th.randn(n, 1, G) + 0.3 * steps * th.tensor([1.0, -0.5])  # a trajectory that moves
    goal_seq = true_target_offset[:, None, :] + ag[:, :1] - ag[:, :C]  # evolved relative subgoals
    actions = low_actor(th.zeros(n * C, 1), goal_seq.reshape(-1, G)).reshape(n, C, G)
    return SegmentBatch(
        observations=th.zeros(n, C + 1, 1),
        achieved_goals=ag,
        actions=actions,
        desired_goal=th.zeros(n, G),
        subgoal=original_subgoal,
        reward=th.zeros(n),
        terminal=th.zeros(n),
        length=th.full((n,), length),
    )


def test_candidates_shape_order_and_clipping() -> None:
    scheme = SubgoalScheme(np.full(G, -1.0), np.full(G, 1.0))
    batch = make_batch(th.zeros(4, G), th.full((4, G), 0.5))
    cands = correction_candidates(batch, scheme, n_random=10, generator=th.Generator().manual_seed(0))
    assert cands.shape == (4, 12, G)
    assert th.equal(cands[:, 0], batch.subgoal)
    expected_hindsight = (batch.next_achieved_goal - batch.achieved_goal).clamp(-1, 1)
    assert th.allclose(cands[:, 1], expected_hindsight)
    assert cands.abs().max() <= 1.0


def test_log_likelihood_is_maximal_for_the_generating_subgoal() -> None:
    scheme = SubgoalScheme(np.full(G, -10.0), np.full(G, 10.0))
    true = th.tensor([[4.0, -3.0], [-2.0, 6.0], [1.0, 1.0]])
    batch = make_batch(true, original_subgoal=th.zeros(3, G))
    candidates = th.stack([th.zeros(3, G), true + 2.0, true, true - 1.0], dim=1)
    scores = action_log_likelihood(batch, candidates, scheme, low_actor)
    assert scores.shape == (3, 4)
    assert scores.argmax(dim=1).tolist() == [2, 2, 2]
    assert th.allclose(scores[:, 2], th.zeros(3), atol=1e-5)


def test_hiro_correction_recovers_the_achieved_subgoal() -> None:
    """The low level produced exactly the actions for the subgoal it achieved; the stored one is stale."""
    scheme = SubgoalScheme(np.full(G, -10.0), np.full(G, 10.0))
    n = 6
    batch = make_batch(th.zeros(n, G), original_subgoal=th.full((n, G), 7.0))
    ag = batch.achieved_goals  # regenerate the actions for the subgoal this trajectory achieved
    hindsight = ag[:, C] - ag[:, 0]
    goal_seq = hindsight[:, None, :] + ag[:, :1] - ag[:, :C]
    batch.actions = low_actor(th.zeros(1), goal_seq)
    relabelled = relabel_hiro(batch, RelabelContext(scheme, low_actor, th.Generator().manual_seed(1), n_random=10))
    assert th.allclose(relabelled, hindsight)
    assert not th.allclose(relabelled, batch.subgoal)


def test_steps_after_an_early_episode_end_do_not_count() -> None:
    scheme = SubgoalScheme(np.full(G, -10.0), np.full(G, 10.0))
    true = th.tensor([[4.0, -3.0]])
    batch = make_batch(true, original_subgoal=th.zeros(1, G), length=2)
    batch.actions[:, 2:] = 100.0  # padding garbage
    candidates = th.stack([true, true + 3.0], dim=1)
    scores = action_log_likelihood(batch, candidates, scheme, low_actor)
    assert th.allclose(scores[0, 0], th.tensor(0.0), atol=1e-5) and scores[0, 1] < 0


class ShiftDynamics:
    """A known model: observation fixed, achieved goal += gain * action (a trained, deterministic stand-in)."""

    is_trained = True

    def __init__(self, gain: float = 1.0) -> None:
        self.gain = gain

    def predict(self, state: th.Tensor, action: th.Tensor, generator: th.Generator) -> th.Tensor:
        obs, ag = state[:, :1], state[:, 1:]
        return th.cat([obs, ag + self.gain * action], dim=-1)


def rollout_batch(true_target_offset: th.Tensor, dynamics: ShiftDynamics, stored_drift: float) -> SegmentBatch:
    """Segments whose actions the current policy produces under the model for ``true_target_offset``; the stored
    achieved goals after the first step are displaced by ``stored_drift`` (the world did not follow the model)."""
    n = true_target_offset.shape[0]
    ag0 = th.randn(n, G)
    rollout = model_rollout(th.zeros(n, 1), ag0, ag0 + true_target_offset, C, low_actor, dynamics, th.Generator())
    stored = rollout.achieved_goals.clone()
    stored[:, 1:] += stored_drift
    return SegmentBatch(
        observations=th.zeros(n, C + 1, 1),
        achieved_goals=stored,
        actions=rollout.actions,
        desired_goal=th.zeros(n, G),
        subgoal=th.zeros(n, G),
        reward=th.zeros(n),
        terminal=th.zeros(n),
        length=th.full((n,), C),
    )


def test_blend_with_rho_one_replays_the_stored_states_and_with_zero_is_the_pure_rollout() -> None:
    dynamics, g = ShiftDynamics(), th.Generator()
    n = 4
    ag0, target = th.randn(n, G), th.randn(n, G) * 5
    real_ag, real_obs = th.randn(n, C, G), th.zeros(n, C, 1)
    replay = model_rollout(th.zeros(n, 1), ag0, target, C, low_actor, dynamics, g, real_obs, real_ag, rho=1.0)
    assert th.allclose(replay.achieved_goals[:, 1:], real_ag)
    pure = model_rollout(th.zeros(n, 1), ag0, target, C, low_actor, dynamics, g, real_obs, real_ag, rho=0.0)
    expected = ag0.clone()
    for j in range(C):
        expected = expected + low_actor(None, target - expected)
        assert th.allclose(pure.achieved_goals[:, j + 1], expected)
    half = model_rollout(th.zeros(n, 1), ag0, target, C, low_actor, dynamics, g, real_obs, real_ag, rho=0.5)
    first_model_step = ag0 + low_actor(None, target - ag0)
    assert th.allclose(half.achieved_goals[:, 1], 0.5 * first_model_step + 0.5 * real_ag[:, 0])


def test_model_correction_picks_the_subgoal_the_current_policy_pursues_where_hiro_cannot() -> None:
    """The stored states drifted away from what the policy's own dynamics give: scoring on them (HIRO) misjudges
    the true candidate, scoring along the model rollout (rho = 0) finds it exactly."""
    scheme = SubgoalScheme(np.full(G, -10.0), np.full(G, 10.0))
    dynamics = ShiftDynamics()
    true = th.tensor([[4.0, -3.0], [-2.0, 5.0], [6.0, 1.0]])
    batch = rollout_batch(true, dynamics, stored_drift=3.0)
    candidates = th.stack([true + 3.0, true, true - 2.0, th.zeros_like(true)], dim=1)
    ctx = RelabelContext(scheme, low_actor, th.Generator(), dynamics=dynamics, rho=0.0)
    scores = model_action_log_likelihood(batch, candidates, ctx)
    assert scores.argmax(dim=1).tolist() == [1, 1, 1]
    assert th.allclose(scores[:, 1], th.zeros(3), atol=1e-5)
    assert action_log_likelihood(batch, candidates, scheme, low_actor).argmax(dim=1).tolist() != [1, 1, 1]
    # with rho = 1 the model path is HIRO's score on the stored states
    ctx_real = RelabelContext(scheme, low_actor, th.Generator(), dynamics=dynamics, rho=1.0)
    assert th.allclose(model_action_log_likelihood(batch, candidates, ctx_real), action_log_likelihood(batch, candidates, scheme, low_actor), atol=1e-5)


def test_model_correction_falls_back_to_hiro_until_the_model_is_trained() -> None:
    scheme = SubgoalScheme(np.full(G, -10.0), np.full(G, 10.0))
    untrained = ShiftDynamics()
    untrained.is_trained = False
    batch = make_batch(th.tensor([[4.0, -3.0]]), th.zeros(1, G))
    ctx = RelabelContext(scheme, low_actor, th.Generator().manual_seed(3), dynamics=untrained)
    hiro = relabel_hiro(batch, RelabelContext(scheme, low_actor, th.Generator().manual_seed(3)))
    assert th.equal(CORRECTIONS["model"](batch, ctx), hiro)


def test_hindsight_and_foresight_subgoals() -> None:
    scheme = SubgoalScheme(np.full(G, -10.0), np.full(G, 10.0))
    dynamics = ShiftDynamics()
    batch = rollout_batch(th.tensor([[4.0, -3.0], [1.0, 1.0]]), dynamics, stored_drift=2.0)
    ctx = RelabelContext(scheme, low_actor, th.Generator(), dynamics=dynamics)
    ag = batch.achieved_goals
    assert th.allclose(CORRECTIONS["hac"](batch, ctx), ag[:, C] - ag[:, 0])
    batch.subgoal = th.tensor([[4.0, -3.0], [1.0, 1.0]])
    foresight = CORRECTIONS["foresight"](batch, ctx)
    predicted = model_rollout(th.zeros(2, 1), ag[:, 0], ag[:, 0] + batch.subgoal, C, low_actor, dynamics, th.Generator())
    assert th.allclose(foresight, predicted.achieved_goals[:, C] - ag[:, 0])
    assert not th.allclose(foresight, CORRECTIONS["hac"](batch, ctx))


def test_soft_relabel_moves_each_subgoal_by_the_shift_and_stops_at_its_target() -> None:
    scheme = SubgoalScheme(np.full(G, -10.0), np.full(G, 10.0))
    original = th.tensor([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]])
    relabeled = th.tensor([[6.0, 8.0], [1.5, 1.0], [2.0, 2.0]])  # 10 away, 0.5 away, unchanged
    moved = soft_relabel(original, relabeled, 2.0, scheme, "sample")
    assert th.allclose(moved[0], th.tensor([1.2, 1.6]))  # exactly 2 along the direction
    assert th.allclose(moved[1], relabeled[1]) and th.allclose(moved[2], original[2])
    batch_moved = soft_relabel(original, relabeled, 2.0, scheme, "batch")
    assert th.allclose(th.linalg.vector_norm(batch_moved - original), th.tensor(2.0), atol=1e-5)
    assert th.equal(soft_relabel(original, relabeled, 0.0, scheme), relabeled)
    assert th.all(soft_relabel(original, relabeled, 50.0, scheme, "batch").abs() <= 10.0)
