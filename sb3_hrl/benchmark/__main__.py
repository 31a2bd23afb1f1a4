"""Command line of the benchmarks: ``python -m sb3_hrl.benchmark {speed,learn,results,soak,explore,planner,refit,estimates} ...`` (``--help`` on each)."""

from __future__ import annotations

import argparse
from collections.abc import Sequence

from sb3_hrl.benchmark import estimates, explore, learn, planner, refit, results, soak, speed


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m sb3_hrl.benchmark", description="Benchmarks of sb3-hrl.")
    commands = parser.add_subparsers(dest="command", required=True)
    for name, module, summary in (
        ("speed", speed, "env steps/s, time split and arithmetic floor of each configuration, against SB3's TD3"),
        ("learn", learn, "success-rate curves of RL-Zoo3 runs: one CSV per (configuration, seed), a PNG by method"),
        ("results", results, "the learn runs of a task in a folder as one Markdown table, one row per method; --plot redraws its PNG"),
        ("soak", soak, "one long run: memory, speed, the size of every growable structure and weight health over time"),
        ("explore", explore, "from a run's replay buffer: how well its low level reaches subgoals, how far it got in the maze"),
        ("planner", planner, "what a landmark model's planner chooses where its evaluation episode ends, against the walls"),
        ("refit", refit, "a GCMR run's dynamics-model rounds replayed on its saved buffer, under other model settings"),
        ("estimates", estimates, "what each of GCMR's sample sizes keeps at smaller sizes, on a run's model and buffer"),
    ):
        sub = commands.add_parser(
            name, help=summary, description=module.__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
        )
        module.add_arguments(sub)
        sub.set_defaults(func=module.main)
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    raise SystemExit(main())
