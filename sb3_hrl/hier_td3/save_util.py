"""What a HierarchicalTD3 zip holds, the checks a zip passes before SB3 builds a model from it, and atomic writes.

SB3's ``load`` reports a zip of another algorithm, a missing entry or a feature switched at load time deep
inside the model it builds (a missing entry ends in ``KeyError: 'policy.optimizer'``, from SB3's patch for old
DQN zips); these checks read the zip first and name the problem and the fix.
"""

from __future__ import annotations

import os
import pathlib
import uuid
import warnings
from collections.abc import Callable
from typing import Any

from sb3_hrl.dynamics import MAX_LOGVAR
from sb3_hrl.hier_td3.policies import HierarchicalPolicy
from sb3_hrl.relabel import MODEL_CORRECTIONS

POLICY_STATE_DICTS = (
    "policy",
    "policy.high.actor_optimizer",
    "policy.high.critic_optimizer",
    "policy.low.actor_optimizer",
    "policy.low.critic_optimizer",
)
"""The state dicts every model saves: both levels' networks and their four optimizers."""
DYNAMICS_DEFAULTS_BEFORE_0_2 = {
    "nll_beta": 0.0,
    "max_logvar": MAX_LOGVAR,
    "weight_decay": 0.0,
    "normalize_targets": False,
    "stop_metric": "mse",
    "eval_every": 5,
    "patience": 4,
    "max_updates": None,
}
"""Every dynamics-model setting whose default changed in 0.2.0, with the value a zip saved before trained with: plain
NLL with the log-variance cap 0.5, no weight decay, raw targets, early stopping on the held-out MSE checked every 5th
epoch with patience 4, no bound on a round's Adam steps. (0.1's stop kept the last weights; 0.2.0 rolls each member
back to its best check, which no setting turns off.)"""
FEATURE_SWITCHES = ("correction", "adjacency_coef", "landmark_loss", "gradient_penalty_coef", "rollout_planning_coef")
"""The arguments that decide which auxiliary networks a model has."""


def auxiliary_networks(settings: dict[str, Any]) -> list[str]:
    """State dicts beyond the policy that a model with these settings trains and saves (one place decides)."""
    names = []
    if settings["adjacency_coef"] > 0 or settings["landmark_loss"] == "higl":
        names += ["adjacency_network", "adjacency_optimizer"]
    if settings["landmark_loss"] is not None:
        names += ["rnd", "rnd.optimizer"]
    gcmr_terms = settings["gradient_penalty_coef"] > 0 or settings["rollout_planning_coef"] > 0
    if settings["correction"] in MODEL_CORRECTIONS or gcmr_terms:
        names += ["dynamics", "dynamics.optimizer"]
    return names


def check_saved_model(
    path: Any, data: dict[str, Any] | None, params: dict[str, Any], overrides: dict[str, Any], defaults: dict[str, Any]
) -> None:
    """Raise a ValueError naming the problem unless ``path`` is a complete HierarchicalTD3 zip whose networks
    match the features ``load(**overrides)`` would build (``defaults``: the constructor's, for older zips)."""
    if data is None:
        raise ValueError(f"{path} holds no model data: the file is truncated or was not written by save().")
    policy_class = data.get("policy_class")
    if not (isinstance(policy_class, type) and issubclass(policy_class, HierarchicalPolicy)):
        saved_by = getattr(policy_class, "__name__", "an unknown policy")
        raise ValueError(f"{path} was not saved by HierarchicalTD3 (its policy is {saved_by}); load it with the algorithm that saved it.")
    saved = {key: data.get(key, defaults[key]) for key in FEATURE_SWITCHES}
    requested = {**saved, **{key: overrides[key] for key in FEATURE_SWITCHES if key in overrides}}
    if auxiliary_networks(saved) != auxiliary_networks(requested):
        changed = {key: (saved[key], requested[key]) for key in FEATURE_SWITCHES if saved[key] != requested[key]}
        raise ValueError(
            f"{path} was saved with {saved}, whose networks are {auxiliary_networks(saved) or 'none beyond the policy'}; "
            f"the arguments given to load() change {', '.join(f'{k} {a!r} -> {b!r}' for k, (a, b) in changed.items())}, "
            f"which needs {auxiliary_networks(requested) or 'none'}. Load without them (features cannot be switched "
            "on or off at load time) and build a new model to train with other features."
        )
    missing = [name for name in (*POLICY_STATE_DICTS, *auxiliary_networks(saved)) if name not in params]
    if missing:
        entries = ", ".join(f"{name}.pth" for name in missing)
        raise ValueError(f"{path} lacks the entries {entries}: the file is incomplete or was edited; save the model again.")


def warn_changed_dynamics_defaults(path: Any, data: dict[str, Any], overrides: dict[str, Any], defaults: dict[str, Any]) -> None:
    """Warn when a zip saved before 0.2.0 (it records no ``sb3_hrl_version``) has a dynamics model whose settings
    took a default that has changed since: it loads with the new default, which changes its predictions (the
    log-variance cap) and its further training; the warning gives the ``load`` argument that keeps the old.
    ``dynamics_kwargs`` given to ``load`` replace the saved ones, so the keys they leave out are checked."""
    saved = {key: data.get(key, defaults[key]) for key in FEATURE_SWITCHES}
    if "sb3_hrl_version" in data or "dynamics" not in auxiliary_networks(saved):
        return
    given = overrides.get("dynamics_kwargs", data.get("dynamics_kwargs")) or {}
    previous = {key: value for key, value in DYNAMICS_DEFAULTS_BEFORE_0_2.items() if key not in given}
    if previous:
        warnings.warn(
            f"{path} was saved before sb3-hrl 0.2.0, whose dynamics-model defaults changed; it loads with the new ones. "
            f"To keep the settings it trained with, load it with dynamics_kwargs={ {**given, **previous} !r}.",
            stacklevel=3,
        )


def write_atomically(path: str | pathlib.Path, suffix: str, write: Callable[[pathlib.Path], None]) -> None:
    """Let ``write`` fill a hidden temporary file beside ``path`` (SB3 adds ``suffix`` to a bare name), then
    rename it into place: the rename is atomic, so readers see the old file or the complete new one.

    Each save has its own temporary name (process id and a random part), so processes saving to one path do not
    collide (the last rename wins); a failed save removes its temporary file. The file is created by ``write``,
    so it gets the permissions of any file the user creates.
    """
    final = pathlib.Path(path)
    final = final if final.suffix else final.with_suffix(suffix)
    if final.is_dir():
        raise IsADirectoryError(f"Cannot save to {final}: it is a directory. Give a file path, e.g. {final / ('model' + suffix)}.")
    partial = final.with_name(f".{final.name}.{os.getpid()}-{uuid.uuid4().hex[:8]}.partial")
    try:
        write(partial)
        os.replace(partial, final)
    except BaseException:
        partial.unlink(missing_ok=True)
        raise
