"""Integer settings given as floats.

YAML and the zoo's ``--hyperparams`` read ``5e2`` and ``1e5`` as floats, and SB3's own algorithms accept
them where they only compare or count. Here such a value would reach ``range``, a tensor shape or an index
and fail far from the setting, so every argument annotated ``int`` takes an integral float as that integer
and refuses any other float with an error that names the setting.
"""

from __future__ import annotations

import functools
import inspect
import types
import typing
from collections.abc import Callable
from typing import Any, TypeVar

Function = TypeVar("Function", bound=Callable[..., Any])


def integral(name: str, value: Any) -> Any:
    """``value`` as an ``int`` if it is an integral float; a ValueError naming ``name`` if it is another float."""
    if isinstance(value, float):
        if not value.is_integer():
            raise ValueError(f"{name} must be an integer, got {value}.")
        return int(value)
    return value


def _admits_int(annotation: Any) -> bool:
    """Whether an annotation is ``int`` or a union with ``int``; postponed (string) annotations are read as text,
    since evaluating them would need every name they mention (SB3's aliases mention names it never exports)."""
    if isinstance(annotation, str):
        return "int" in (part.strip() for part in annotation.split("|"))
    if annotation is int:
        return True
    return typing.get_origin(annotation) in (typing.Union, types.UnionType) and int in typing.get_args(annotation)


def integer_parameters(function: Callable[..., Any]) -> tuple[str, ...]:
    """The parameters of ``function`` whose annotation is ``int`` or a union with ``int``."""
    parameters = inspect.signature(function).parameters
    return tuple(name for name, parameter in parameters.items() if _admits_int(parameter.annotation))


def integral_arguments(names: tuple[str, ...], arguments: dict[str, Any], label: str = "{}") -> dict[str, Any]:
    """``arguments`` with the integer parameters ``names`` checked by :func:`integral`; ``label`` formats each
    name for the error (e.g. ``"dynamics_kwargs[{!r}]"``)."""
    return {key: integral(label.format(key), value) if key in names else value for key, value in arguments.items()}


def accepts_integral_floats(label: str = "{}") -> Callable[[Function], Function]:
    """Decorate an ``__init__`` so that its ``int`` parameters take integral floats (see :func:`integral`)."""

    def decorate(function: Function) -> Function:
        signature = inspect.signature(function)
        names = integer_parameters(function)

        @functools.wraps(function)
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            bound = signature.bind(*args, **kwargs)
            bound.arguments.update(integral_arguments(names, dict(bound.arguments), label))
            return function(*bound.args, **bound.kwargs)

        return typing.cast(Function, wrapper)

    return decorate
