"""``python -m sb3_hrl.benchmark speed``: env steps per second of each configuration, where the time goes, and how
far a step is from its arithmetic floor, against SB3's ``TD3`` measured in the same run.

Each (configuration, repeat) trains in a fresh process: the peak memory is that configuration's alone and no
state carries over. Repeats are interleaved (td3, A, B, ..., td3, A, B, ...) so that a slow phase of a shared
machine hits every configuration alike, and each ratio to td3 is taken within one round before the median.

A run first trains ``warmup_steps`` steps with every start step (``learning_starts``, ``landmark_start_step``,
``dynamics_start_step``, ``gcmr_start_step``) moved to half of it, so that each feature (landmark graph,
dynamics model, gradient penalty, planning) is on, then times ``steps`` more steps. The time split wraps the
model's own bound methods and the VecEnv; the algorithm is not modified. Sections are exclusive: a refresh of
the landmark graph inside a callback counts as landmark refresh, not as callback time. With ``--count-launches``
the first repeat trains as many steps again, untimed, counting kernel launches and host syncs per section
(``sb3_hrl.benchmark.dispatch``).
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import importlib
import inspect
import json
import multiprocessing
import os
import platform
import resource
import statistics
import sys
import time
from collections import defaultdict
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch as th
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv, VecEnvWrapper

from sb3_hrl.benchmark import terms
from sb3_hrl.benchmark.configs import Config, PresetNotFoundError, find_config, model_spec, parse_overrides, read_block
from sb3_hrl.benchmark.dispatch import DispatchCounter, op_overhead
from sb3_hrl.benchmark.flops import hierarchical_step_flops, matmul_rate, td3_step_flops
from sb3_hrl.benchmark.learn import die_with_parent
from sb3_hrl.precision import bf16_capability
from sb3_hrl.relabel import MODEL_CORRECTIONS

DEFAULT_CONFIGS = ("td3", "hiro", "aclg", "gcmr", "aclg_gcmr")
BASELINE = "td3"
START_STEPS = ("landmark_start_step", "dynamics_start_step", "gcmr_start_step")
# (attribute paths on the model, section): the first path the model has is timed, the JSON lists which.
TIMED_METHODS = (
    (("_sample_action",), "collection"),
    (("_store_transition",), "collection"),
    (("train",), "low_update"),  # all of train() outside the sections below: low-level sampling and updates
    (("_train_high",), "high_update"),
    (("_relabel",), "correction"),
    (("landmark_graph.select",), "landmark_selection"),
    (("refresh_landmarks",), "landmark_refresh"),
    (("train_dynamics", "dynamics.fit"), "dynamics"),
    (("_train_adjacency",), "adjacency"),
)
# (module, function, section): module functions timed in the run's own process (GCMR's bound L_r through the model,
# which the penalty computes inside the low-level update).
TIMED_FUNCTIONS = (("sb3_hrl.gcmr", "reward_lipschitz_bound", "penalty_bound"),)
SECTIONS = (
    "env",
    "collection",
    "low_update",
    "penalty_bound",
    "high_update",
    "correction",
    "landmark_selection",
    "dynamics",
    "landmark_refresh",
    "adjacency",
    "callbacks",
    "other",
)
# Sections reported inside the high-level update (the table's "high" includes them).
HIGH_PARTS = ("correction", "landmark_selection")
VEC_ENVS = {"dummy": DummyVecEnv, "subproc": SubprocVecEnv}


class SectionTimer:
    """Exclusive wall time per section: time in a nested section is not counted in the one around it.

    On CUDA every boundary synchronises, so the kernels a section launched are charged to it.
    """

    def __init__(self, device: th.device) -> None:
        self._synchronize = th.cuda.synchronize if device.type == "cuda" else None
        self.seconds: dict[str, float] = defaultdict(float)
        self.calls: dict[str, int] = defaultdict(int)
        self._stack: list[list[Any]] = []  # [section, start of its current exclusive stretch]

    def reset(self) -> None:
        self.seconds.clear()
        self.calls.clear()

    def current(self) -> str:
        """The innermost open section (``"other"`` outside every section)."""
        return self._stack[-1][0] if self._stack else "other"

    def _now(self) -> float:
        if self._synchronize is not None:
            self._synchronize()
        return time.perf_counter()

    @contextlib.contextmanager
    def section(self, name: str) -> Iterator[None]:
        now = self._now()
        if self._stack:
            self.seconds[self._stack[-1][0]] += now - self._stack[-1][1]
        self._stack.append([name, now])
        try:
            yield
        finally:
            now = self._now()
            self.seconds[name] += now - self._stack.pop()[1]
            self.calls[name] += 1
            if self._stack:
                self._stack[-1][1] = now


def timed(timer: SectionTimer, owner: Any, attribute: str, section: str) -> bool:
    """Replace ``owner.attribute`` (a bound method) by a timed wrapper on the instance; False if absent."""
    method = getattr(owner, attribute, None)
    if not callable(method):
        return False

    @functools.wraps(method)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        with timer.section(section):
            return method(*args, **kwargs)

    setattr(owner, attribute, wrapper)
    return True


class TimedVecEnv(VecEnvWrapper):
    """Charges the wrapped VecEnv's stepping and resets to the ``env`` section."""

    def __init__(self, venv: VecEnv, timer: SectionTimer) -> None:
        super().__init__(venv)
        self.timer = timer

    def reset(self) -> Any:
        with self.timer.section("env"):
            return self.venv.reset()

    def step_async(self, actions: Any) -> None:
        with self.timer.section("env"):
            self.venv.step_async(actions)

    def step_wait(self) -> Any:
        with self.timer.section("env"):
            return self.venv.step_wait()


def instrument(model: Any, timer: SectionTimer) -> list[str]:
    """Time the model's methods in ``TIMED_METHODS`` and every callback step; returns the timed paths."""
    done = []
    for paths, section in TIMED_METHODS:
        for path in paths:
            *parents, attribute = path.split(".")
            owner = model
            for parent in parents:
                owner = getattr(owner, parent, None)
            if owner is not None and timed(timer, owner, attribute, section):
                done.append(path)
                break
    init_callback = model._init_callback

    def timed_init_callback(*args: Any, **kwargs: Any) -> Any:
        callback = init_callback(*args, **kwargs)
        timed(timer, callback, "on_step", "callbacks")
        return callback

    model._init_callback = timed_init_callback
    for module_name, function, section in TIMED_FUNCTIONS:
        if timed(timer, importlib.import_module(module_name), function, section):
            done.append(f"{module_name}.{function}")
    return [*done, "callbacks", "env"]


def peak_rss_mb() -> float:
    """Peak resident memory of this process so far, MiB (``ru_maxrss`` is KiB on Linux, bytes on macOS)."""
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / 2**20 if sys.platform == "darwin" else peak / 2**10


def early_starts(algo_class: type, kwargs: dict[str, Any], warmup_steps: int) -> dict[str, int]:
    """Start steps moved to half the warm-up, so every feature is on when the timed steps begin."""
    parameters = inspect.signature(algo_class).parameters
    start = min(kwargs.get("learning_starts", parameters["learning_starts"].default), warmup_steps // 2)
    return {"learning_starts": start, **{name: start for name in START_STEPS if name in parameters}}


def features_on(model: Any) -> dict[str, Any]:
    """What is switched on at the end of the warm-up (only the attributes this model has)."""
    state: dict[str, Any] = {"learning": model.num_timesteps > model.learning_starts}
    if getattr(model, "landmark_loss", None) is not None:
        n_landmarks = model.landmark_graph.n_landmarks
        state["landmarks"] = n_landmarks
        # The novelty landmarks join at the first episode end after landmark_start_step.
        state["landmarks_full"] = n_landmarks == model.n_coverage_landmarks + model.n_novelty_landmarks
    dynamics = getattr(model, "dynamics", None)
    if dynamics is not None:
        state["dynamics_trained"] = bool(dynamics.is_trained)
        if model.dynamics_history:  # the model's health at its last training round
            state["dynamics_health"] = model.dynamics_history[-1]
        if model.gradient_penalty_coef > 0 or model.rollout_planning_coef > 0:
            state["gcmr_active"] = bool(model.gcmr_active)  # the penalty and the planning term
    return state


def model_precisions(model: Any) -> dict[str, str]:
    """The precision each precision argument of this model resolved to, for the computations it runs (``{}``
    for SB3's TD3): GCMR's where it corrects with networks or has a dynamics model, the landmarks' where it
    plans with landmarks."""
    # The relabeling runs under gcmr_precision whatever the correction, as do the GCMR terms; "none" and "hac"
    # evaluate no network.
    corrects_with_networks = getattr(model, "correction", "none") in ("hiro", *MODEL_CORRECTIONS)
    in_use = {
        "gcmr_precision": corrects_with_networks or getattr(model, "dynamics", None) is not None,
        "landmark_precision": getattr(model, "landmark_loss", None) is not None,
    }
    return {name: model.precisions[name] for name, used in in_use.items() if used}


def reduced_precision(model: Any) -> list[str]:
    """The precision arguments below float32 that change a computation of this model (``[]`` for SB3's TD3)."""
    return [name for name, precision in model_precisions(model).items() if precision != "float32"]


def model_flops(model: Any) -> dict[str, float]:
    """FLOPs per env step of a built model, from its settings (see ``sb3_hrl.benchmark.flops``)."""
    action_dim = model.action_space.shape[0]
    # Per env step: SB3 trains every train_freq steps of each of the n_envs envs, gradient_steps=-1 meaning as
    # many gradient steps as env steps were collected.
    collected = model.train_freq.frequency * model.n_envs
    gradient_steps = collected if model.gradient_steps < 0 else model.gradient_steps
    if not hasattr(model, "subgoal_scheme"):  # SB3's TD3
        return td3_step_flops(
            model.actor.features_dim,
            action_dim,
            model.actor.net_arch,
            model.policy.critic_kwargs["n_critics"],
            model.batch_size,
            model.policy_delay,
            collected,
            gradient_steps,
        )
    parameters = inspect.signature(hierarchical_step_flops).parameters
    keyword_only = [name for name, parameter in parameters.items() if parameter.kind == inspect.Parameter.KEYWORD_ONLY]
    settings = {name: getattr(model, name) for name in keyword_only if hasattr(model, name)}
    settings.update(train_freq=collected, gradient_steps=gradient_steps)
    settings.update(net_arch=model.policy.net_arch, n_critics=model.policy.n_critics)
    graph = getattr(model, "landmark_graph", None)
    if graph is not None and graph.n_landmarks > 0:  # the landmarks the run really had
        settings.update(n_coverage_landmarks=graph.n_coverage, n_novelty_landmarks=graph.n_landmarks - graph.n_coverage)
    data = getattr(model, "_dynamics_data", None)  # the model's resolved dynamics data settings
    if data is not None:
        settings["dynamics_rows"] = data["recent_samples"] + data["max_samples"]
    return hierarchical_step_flops(
        model.observation_space["observation"].shape[0],
        model.subgoal_scheme.dim,
        action_dim,
        **settings,
    )


@dataclass(frozen=True)
class RunSpec:
    """One timed training run."""

    config: Config
    env_id: str
    steps: int
    warmup_steps: int
    seed: int
    threads: int | None
    device: str
    n_envs: int = 1
    vec_env: str = "dummy"
    overrides: dict[str, Any] = field(default_factory=dict)
    count_launches: bool = False


def measure(run: RunSpec) -> dict[str, Any]:
    """Train one configuration (warm-up, then ``run.steps`` timed steps) and report its timings and memory."""
    if run.threads is not None:
        th.set_num_threads(run.threads)
    import sb3_hrl  # noqa: F401  (registers the tasks)

    spec = model_spec(run.config, run.env_id)
    accepted = inspect.signature(spec.algo_class).parameters
    # TD3 takes the overrides it has (e.g. gradient_steps), as it takes the preset's entries.
    kwargs = {**spec.kwargs, **{key: value for key, value in run.overrides.items() if key in accepted}}
    kwargs.update(early_starts(spec.algo_class, kwargs, run.warmup_steps))
    device = th.device(run.device)
    rss_before = peak_rss_mb()
    timer = SectionTimer(device)
    # "sb3_hrl:<id>" makes gymnasium import sb3_hrl (which registers the tasks) in SubprocVecEnv's env processes.
    env_id = run.env_id if ":" in run.env_id else f"sb3_hrl:{run.env_id}"
    venv = make_vec_env(
        env_id, n_envs=run.n_envs, seed=run.seed, wrapper_class=spec.env_wrapper, vec_env_cls=VEC_ENVS[run.vec_env]
    )
    env = TimedVecEnv(venv, timer)
    model = spec.algo_class(spec.policy, env, seed=run.seed, device=device, verbose=0, **kwargs)
    timed_paths = instrument(model, timer)
    model.learn(run.warmup_steps)
    features = features_on(model)
    rate_before = matmul_rate(device=device)
    timer.reset()
    start = time.perf_counter()
    model.learn(run.steps, reset_num_timesteps=False)
    elapsed = time.perf_counter() - start
    seconds = dict(timer.seconds)
    seconds["other"] = elapsed - sum(seconds.values())
    calls = dict(timer.calls)
    dispatch = count_dispatch(model, timer, run.steps, device) if run.count_launches else None
    env.close()
    return {
        "config": run.config.name,
        "seed": run.seed,
        "seconds": elapsed,
        "steps_per_s": run.steps / elapsed,
        "sections_s": seconds,
        "calls": calls,
        "dispatch": dispatch,
        "features_at_start": features,
        "peak_rss_mb": peak_rss_mb(),
        "rss_before_model_mb": rss_before,
        "cuda_peak_mb": th.cuda.max_memory_allocated(device) / 2**20 if device.type == "cuda" else None,
        "flops_per_step": model_flops(model),
        # The floor's rate: the better of the measurements just before and after the timed steps.
        "matmul_flops_per_s": max(rate_before, matmul_rate(device=device)),
        "threads": th.get_num_threads(),
        "n_envs": run.n_envs,
        "vec_env": run.vec_env,
        "gradient_steps": model.gradient_steps,
        "reduced_precision": reduced_precision(model),
        "precisions": model_precisions(model),
        "bf16": bf16_capability(device),
        "timed": timed_paths,
    }


def count_dispatch(model: Any, timer: SectionTimer, steps: int, device: th.device) -> dict[str, Any]:
    """Launches and host syncs per env step by section over ``steps`` more (untimed) steps, and the host cost of
    one launch on ``device`` (see ``sb3_hrl.benchmark.dispatch``)."""
    counter = DispatchCounter(timer.current)
    with counter:
        model.learn(steps, reset_num_timesteps=False)
    return {
        "steps": steps,
        "launches_per_step": {section: n / steps for section, n in counter.launches.items()},
        "syncs_per_step": {section: n / steps for section, n in counter.syncs.items()},
        "op_overhead_s": op_overhead(device),
    }


def _send_result(connection: Any, parent: int, function: Callable[..., Any], args: tuple[Any, ...]) -> None:
    die_with_parent(parent)  # a killed benchmark command takes its measurement with it
    try:
        connection.send((True, function(*args)))
    except Exception as exc:
        connection.send((False, exc))
    finally:
        connection.close()


def run_isolated(function: Callable[..., Any], *args: Any) -> Any:
    """``function(*args)`` in a fresh spawned process (exceptions are re-raised here). Not a ``Pool``: its
    workers are daemonic and may not start the env processes of a ``SubprocVecEnv``."""
    context = multiprocessing.get_context("spawn")
    receiver, sender = context.Pipe(duplex=False)
    process = context.Process(target=_send_result, args=(sender, os.getpid(), function, args))
    process.start()
    sender.close()
    try:
        succeeded, value = receiver.recv()
    except EOFError:
        process.join()
        raise RuntimeError(f"The benchmark process died (exit code {process.exitcode}) before reporting.") from None
    process.join()
    if not succeeded:
        raise value
    return value


def machine() -> dict[str, Any]:
    """What the numbers were measured on."""
    cpu = platform.processor()
    with contextlib.suppress(OSError):
        cpu = next(line.split(":", 1)[1].strip() for line in open("/proc/cpuinfo") if line.startswith("model name"))
    info = {
        "cpu": cpu,
        "cpu_count": os.cpu_count(),
        "load_average": os.getloadavg(),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "torch": th.__version__,
    }
    if th.cuda.is_available():
        info["gpu"] = th.cuda.get_device_name()
    return info


def bf16_note(capability: dict[str, Any]) -> str:
    """The device's bf16 capability in words, for the table's notes."""
    if not capability:
        return "not recorded"
    where = f" (torch CPU capability {capability['cpu_capability']})" if "cpu_capability" in capability else ""
    return ("native" if capability["native_bf16"] else "not native: emulated, slower than float32") + where


def summarise(runs: list[dict[str, Any]], steps: int) -> dict[str, Any]:
    """Medians per configuration, and each configuration's step time over td3's within the same round."""
    by_config: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for run in runs:
        by_config[run["config"]].append(run)
    rate = statistics.median(run["matmul_flops_per_s"] for run in runs)
    baseline = {run["seed"]: run["steps_per_s"] for run in by_config.get(BASELINE, [])}
    summary = {}
    for name, repeats in by_config.items():
        ms = {
            section: statistics.median(1000 * run["sections_s"].get(section, 0.0) / steps for run in repeats)
            for section in SECTIONS
        }
        flops = repeats[-1]["flops_per_step"]
        floor_flops = sum(value for key, value in flops.items() if key != "dynamics_training")
        step_ms = statistics.median(1000 / run["steps_per_s"] for run in repeats)
        floor_ms = 1000 * floor_flops / rate
        ratios = [baseline[run["seed"]] / run["steps_per_s"] for run in repeats if run["seed"] in baseline]
        summary[name] = {
            "steps_per_s": statistics.median(run["steps_per_s"] for run in repeats),
            "step_time_vs_td3": statistics.median(ratios) if ratios else None,
            "step_ms": step_ms,
            "ms_per_step": ms,
            "high_update_incl_parts_ms": ms["high_update"] + sum(ms[part] for part in HIGH_PARTS),
            "peak_rss_mb": statistics.median(run["peak_rss_mb"] for run in repeats),
            "rss_before_model_mb": statistics.median(run["rss_before_model_mb"] for run in repeats),
            "cuda_peak_mb": repeats[-1]["cuda_peak_mb"],
            "floor": {
                "flops_per_step": flops,
                "flops_per_step_excl_dynamics_training": floor_flops,
                "floor_ms": floor_ms,
                "dynamics_training_full_data_ms": 1000 * flops.get("dynamics_training", 0.0) / rate,
                # Measured step without the window's dynamics training (its data is far from the full buffer).
                "measured_over_floor": (step_ms - ms["dynamics"]) / floor_ms,
                "updates_over_floor": (step_ms - ms["dynamics"] - ms["env"]) / floor_ms,
            },
            "features_at_start": [run["features_at_start"] for run in repeats],
            "calls": repeats[-1]["calls"],
            "dispatch": dispatch_summary(repeats),
            "reduced_precision": repeats[-1].get("reduced_precision", []),
            "precisions": repeats[-1].get("precisions", {}),
            "repeats": len(repeats),
        }
    return {"matmul_flops_per_s": rate, "configs": summary}


def dispatch_summary(repeats: list[dict[str, Any]]) -> dict[str, Any] | None:
    """Totals and the launch floor (launches x host cost per launch) of the first counted repeat, if any."""
    counted = [run["dispatch"] for run in repeats if run.get("dispatch")]
    if not counted:
        return None
    dispatch = counted[0]
    launches = sum(dispatch["launches_per_step"].values())
    return {
        **dispatch,
        "launches_per_step_total": launches,
        "syncs_per_step_total": sum(dispatch["syncs_per_step"].values()),
        "launch_floor_ms": 1000 * launches * dispatch["op_overhead_s"],
    }


PRECISION_LABELS = {"float32": "fp32", "bfloat16": "bf16"}


def precision_label(precisions: dict[str, str]) -> str:
    """``fp32`` / ``bf16`` where the model's precision arguments agree, ``mixed`` where not, ``-`` without any."""
    kinds = {PRECISION_LABELS[value] for value in precisions.values()}
    return "-" if not kinds else kinds.pop() if len(kinds) == 1 else "mixed"


def format_table(report: dict[str, Any]) -> str:
    """The summary as a fixed-width text table; time columns in ms per env step (medians)."""
    configs = report["summary"]["configs"]
    columns = [
        ("env", lambda s: s["ms_per_step"]["env"]),
        ("collect", lambda s: s["ms_per_step"]["collection"]),
        ("low", lambda s: s["ms_per_step"]["low_update"]),
        ("L_r", lambda s: s["ms_per_step"]["penalty_bound"]),
        ("high", lambda s: s["high_update_incl_parts_ms"]),
        ("corr", lambda s: s["ms_per_step"]["correction"]),
        ("lm-sel", lambda s: s["ms_per_step"]["landmark_selection"]),
        ("dynam", lambda s: s["ms_per_step"]["dynamics"]),
        ("lm-ref", lambda s: s["ms_per_step"]["landmark_refresh"]),
        ("adj", lambda s: s["ms_per_step"]["adjacency"]),
        ("callbk", lambda s: s["ms_per_step"]["callbacks"]),
        ("other", lambda s: s["ms_per_step"]["other"]),
    ]
    # Only the time columns some configuration spends time in.
    columns = [(title, get) for title, get in columns if any(get(s) > 0.0005 for s in configs.values())]
    width = max(10, *(len(name) for name in configs))
    header = f"{'config':<{width}} {'steps/s':>8} {'xTD3':>6} {'ms/step':>8} " + " ".join(f"{t:>7}" for t, _ in columns)
    header += f" {'floor':>7} {'xfloor':>6} {'RSS MiB':>7} {'prec':>5}"
    counted = any(s["dispatch"] for s in configs.values())
    if counted:
        header += f" {'launch':>7} {'syncs':>6} {'lfloor':>7}"
    lines = [header]
    for name, s in configs.items():
        ratio = "-" if s["step_time_vs_td3"] is None else f"{s['step_time_vs_td3']:.2f}"
        row = f"{name:<{width}} {s['steps_per_s']:>8.1f} {ratio:>6} {s['step_ms']:>8.2f} "
        row += " ".join(f"{get(s):>7.2f}" for _, get in columns)
        row += f" {s['floor']['floor_ms']:>7.2f} {s['floor']['measured_over_floor']:>6.1f} {s['peak_rss_mb']:>7.0f}"
        row += f" {precision_label(s.get('precisions', {})):>5}"
        if counted and s["dispatch"]:
            d = s["dispatch"]
            row += f" {d['launches_per_step_total']:>7.0f} {d['syncs_per_step_total']:>6.1f} {d['launch_floor_ms']:>7.2f}"
        lines.append(row)
    settings = report["settings"]
    rate = report["summary"]["matmul_flops_per_s"] / 1e9
    notes = [
        f"{settings['env']}: {settings['steps']} timed steps after {settings['warmup_steps']} warm-up steps, "
        f"median of {settings['repeats']} interleaved repeat(s), device {settings['device']}, "
        f"{report['runs'][0]['threads']} torch thread(s), {settings['n_envs']} {settings['vec_env']} env(s), "
        f"gradient_steps {report['runs'][0]['gradient_steps']}; matmul 2048x300 @ 300x300: {rate:.1f} GFLOP/s.",
        "xTD3: step time over td3's in the same round. Time columns: ms per env step; 'high' includes 'corr' and "
        "'lm-sel'; 'L_r' is the gradient penalty's bound through the model, timed out of 'low'. floor: FLOPs per "
        "step (without dynamics training) at the matmul rate, in ms; xfloor: "
        "(ms/step - dynamics) / floor. RSS: peak resident memory of the run's process, the "
        f"~{statistics.median(c['rss_before_model_mb'] for c in configs.values()):.0f} MiB of the imports included. "
        "prec: the precision GCMR's and the landmarks' computations ran in ('-': none).",
        f"bf16: {bf16_note(report['runs'][0].get('bf16', {}))}",
    ]
    if counted:
        overhead = statistics.median(s["dispatch"]["op_overhead_s"] for s in configs.values() if s["dispatch"])
        notes.append(
            "launch, syncs: kernel launches and host syncs per env step, counted over as many more steps in the first "
            "repeat; lfloor: launches x the host cost of one launch measured on the device in the run (median "
            f"{1e6 * overhead:.1f} us), the step's floor where batches are too small to fill the device, as on a GPU."
        )
    for name, s in configs.items():
        full = s["floor"]["dynamics_training_full_data_ms"]
        if full > 0 and terms.SEPARATOR not in name:
            rounds = s["calls"].get("dynamics", 0)
            notes.append(
                f"{name}: dynamics training on a full buffer (60k rows, max epochs, every dynamics_train_freq steps) "
                f"adds {full:.2f} ms/step to the floor; this window measured {s['ms_per_step']['dynamics']:.2f} "
                f"ms/step ({rounds} round(s) on the little data of the warm-up)."
            )
    for name, s in configs.items():
        if s["reduced_precision"]:
            notes.append(
                f"{name}: {', '.join(s['reduced_precision'])} below float32; its floor is at the float32 matmul "
                "rate, so xfloor < 1 is possible."
            )
    for name, s in configs.items():
        off = sorted({key for state in s["features_at_start"] for key, value in state.items() if not value})
        if off:
            notes.append(f"warning: {name} began its timed steps with {off} off; raise --warmup-steps.")
    for name, reason in report["skipped"].items():
        notes.append(f"skipped {name}: {reason}")
    split = report["summary"].get("terms")
    return "\n".join([*lines, "", *notes, *(["", format_terms(split, configs)] if split else [])])


TERM_LABELS = {
    "extra_critic_updates": "extra critic updates",
    "gradient_penalty": "gradient penalty",
    "rollout_planning": "planning term",
    "model_correction": "model-based correction",
}


def format_terms(split: dict[str, Any], configs: dict[str, Any]) -> str:
    """The ``--split-gcmr`` table: per GCMR configuration, each term's ms per env step and share of its step."""
    names = list(split)
    lines = [f"{'GCMR term':<32} " + " ".join(f"{name:>22}" for name in names)]
    for term, label in TERM_LABELS.items():
        cells = [split[name]["terms"].get(term) for name in names]
        if any(cells):
            lines.append(f"{label:<32} " + " ".join(
                f"{c['ms_per_step']:>11.2f} ms ({100 * c['share_of_step']:>3.0f}%)" if c else f"{'-':>22}" for c in cells))  # fmt: skip
        if term == "gradient_penalty":
            bound = [f"{split[name]['penalty_bound_ms']:>19.2f} ms" for name in names]
            lines.append(f"{'  of which L_r through the model':<32} " + " ".join(bound))
    rows = {
        "dynamics training, this window": lambda name: f"{split[name]['dynamics_window_ms']:>19.2f} ms",
        "dynamics training, full buffer": lambda name: (
            f"{configs[name]['floor']['dynamics_training_full_data_ms']:>19.2f} ms"
        ),
        "the whole step": lambda name: f"{split[name]['step_ms']:>19.2f} ms",
    }
    lines += [f"{label:<32} " + " ".join(cell(name) for name in names) for label, cell in rows.items()]
    others = [
        f"{name} {s['step_ms']:.2f} ms" for name, s in configs.items() if terms.SEPARATOR not in name and name not in split
    ]
    lines += [
        f"The other configurations' steps in the same run: {', '.join(others)}.",
        "A term's cost: the step it is measured against minus the step without it (sb3_hrl.benchmark.terms), the median "
        "of the within-round differences; 'full buffer': the FLOP model's estimate at the matmul rate.",
    ]
    return "\n".join(lines)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--env", default="AntMazeU-v0", help="Task id (default: %(default)s).")
    parser.add_argument(
        "--configs",
        default=",".join(DEFAULT_CONFIGS),
        help="Comma-separated configurations: 'td3' or a preset name of hyperparams/ (default: %(default)s); "
        "td3 is always run, as the baseline.",
    )
    parser.add_argument("--steps", type=int, default=2000, help="Timed env steps per run (default: %(default)s).")
    parser.add_argument(
        "--warmup-steps",
        type=int,
        default=1000,
        help="Untimed steps first; every feature's start step is moved to half of it (default: %(default)s).",
    )
    parser.add_argument(
        "--repeats", type=int, default=3, help="Interleaved repeats; the median is reported (default: %(default)s)."
    )
    parser.add_argument("--threads", type=int, default=None, help="torch.set_num_threads per run (default: torch's).")
    parser.add_argument("--device", default="cpu", help="Torch device of the models, e.g. cuda (default: %(default)s).")
    parser.add_argument("--hyperparams", type=Path, default=None, help="Folder of the presets (default: shipped ones).")
    parser.add_argument("--n-envs", type=int, default=1, help="Training envs per run (default: %(default)s).")
    parser.add_argument(
        "--vec-env", choices=sorted(VEC_ENVS), default="dummy", help="VecEnv of the training envs (default: %(default)s)."
    )
    parser.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="Override a constructor argument of every configuration that takes it (value read as YAML), e.g. "
        "--set gradient_steps=-1 for one gradient step per collected env step with --n-envs.",
    )
    parser.add_argument(
        "--count-launches",
        action="store_true",
        help="After the first repeat's timed steps, count kernel launches and host syncs per env step by section "
        "over as many more steps (slower: every tensor operation is intercepted).",
    )
    parser.add_argument(
        "--split-gcmr",
        action="store_true",
        help="Also time each configuration that has GCMR's terms without each of them, interleaved, and report what "
        "each term costs per env step (sb3_hrl.benchmark.terms).",
    )
    parser.add_argument("--json", type=Path, default=None, help="Also write the full report (every run) to this file.")


def main(args: argparse.Namespace) -> int:
    names = [BASELINE] + [name for name in args.configs.split(",") if name and name != BASELINE]
    if args.steps < 1 or args.repeats < 1 or args.warmup_steps < 0 or args.n_envs < 1:
        raise SystemExit("--steps, --repeats and --n-envs must be >= 1 and --warmup-steps >= 0.")
    overrides = parse_overrides(args.overrides)
    from sb3_hrl import HierarchicalTD3

    unknown = sorted(set(overrides) - set(inspect.signature(HierarchicalTD3).parameters))
    if unknown:
        raise SystemExit(f"--set {unknown}: not constructor arguments of HierarchicalTD3 (see its docstring).")
    if "td3_her" in names:
        raise SystemExit("td3_her is a configuration of the learn command; speed compares against plain td3.")
    configs, skipped = [], {}
    for name in names:
        try:
            configs.append(find_config(name, args.hyperparams))
        except PresetNotFoundError as exc:
            skipped[name] = str(exc)
            print(f"skipping {name}: {exc}", file=sys.stderr)
    variant_overrides: dict[str, dict[str, Any]] = {}
    if args.split_gcmr:
        for config in [config for config in configs if config.algo == "hier_td3"]:
            for name, without in terms.variants(config.name, {**read_block(config.path, args.env), **overrides}):
                configs.append(Config(name, config.algo, config.path))
                variant_overrides[name] = without
    start_machine = machine()
    runs: list[dict[str, Any]] = []
    for repeat in range(args.repeats):
        for config in list(configs):
            spec = RunSpec(
                config, args.env, args.steps, args.warmup_steps, repeat, args.threads, args.device,
                args.n_envs, args.vec_env, {**overrides, **variant_overrides.get(config.name, {})},
                args.count_launches and repeat == 0,
            )  # fmt: skip
            try:
                run = run_isolated(measure, spec)
            except (TypeError, ValueError, KeyError, FileNotFoundError) as exc:  # e.g. a preset the model rejects
                skipped[config.name] = f"{type(exc).__name__}: {exc}"
                configs.remove(config)
                print(f"skipping {config.name}: {skipped[config.name]}", file=sys.stderr)
                continue
            runs.append(run)
            rate = f"{run['steps_per_s']:.1f} steps/s"
            print(f"repeat {repeat + 1}/{args.repeats} {config.name}: {rate}", file=sys.stderr)
    if not runs:
        raise SystemExit("No configuration ran.")
    settings = {key: value for key, value in vars(args).items() if key != "func"}
    report = {
        "settings": settings,
        "machine": {**start_machine, "load_average_end": os.getloadavg()},
        "summary": summarise(runs, args.steps),
        "skipped": skipped,
        "runs": runs,
    }
    if args.split_gcmr:
        report["summary"]["terms"] = terms.split(runs, args.steps)
    print(format_table(report))
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(report, indent=2, default=str))
    return 1 if skipped else 0
