"""GCMR's step split into its terms, for ``python -m sb3_hrl.benchmark speed --split-gcmr``.

A term's cost is what the step saves without it: each term has a variant of the configuration that drops it and
nothing else, timed in the same interleaved rounds, and its cost is the median over rounds of the step time of the
run it is measured against minus the variant's. Differences of whole steps charge a term everything it costs,
the backward passes its loss adds to another update included, which timing the term's own functions would miss.

- ``extra_critic_updates``: the critic updates beyond the first of each env step (``critic_updates_per_step``
  1, with the penalty on that one update, so that the penalty still runs once per step);
- ``gradient_penalty``: the penalty, its double backprop and its bound L_r through the model, against the run
  with one critic update per step (the ``penalty_bound`` section times L_r alone);
- ``rollout_planning``: the planning term of the low-level actor;
- ``model_correction``: the model-based correction of the high level, against HIRO's correction.

The dynamics model's training is timed as its own section of the full run; on the warm-up's little data it is far
from its cost on a full buffer, which the report gives from the FLOP model beside it.
"""

from __future__ import annotations

import statistics
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from sb3_hrl.relabel import MODEL_CORRECTIONS


@dataclass(frozen=True)
class Term:
    """
    One of GCMR's terms and the variant of a configuration that drops it.

    :param name: Its key in the report.
    :param without: Constructor arguments of the variant.
    :param versus: The term whose variant the cost is measured against (``None``: the full configuration).
    :param needs: The configuration's argument that must be set for it to have the term.
    """

    name: str
    without: Mapping[str, Any]
    versus: str | None
    needs: str


TERMS: tuple[Term, ...] = (
    Term(
        "extra_critic_updates", {"critic_updates_per_step": 1, "gradient_penalty_freq": 1}, None, "gradient_penalty_coef"
    ),
    Term("gradient_penalty", {"gradient_penalty_coef": 0.0}, "extra_critic_updates", "gradient_penalty_coef"),
    Term("rollout_planning", {"rollout_planning_coef": 0.0}, None, "rollout_planning_coef"),
    Term("model_correction", {"correction": "hiro"}, None, "correction"),
)
SEPARATOR = "-no_"
"""A variant's name: ``<config>-no_<term>``."""


def has_term(term: Term, block: Mapping[str, Any]) -> bool:
    """Whether a configuration's constructor arguments switch the term on."""
    if term.needs == "correction":
        return block.get("correction") in MODEL_CORRECTIONS
    return float(block.get(term.needs, 0.0)) > 0


def variants(name: str, block: Mapping[str, Any]) -> list[tuple[str, dict[str, Any]]]:
    """The variants of configuration ``name`` (its constructor arguments ``block``): (variant name, overrides)."""
    return [(f"{name}{SEPARATOR}{term.name}", dict(term.without)) for term in TERMS if has_term(term, block)]


def split(runs: list[dict[str, Any]], steps: int) -> dict[str, dict[str, Any]]:
    """
    Per configuration with variants: each term's ms per env step and share of the full step (medians of the
    within-round differences), and the full step's dynamics training in the window.

    :param runs: The speed command's runs (``config``, ``seed`` = round, ``steps_per_s``, ``sections_s``).
    :param steps: Timed steps per run.
    """
    step_ms = {(run["config"], run["seed"]): 1000 / run["steps_per_s"] for run in runs}
    configs = {run["config"].split(SEPARATOR)[0] for run in runs if SEPARATOR in run["config"]}
    report = {}
    for config in sorted(configs):
        rounds = sorted(seed for name, seed in step_ms if name == config)
        terms = {}
        for term in TERMS:
            variant = f"{config}{SEPARATOR}{term.name}"
            against = config if term.versus is None else f"{config}{SEPARATOR}{term.versus}"
            paired = [seed for seed in rounds if (variant, seed) in step_ms and (against, seed) in step_ms]
            if not paired:
                continue
            cost = statistics.median(step_ms[against, seed] - step_ms[variant, seed] for seed in paired)
            full = statistics.median(step_ms[config, seed] for seed in paired)
            terms[term.name] = {"ms_per_step": cost, "share_of_step": cost / full}
        full_runs = [run for run in runs if run["config"] == config]

        def section_ms(section: str) -> float:
            return statistics.median(1000 * run["sections_s"].get(section, 0.0) / steps for run in full_runs)

        report[config] = {
            "step_ms": statistics.median(step_ms[config, seed] for seed in rounds),
            "terms": terms,
            "penalty_bound_ms": section_ms("penalty_bound"),
            "dynamics_window_ms": section_ms("dynamics"),
        }
    return report
