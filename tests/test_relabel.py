import numpy as np
import torch as th

from sb3_hrl.buffers import SegmentBatch
from sb3_hrl.goals import SubgoalScheme
from sb3_hrl.relabel import RelabelContext, action_log_likelihood, correction_candidates, relabel_hiro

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
