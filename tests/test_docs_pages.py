"""The documentation pages name only what exists.

Parsed from ``README.md``, ``docs/*.md`` and ``docs/methods/*.md``, and checked against the code:

- **arguments**: inside inline code and code blocks, every ``name=`` that is not a keyword of a call to something
  else (``gym.make(..., xy_noise_sigma=0.0)``, ``dict(...)``) is an argument of ``HierarchicalTD3``, a
  ``dynamics_kwargs`` key, or an argument of the task envs (``evaluate=True``); and an inline-code word such as
  ``landmark_refresh_freq`` that ends like a family of ``HierarchicalTD3`` arguments (a suffix that two or more of
  them share: ``_coef``, ``_freq``, ``_precision``, ...) is one of those names too;
- **preset files**: every ``hyperparams/<name>.yml`` (or a bare ``<name>.yml``) is a file of ``hyperparams/`` (or
  ``sb3_hrl/benchmark/``);
- **benchmark flags**: every ``--flag`` of a ``python -m sb3_hrl.benchmark <command> ...`` line (continuations
  included) is an option of that command's parser;
- **stated defaults**: a ``name=value`` in inline code followed by "(default" or ", default" is the default of that
  ``HierarchicalTD3`` argument (for ``dynamics_kwargs={...}``, of each key given);
- **per-task values**: the per-task tables of ``docs/usage.md`` (ACLG and GCMR) and ``docs/methods/higl.md`` (HIGL)
  state, for every id of a row, the values of that id's zoo block (``sb3_hrl.presets.block``, which is what
  ``method_kwargs`` returns): landmark counts, shifts, c, noise, the GCMR coefficients, the steps;
- **the repository root**: a page whose shell commands use a path of the repository (``hyperparams/``,
  ``benchmarks/``, ``docs/``, ``tests/``) says that they run from the repository root;
- **cross-references**: every Markdown link to a page (``[text](page.md#anchor)``, ``[text](#anchor)``) names a page
  that exists and, with an anchor, a heading on it; and a section named in prose after "see" or "under" (a
  capitalised phrase, not a link: "see Design choices") is the title of a heading on some page.
"""

from __future__ import annotations

import argparse
import ast
import collections
import importlib
import inspect
import re
from pathlib import Path

import gymnasium as gym
import pytest

from sb3_hrl import DynamicsEnsemble, HierarchicalTD3
from sb3_hrl.envs.tasks import ALL_TASKS
from sb3_hrl.gcmr import DYNAMICS_DATA_DEFAULTS, DYNAMICS_MODEL_KWARGS
from sb3_hrl.presets import block

ROOT = Path(__file__).resolve().parent.parent
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md")), *sorted((ROOT / "docs" / "methods").glob("*.md"))]
PAGE_IDS = [str(page.relative_to(ROOT)) for page in PAGES]
CALLS_OF_THE_ALGORITHM = {"HierarchicalTD3", "load", "method_kwargs"}

FENCE = re.compile(r"^(`{3,})([^\n]*)\n(.*?)^\1[ \t]*$", re.M | re.S)
INLINE = re.compile(r"`([^`\n]+)`")
KEYWORD = re.compile(r"(?<![\w.$/-])([a-z][a-z0-9]*(?:_[a-z0-9]+)*)=(?!=)")
SNAKE_WORD = re.compile(r"[a-z][a-z0-9]*(?:_[a-z0-9]+)+")
PRESET_FILE = re.compile(r"(?<![\w<*/.-])((?:[\w.-]+/)*)([a-z0-9_]+)\.yml\b")
BENCHMARK_CALL = re.compile(r"python -m sb3_hrl\.benchmark\s+([a-z_]+)((?:\\\n|[^\n`])*)")
FLAG = re.compile(r"(?<![\w-])(--[a-z][a-z0-9-]*)")
LINK = re.compile(r"(?<!!)\[[^\]]*\]\(([^)\s]+)\)")
HEADING = re.compile(r"^(#{1,6})\s+(.+?)\s*$", re.M)
STATED_DEFAULT = re.compile(r"`([a-z][a-z0-9_]*)=([^`]+)`\s*(?:\(default|, default)")
NUMBER = re.compile(r"(?<![\w.])[-+]?\d+(?:\.\d+)?(?:e[-+]?\d+)?k?(?![\w.])")
TASK_ID = re.compile(r"`([A-Za-z0-9_]+-v\d+)`")
REPOSITORY_PATH = re.compile(r"(?<![\w/.-])(?:hyperparams|benchmarks|docs|tests)/")
PROSE_SECTION = re.compile(r"\b(?:see|under)\s+\*?([A-Z][\w+-]*(?:\s+[a-z][\w-]*){0,4})\*?(?=\s*[),.;:])")


def split(text: str) -> tuple[str, list[str], list[str]]:
    """The prose (fences and inline code removed), the inline-code spans and the code blocks of a page.
    Blocks of Sphinx directives (```` ```{toctree} ````, ```` ```{eval-rst} ````) are neither."""
    blocks = [body for _, info, body in FENCE.findall(text) if not info.strip().startswith("{")]
    rest = FENCE.sub("", text)
    return INLINE.sub("", rest), INLINE.findall(rest), blocks


def callee(code: str, position: int) -> str | None:
    """The name of the call whose parentheses enclose ``position`` in ``code`` (None at the top level)."""
    depth = 0
    for index in range(position - 1, -1, -1):
        if code[index] == ")":
            depth += 1
        elif code[index] == "(":
            if depth == 0:
                name = re.search(r"([\w.]+)\s*$", code[:index])
                return name.group(1) if name else ""
            depth -= 1
    return None


def argument_names() -> set[str]:
    names = set(inspect.signature(HierarchicalTD3).parameters) | set(DYNAMICS_MODEL_KWARGS) | set(DYNAMICS_DATA_DEFAULTS)
    for env_id in ALL_TASKS:
        spec = gym.spec(env_id)
        entry = spec.entry_point
        if isinstance(entry, str):
            module, _, name = entry.partition(":")
            entry = getattr(importlib.import_module(module), name)
        names |= set(inspect.signature(entry).parameters) | set(spec.kwargs)
    return names


def argument_families() -> set[str]:
    """Name endings that two or more ``HierarchicalTD3`` arguments share (``coef``, ``freq``, ...)."""
    counts = collections.Counter(name.rsplit("_", 1)[1] for name in inspect.signature(HierarchicalTD3).parameters if "_" in name)
    return {ending for ending, count in counts.items() if count >= 2}


def argument_claims(text: str, families: set[str]) -> set[str]:
    _, spans, blocks = split(text)
    claims = set()
    for code in [*spans, *blocks]:
        for match in KEYWORD.finditer(code):
            name = callee(code, match.start())
            if name is None or name.rsplit(".", 1)[-1] in CALLS_OF_THE_ALGORITHM:
                claims.add(match.group(1))
    claims |= {span for span in spans if SNAKE_WORD.fullmatch(span) and span.rsplit("_", 1)[1] in families}
    return claims


def preset_claims(text: str) -> set[str]:
    _, spans, blocks = split(text)
    return {folder + name + ".yml" for code in [*spans, *blocks] for folder, name in PRESET_FILE.findall(code)}


def benchmark_calls(text: str) -> list[tuple[str, set[str]]]:
    _, spans, blocks = split(text)
    return [(command, set(FLAG.findall(rest))) for code in [*spans, *blocks] for command, rest in BENCHMARK_CALL.findall(code)]


def benchmark_parser(command: str) -> argparse.ArgumentParser | None:
    try:
        module = importlib.import_module(f"sb3_hrl.benchmark.{command}")
    except ImportError:
        return None
    if not hasattr(module, "add_arguments"):
        return None
    parser = argparse.ArgumentParser()
    module.add_arguments(parser)
    return parser


def default_problems(text: str) -> list[str]:
    """Stated defaults (``name=value`` (default)) that are not the code's."""
    defaults = {name: p.default for name, p in inspect.signature(HierarchicalTD3).parameters.items()}
    dynamics = {name: p.default for name, p in inspect.signature(DynamicsEnsemble).parameters.items()}
    dynamics.update(DYNAMICS_DATA_DEFAULTS)
    problems = []
    for name, value in STATED_DEFAULT.findall(text):
        stated = ast.literal_eval(value)
        if name == "dynamics_kwargs" and isinstance(stated, dict):
            problems += [f"dynamics_kwargs {key}={item!r}: the default is {dynamics.get(key)!r}"
                         for key, item in stated.items() if dynamics.get(key) != item]
        elif name not in defaults or defaults[name] != stated:
            problems.append(f"{name}={stated!r}: the default is {defaults.get(name, 'no such argument')!r}")
    return problems


def slug(title: str) -> str:
    """MyST's heading anchor (``myst_heading_anchors``): the rendered text, lower case, punctuation dropped."""
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", title).replace("`", "").replace("*", "")
    return re.sub(r"[^\w\- ]", "", text.strip().lower()).replace(" ", "-")


def headings(page: Path) -> list[str]:
    prose = FENCE.sub("", page.read_text(encoding="utf-8"))
    return [title for _, title in HEADING.findall(prose)]


def link_problems(page: Path, text: str) -> list[str]:
    prose, _, _ = split(text)
    problems = []
    for target in LINK.findall(prose):
        if re.match(r"[a-z]+:", target):  # http:, https:, mailto:
            continue
        path, _, anchor = target.partition("#")
        if path and not path.endswith(".md"):
            continue  # images, data files, folders: not pages
        linked = (page.parent / path).resolve() if path else page
        if not linked.is_file():
            problems.append(f"{target}: no page {path}")
        elif anchor and anchor not in {slug(title) for title in headings(linked)}:
            problems.append(f"{target}: no heading with anchor #{anchor} on {linked.name}")
    return problems


def section_problems(text: str, titles: set[str]) -> list[str]:
    prose, _, _ = split(text)
    prose = LINK.sub("", prose)
    return [f"'{m.group(0)}': no heading '{m.group(1)}'" for m in PROSE_SECTION.finditer(prose)
            if re.sub(r"\s+", " ", m.group(1)) not in titles]


@pytest.fixture(scope="module")
def known_arguments() -> set[str]:
    return argument_names()


@pytest.mark.parametrize("page", PAGES, ids=PAGE_IDS)
def test_every_argument_a_page_names_exists(page: Path, known_arguments: set[str]) -> None:
    claims = argument_claims(page.read_text(encoding="utf-8"), argument_families())
    assert sorted(claims - known_arguments) == []


@pytest.mark.parametrize("page", PAGES, ids=PAGE_IDS)
def test_every_preset_file_a_page_names_exists(page: Path) -> None:
    missing = []
    for path in preset_claims(page.read_text(encoding="utf-8")):
        where = [ROOT / path] if "/" in path else [ROOT / "hyperparams" / path, ROOT / "sb3_hrl" / "benchmark" / path]
        if not any(candidate.is_file() for candidate in where):
            missing.append(path)
    assert sorted(missing) == []


@pytest.mark.parametrize("page", PAGES, ids=PAGE_IDS)
def test_every_benchmark_flag_a_page_names_exists(page: Path) -> None:
    problems = []
    for command, flags in benchmark_calls(page.read_text(encoding="utf-8")):
        parser = benchmark_parser(command)
        if parser is None:
            problems.append(f"python -m sb3_hrl.benchmark {command}: no such command")
            continue
        options = {option for action in parser._actions for option in action.option_strings}
        problems += [f"python -m sb3_hrl.benchmark {command} {flag}" for flag in sorted(flags - options)]
    assert problems == []


@pytest.mark.parametrize("page", PAGES, ids=PAGE_IDS)
def test_every_stated_default_is_the_code_s(page: Path) -> None:
    assert default_problems(page.read_text(encoding="utf-8")) == []


@pytest.mark.parametrize("page", PAGES, ids=PAGE_IDS)
def test_every_cross_reference_resolves(page: Path) -> None:
    titles = {re.sub(r"[`*]", "", title) for other in PAGES for title in headings(other)}
    text = page.read_text(encoding="utf-8")
    assert link_problems(page, text) + section_problems(text, titles) == []


def _largest(value: float | list[float]) -> float:
    return max(value) if isinstance(value, list) else value


# The per-task tables: page, the start of the table's header, the preset whose blocks it states, and per column the
# numbers that the column's cell states, in order, from one id's block.
PER_TASK_TABLES: dict[str, tuple[str, str, dict[str, object]]] = {
    "docs/usage.md": ("| task | steps |", "aclg_gcmr", {
        "steps": lambda b: [b["n_timesteps"]],
        "c, subgoals": lambda b: [b["subgoal_freq"], _largest(b["subgoal_range"])],
        "sigma high / low": lambda b: [b["high_noise_sigma"], b["low_noise_sigma"]],
        "reward scale high / low": lambda b: [b["high_reward_scale"], b["low_reward_scale"]],
        "lambda_adj, margins": lambda b: [b["adjacency_coef"], *b["adjacency_margins"]],
        "landmarks, shift": lambda b: [b["n_coverage_landmarks"], b["n_novelty_landmarks"], b["landmark_shift"]],
        "delta_sg": lambda b: [b["soft_relabel_shift"]],
        "lambda_gp": lambda b: [b["gradient_penalty_coef"]],
        "lambda_osrp": lambda b: [b["rollout_planning_coef"]],
        "model start / every, GCMR start": lambda b: [b["dynamics_start_step"], b["dynamics_train_freq"], b["gcmr_start_step"]],
    }),
    "docs/methods/higl.md": ("| task | landmarks", "higl", {
        "landmarks (coverage + novelty)": lambda b: [b["n_coverage_landmarks"], b["n_novelty_landmarks"]],
        "pseudo-landmark shift": lambda b: [b["landmark_shift"]],
        "zoo steps": lambda b: [b["n_timesteps"]],
    }),
}  # fmt: skip


def stated_numbers(cell: str) -> list[float]:
    """The numbers of a table cell, ``20k`` as 20000, ``+-10`` as 10, a parenthesised ``(factor 0.7)`` left out."""
    cell = re.sub(r"\(factor [^)]*\)", "", cell).replace("+-", "")
    return [float(text[:-1]) * 1000 if text.endswith("k") else float(text) for text in NUMBER.findall(cell)]


def per_task_problems(text: str, header: str, preset: str, columns: dict[str, object]) -> list[str]:
    """Where a per-task table states another value than the zoo block of an id of its row."""
    lines = [line for line in text.splitlines() if line.startswith("|")]
    start = next(index for index, line in enumerate(lines) if line.startswith(header))
    names = [cell.strip() for cell in lines[start].strip("|").split("|")]
    problems = []
    for line in lines[start + 2 :]:
        cells = dict(zip(names, (cell.strip() for cell in line.strip("|").split("|"))))
        if not cells.get(names[0], "").startswith("`"):
            break
        ids = TASK_ID.findall(cells[names[0]])
        for column, expected in columns.items():
            stated = stated_numbers(cells[column])
            for position, env_id in enumerate(ids):
                # A cell with one number per id ("5e5, 1e6") states the id's own.
                want = expected(block(env_id, preset))
                mine = stated[position * len(want) : (position + 1) * len(want)] if len(stated) == len(want) * len(ids) else stated
                if [round(value, 6) for value in mine] != [round(float(value), 6) for value in want]:
                    problems.append(f"{env_id} {column}: the page says {cells[column]!r}, the {preset} block {want}")
    return problems


@pytest.mark.parametrize("page", list(PER_TASK_TABLES))
def test_every_per_task_value_is_the_presets(page: str) -> None:
    header, preset, columns = PER_TASK_TABLES[page]
    assert per_task_problems((ROOT / page).read_text(encoding="utf-8"), header, preset, columns) == []


@pytest.mark.parametrize("page", PAGES, ids=PAGE_IDS)
def test_a_page_with_repository_paths_in_its_commands_names_the_repository_root(page: str) -> None:
    text = page.read_text(encoding="utf-8")
    commands = [body for _, info, body in FENCE.findall(text) if info.strip() in ("bash", "sh", "")]
    if any(REPOSITORY_PATH.search(body) for body in commands):
        assert "repository root" in text


# The checks fail on what they are meant to catch: the pages as they were before these tests existed.
DESIGN_CHOICES = """# GCMR

- **Dynamics ensemble**: early stopping (see *Model training* under
  Design choices, and the `dynamics/*` health keys under Logger keys).

| `aclg_gcmr_reference` | every setting of the authors' code (see Design choices) |

bf16 is off by default: `gcmr_precision="float32"` (default), `gcmr_precision="bfloat16"`, `landmark_precison="bfloat16"`, `landmark_update_freq`.
See [the Ant results](../results.md#results-so-far-antmazeu-v0) and [Precision](../usage.md#precision).

```bash
python -m rl_zoo3.train --algo hier_td3 --env AntMazeU-v0 -conf hyperparams/aclg_gcmr_fp16.yml
python -m sb3_hrl.benchmark learn --env AntMazeU-v0 --configs aclg --seeds 1 --first-seeds 1 \\
    --out benchmarks/AntMazeU-v0 --snapshots x
python -m sb3_hrl.benchmark speed --env AntMazeU-v0 --set gradient_steps=-1 --json speed.json
```
"""


def test_the_checks_catch_names_that_do_not_exist(known_arguments: set[str]) -> None:
    page = ROOT / "docs" / "methods" / "gcmr.md"
    titles = {re.sub(r"[`*]", "", title) for other in PAGES for title in headings(other)}
    assert section_problems(DESIGN_CHOICES, titles) == [
        "'under\n  Design choices': no heading 'Design choices'",
        "'see Design choices': no heading 'Design choices'",
    ]
    assert link_problems(page, DESIGN_CHOICES) == [
        "../results.md#results-so-far-antmazeu-v0: no heading with anchor #results-so-far-antmazeu-v0 on results.md"
    ]
    assert sorted(argument_claims(DESIGN_CHOICES, argument_families()) - known_arguments) == [
        "landmark_precison", "landmark_update_freq"
    ]
    assert default_problems(DESIGN_CHOICES) == ["gcmr_precision='float32': the default is 'auto'"]
    assert preset_claims(DESIGN_CHOICES) == {"hyperparams/aclg_gcmr_fp16.yml"}
    assert not (ROOT / "hyperparams" / "aclg_gcmr_fp16.yml").exists()
    calls = dict(benchmark_calls(DESIGN_CHOICES))
    options = {option for action in benchmark_parser("learn")._actions for option in action.option_strings}
    assert sorted(calls["learn"] - options) == ["--first-seeds", "--snapshots"]
    assert "--set" in calls["speed"] and calls["speed"] <= {o for a in benchmark_parser("speed")._actions for o in a.option_strings}


HIGL_ROW_BEFORE = """
| task | landmarks (coverage + novelty) | pseudo-landmark shift | zoo steps |
|---|---|---|---|
| `PointMaze_UMaze-v3`, `PointMaze_Medium-v3` | 20 + 20 | 0.5 | 5e5 |
"""


def test_the_per_task_check_catches_the_landmark_counts_of_the_stock_mazes() -> None:
    header, preset, columns = PER_TASK_TABLES["docs/methods/higl.md"]
    assert per_task_problems(HIGL_ROW_BEFORE, header, preset, columns) == [
        "PointMaze_UMaze-v3 landmarks (coverage + novelty): the page says '20 + 20', the higl block [60, 60]",
        "PointMaze_Medium-v3 landmarks (coverage + novelty): the page says '20 + 20', the higl block [60, 60]",
    ]
