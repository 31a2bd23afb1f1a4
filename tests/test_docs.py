"""The API reference is built from the docstrings: every constructor argument must be documented there."""

import inspect

import pytest

from sb3_hrl import DynamicsEnsemble, DynamicsTrainingCallback, HierarchicalPolicy, HierarchicalTD3, LandmarkGraphCallback


@pytest.mark.parametrize("cls", [HierarchicalTD3, HierarchicalPolicy, DynamicsEnsemble, DynamicsTrainingCallback, LandmarkGraphCallback])
def test_every_constructor_argument_has_a_param_entry(cls: type) -> None:
    doc = inspect.getdoc(cls) or ""
    names = [name for name in inspect.signature(cls.__init__).parameters if name not in ("self", "args", "kwargs")]
    assert [name for name in names if f":param {name}:" not in doc] == []
