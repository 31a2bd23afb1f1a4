"""The results tables of the README and the docs equal what ``python -m sb3_hrl.benchmark results`` prints from
the committed CSVs: each table follows a fenced block whose last line is that command (with ``--windows``, the
window table)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from sb3_hrl.benchmark.results import (
    FIRST_SUCCESS_COLUMNS, first_success_rows, markdown, step_bounds, summary_rows, window_table,
)  # fmt: skip

ROOT = Path(__file__).resolve().parents[1]
PAGES = ("README.md", "docs/results.md")
COMMAND = re.compile(
    r"python -m sb3_hrl\.benchmark results --env (?P<env>\S+) --out (?P<out>\S+)(?: --windows (?P<windows>\S+))?"
)


def printed(env_id: str, out: str, windows: str | None) -> list[str]:
    """The lines the page's ``results`` command prints: the summary table, or the window table."""
    if windows is None:
        return markdown(summary_rows(env_id, ROOT / out)).splitlines()
    columns, rows = window_table(env_id, ROOT / out, step_bounds(windows))
    return markdown(rows, columns).splitlines()


def command_tables(text: str) -> list[tuple[str, str, str | None, list[str]]]:
    """(env, out, windows or None, table lines) of each fenced block whose last line is the ``results`` command; the
    table is the run of ``|`` lines after the block and its blank lines (empty where none follows)."""
    lines = text.splitlines()
    found = []
    opening = None
    for number, line in enumerate(lines):
        if not line.startswith("```"):
            continue
        if opening is None:
            opening = number
            continue
        body = [row for row in lines[opening + 1 : number] if row.strip()]
        opening = None
        match = COMMAND.fullmatch(body[-1].strip()) if body else None
        if match is None:
            continue
        after = number + 1
        while after < len(lines) and not lines[after].strip():
            after += 1
        table = []
        while after < len(lines) and lines[after].startswith("|"):
            table.append(lines[after].rstrip())
            after += 1
        found.append((match["env"], match["out"], match["windows"], table))
    return found


def test_command_tables_are_found_with_their_tables() -> None:
    page = "text\n\n```bash\npython -m sb3_hrl.benchmark results --env A-v0 --out benchmarks/A-v0\n```\n\n| a |\n|---|\n\nafter\n"
    page += "```bash\npython -m sb3_hrl.benchmark learn --env B-v0\n```\n| b |\n"  # not the results command
    page += "```bash\npython -m sb3_hrl.benchmark results --env C-v0 --out benchmarks/C-v0 --windows 5,8\n```\n| c |\n"
    assert command_tables(page) == [
        ("A-v0", "benchmarks/A-v0", None, ["| a |", "|---|"]), ("C-v0", "benchmarks/C-v0", "5,8", ["| c |"])
    ]


@pytest.mark.parametrize("page", PAGES)
def test_results_tables_equal_the_results_command(page: str) -> None:
    for env_id, out, windows, table in command_tables((ROOT / page).read_text()):
        assert table, f"{page}: no table follows the `results` command of {env_id}"
        expected = printed(env_id, out, windows)
        command = f"python -m sb3_hrl.benchmark results --env {env_id} --out {out}"
        command += f" --windows {windows}" if windows else ""
        for number, (shown, line) in enumerate(zip(table, expected)):
            assert shown == line, (
                f"{page}, the {env_id} table, line {number + 1} differs from what `{command}` prints:\n"
                f"  page:    {shown}\n  command: {line}"
            )
        assert len(table) == len(expected), (
            f"{page}, the {env_id} table has {len(table) - 2} rows, `results` prints {len(expected) - 2}: "
            f"{'extra on the page' if len(table) > len(expected) else 'missing on the page'}: "
            f"{(table[len(expected):] or expected[len(table):])}"
        )


WHICH_METHOD = re.compile(r"<!-- which-method: [^\n]*-->\n(?P<table>.*?)\n<!-- /which-method -->", re.S)


def test_which_method_rows_equal_the_first_success_command() -> None:
    match = WHICH_METHOD.search((ROOT / "README.md").read_text())
    assert match, "README.md: no which-method table between its markers"
    header, rule, *rows = match["table"].splitlines()
    assert [header, rule] == markdown([], FIRST_SUCCESS_COLUMNS).splitlines()
    tasks = list(dict.fromkeys(row.split(" | ")[0].strip("| `") for row in rows))
    expected = [
        line
        for task in tasks
        for line in markdown(first_success_rows(task, ROOT / "benchmarks" / task), FIRST_SUCCESS_COLUMNS).splitlines()[2:]
    ]
    assert rows == expected, (
        "README.md's which-method rows differ from `python -m sb3_hrl.benchmark results --env <task> --out "
        f"benchmarks/<task> --first-success`:\n  page:    {rows}\n  command: {expected}"
    )
