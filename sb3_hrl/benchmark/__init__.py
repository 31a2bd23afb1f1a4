"""Benchmarks of sb3-hrl: ``python -m sb3_hrl.benchmark speed`` (training cost against SB3's TD3 and against the
arithmetic floor), ``python -m sb3_hrl.benchmark learn`` (success-rate curves from RL-Zoo3 runs), ``soak`` (one long
run's memory and health), ``explore`` (a run's reach and exploration, from its replay buffer) and ``planner`` (what a
landmark planner chooses at a state, against the maze's walls).

``speed``, ``learn`` and ``soak`` read the shipped presets (``hyperparams/<config>.yml``), so they measure exactly what
``python -m rl_zoo3.train --algo hier_td3 -conf hyperparams/<config>.yml`` trains.
"""
