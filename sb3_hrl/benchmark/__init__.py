"""Benchmarks of sb3-hrl: ``python -m sb3_hrl.benchmark speed`` (training cost against SB3's TD3 and against the
arithmetic floor), ``python -m sb3_hrl.benchmark learn`` (success-rate curves from RL-Zoo3 runs), ``soak`` (one long
run's memory and health), ``explore`` (a run's reach and exploration, from its replay buffer) and ``planner`` (what a
landmark planner chooses at a state, against the maze's walls).

``speed``, ``learn`` and ``soak`` read the shipped presets (``hyperparams/<config>.yml``), so they measure exactly what
``python -m rl_zoo3.train --algo hier_td3 -conf hyperparams/<config>.yml`` trains.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path


def saved_file(suffix: str) -> Callable[[str], Path]:
    """``argparse`` type of a file that SB3 saved: ``path`` itself or, as SB3's loaders also accept, ``path.<suffix>``.

    A missing file is a usage error that names the path as given, not a traceback from the loader (whose message
    names ``path.<suffix>``, a file the user never typed).
    """

    def existing(text: str) -> Path:
        for path in (Path(text), Path(f"{text}.{suffix}")):
            if path.is_file():
                return path
        raise argparse.ArgumentTypeError(f"no such file: {text}")

    return existing
