"""Kernel launches and host syncs per env step: what a GPU step costs when its batches are small.

On a GPU the paper's networks (300 wide, batches of 128) are launch-bound: each tensor operation costs the
host a few microseconds to dispatch, while the kernel itself finishes in less, so a step takes about
(operations x host cost per operation) however fast the card is. A host sync (``.item()``, ``float(t)``, a
boolean-mask index) also stops the host from queueing ahead, and no CUDA graph can hold one. Both are
properties of the code, not of the device, so they are counted here on any device with a
``TorchDispatchMode``, the hook torch's own ``FlopCounterMode`` is built on (it sees the backward's
operations too, where a ``TorchFunctionMode`` would not):

- a **launch** is an ``aten`` operation that is neither a view (``t``, ``view``, ``detach``, ``slice``, ...)
  nor an allocation without a fill; on CUDA each launches at least one kernel. torch's CPU optimizers loop
  over the parameters where its CUDA ones use ``foreach`` kernels, so a CPU count is an upper bound there;
- a **host sync** is an operation whose result the host must read: ``_local_scalar_dense`` (``.item()``,
  ``float()``, ``int()``, ``bool()`` of a tensor), ``nonzero``, ``masked_select``, ``unique`` and indexing
  with a boolean mask. The copy of the action to the env each step comes on top. Reads inside an
  optimizer's ``step`` are not counted: they read its step counters, which torch keeps on the host unless
  the optimizer is ``capturable`` or ``fused``.

:func:`op_overhead` measures the host cost of one launch on the device in the same run, so that
launches x overhead is the launch floor of a step, the counterpart of the FLOP floor.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Callable
from typing import Any

import torch as th
from torch.optim.optimizer import register_optimizer_step_post_hook, register_optimizer_step_pre_hook
from torch.utils._python_dispatch import TorchDispatchMode

from sb3_hrl.benchmark.flops import seconds_per_call

aten = th.ops.aten
HOST_SYNCS = frozenset(
    {
        aten._local_scalar_dense,
        aten.nonzero,
        aten.masked_select,
        aten._unique,
        aten._unique2,
        aten.unique_dim,
        aten.unique_consecutive,
    }
)
# Operations that allocate or reinterpret memory without a kernel.
NO_KERNEL = frozenset({aten.empty, aten.empty_strided, aten.empty_like, aten._unsafe_view})
MASK_INDEXED = frozenset({aten.index, aten.index_put, aten.index_put_})


def _boolean_mask(indices: Any) -> bool:
    return any(isinstance(index, th.Tensor) and index.dtype == th.bool for index in indices or ())


class DispatchCounter(TorchDispatchMode):
    """Counts launches and host syncs per section while active (``with DispatchCounter(...):``).

    :param section: Returns the name the current operation is charged to (e.g. the innermost timed section).
    """

    def __init__(self, section: Callable[[], str] = lambda: "all") -> None:
        super().__init__()
        self._section = section
        self.launches: dict[str, int] = defaultdict(int)
        self.syncs: dict[str, int] = defaultdict(int)
        self._in_optimizer_step = 0
        self._hooks: list[Any] = []

    def __enter__(self) -> DispatchCounter:
        self._hooks = [
            register_optimizer_step_pre_hook(lambda *_: self._optimizer_step(+1)),
            register_optimizer_step_post_hook(lambda *_: self._optimizer_step(-1)),
        ]
        return super().__enter__()

    def __exit__(self, *exc_info: Any) -> None:
        for hook in self._hooks:
            hook.remove()
        super().__exit__(*exc_info)

    def _optimizer_step(self, change: int) -> None:
        self._in_optimizer_step += change

    def __torch_dispatch__(self, func: Any, types: Any, args: tuple[Any, ...] = (), kwargs: dict | None = None) -> Any:
        kwargs = kwargs or {}
        packet = func.overloadpacket
        counted = func.namespace == "aten" and not func.is_view and packet not in NO_KERNEL
        # A read inside an optimizer step is of its host-side step counter.
        if counted and not (packet is aten._local_scalar_dense and self._in_optimizer_step):
            sync = packet in HOST_SYNCS or (packet in MASK_INDEXED and _boolean_mask(args[1]))
            (self.syncs if sync else self.launches)[self._section()] += 1
        return func(*args, **kwargs)


def op_overhead(device: th.device | str = "cpu", min_seconds: float = 0.2) -> float:
    """Seconds the host spends per launch of a tiny elementwise op on ``device``, from Python.

    The operand has 128 elements, so the kernel's own work is negligible next to the dispatch: on a GPU this
    is the host cost of one launch (the device runs behind it), on a CPU the dispatcher's cost of one op.
    """
    device = th.device(device)
    x = th.ones(128, device=device)
    out = th.empty_like(x)
    return seconds_per_call(lambda: th.add(x, x, out=out), device, min_seconds, 1000)
