"""The launch and host-sync counter of the speed benchmark (``sb3_hrl.benchmark.dispatch``)."""

import torch as th

from sb3_hrl.benchmark.dispatch import DispatchCounter, op_overhead


def test_counter_separates_launches_views_and_host_syncs() -> None:
    section = ["a"]
    counter = DispatchCounter(lambda: section[0])
    x = th.arange(6.0).reshape(2, 3)
    with counter:
        y = x * 2 + 1  # 2 launches
        y.t()[:1], y.view(-1)[:2], y.detach()  # views only
        y.t().reshape(-1)  # 1 launch: the copy a non-contiguous reshape makes
        section[0] = "b"
        float(y.sum())  # 1 launch, 1 sync
        y[y > 3]  # 1 launch (the comparison), 1 sync (the boolean-mask index)
        y[th.tensor([0])]  # 1 launch (the gather), no sync
    assert dict(counter.launches) == {"a": 3, "b": 3}
    assert dict(counter.syncs) == {"b": 2}


def test_optimizer_step_counters_are_not_host_syncs() -> None:
    weight = th.nn.Parameter(th.ones(3))
    optimizer = th.optim.Adam([weight])
    counter = DispatchCounter()
    with counter:
        for _ in range(2):
            optimizer.zero_grad()
            (weight**2).sum().backward()
            optimizer.step()  # reads its host-side step counter
    assert counter.launches["all"] > 10 and dict(counter.syncs) == {}
    with counter:
        weight.sum().item()
    assert dict(counter.syncs) == {"all": 1}  # the hooks were removed with the mode


def test_op_overhead_is_a_few_microseconds() -> None:
    assert 1e-8 < op_overhead(min_seconds=0.02) < 1e-3
