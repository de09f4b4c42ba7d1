"""Training runs on the JAX backend: run folders like stable-baselines3's, seeds stacked.

Every seed writes the same folder as a stable-baselines3 run (``config.toml``,
``progress.csv``, ``curve.png``, ``policy.safetensors`` + ``policy.json``, ``summary.json``,
``checkpoints/step_*``), with pickle-free checkpoints of the whole seed state
(:func:`ais_follow.rl.jax_backend.save_checkpoint`). Seeds run stacked in one compiled
program per group, padded to a multiple of :data:`LANES` (the stack width changes the
machine code of XLA's batched matrix products, and with it a seed's rounding; at a width
that is a multiple of :data:`LANES` a seed's numbers are the same wherever it sits and
whichever seeds share its stack). Several groups run as processes, one per core, each pinned
to its core (XLA sizes its thread pool by the process's CPU affinity; on one core it steps
small programs about twice as fast as across two).
"""

from __future__ import annotations

import math
import multiprocessing
import os
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import tomli_w

from ais_follow.atomic import write_json_atomic, write_text_atomic
from ais_follow.configs import to_dict
from ais_follow.errors import ConfigError
from ais_follow.rl.config import TrainConfig
from ais_follow.rl.evaluation import better

LANES = 4
"""Stacks are padded to a multiple of this many seeds (measured on this machine's x86-64
CPU: widths 4, 8, 12, 16, 24 and 32 give a seed identical numbers at any position; widths 1
and 2 do not)."""

Progress = Callable[[int, dict[str, float] | None], None]


def groups_of(seeds: Sequence[int], cores: int) -> list[list[int]]:
    """Split seeds into at most ``cores`` groups of about equal size, none smaller than needed.

    As few groups as keep every core busy: ``min(cores, ceil(len(seeds) / LANES))``.
    """
    count = max(1, min(cores, math.ceil(len(seeds) / LANES)))
    return [list(seeds[i::count]) for i in range(count) if seeds[i::count]]


def train_jax(
    config: TrainConfig,
    folders: Sequence[Path],
    seeds: Sequence[int],
    *,
    resume: bool = False,
    progress: Progress | None = None,
    sources: dict[str, str] | None = None,
    cores: int | None = None,
) -> list[dict[str, Any]]:
    """Train ``seeds`` (one folder each) on the JAX backend; groups over the cores.

    Parameters
    ----------
    config
        Settings (the same as the stable-baselines3 backend's).
    folders
        One run folder per seed.
    seeds
        The seeds.
    resume
        Continue every seed from its newest checkpoint that all seeds of its group have.
    progress
        ``(step, latest evaluation of the group's first seed)``; only where one group runs
        (in this process).
    sources
        Where each reward field came from (recorded in ``config.toml``).
    cores
        Processes to spread the groups over (default: the cores this process may use).
    """
    cores = cores or len(os.sched_getaffinity(0))
    groups = groups_of(list(seeds), cores)
    by_seed = dict(zip(seeds, folders, strict=True))
    if len(groups) == 1:
        return train_group(
            config, [by_seed[s] for s in groups[0]], groups[0], resume, progress, sources
        )
    available = sorted(os.sched_getaffinity(0))
    jobs = [
        (config, [str(by_seed[s]) for s in group], group, resume, sources, available[i % cores])
        for i, group in enumerate(groups)
    ]
    context = multiprocessing.get_context("spawn")  # never fork a process that runs XLA
    with ProcessPoolExecutor(max_workers=len(groups), mp_context=context) as pool:
        results = [r for group in pool.map(_train_group_pinned, jobs) for r in group]
    order = {s: i for i, s in enumerate(seeds)}
    return sorted(results, key=lambda r: order[r["seed"]])


def _train_group_pinned(args: tuple) -> list[dict[str, Any]]:
    config, folders, seeds, resume, sources, core = args
    os.sched_setaffinity(0, {core})  # before JAX starts: its thread pool follows the affinity
    return train_group(config, [Path(f) for f in folders], seeds, resume, None, sources)


def train_group(
    config: TrainConfig,
    folders: Sequence[Path],
    seeds: Sequence[int],
    resume: bool,
    progress: Progress | None,
    sources: dict[str, str] | None,
) -> list[dict[str, Any]]:
    """Train one group of seeds stacked in one compiled program (this process)."""
    from ais_follow.rl import jax_backend as jt
    from ais_follow.rl.job import _policy_meta, _write_progress, plot_curve
    from ais_follow.rl.policy import save_policy
    from ais_follow.sim.observation import ObservationSpec

    run = config.run
    started = time.perf_counter()
    count = len(seeds)
    for folder in folders:
        folder.mkdir(parents=True, exist_ok=True)
    if resume:
        step = _common_checkpoint(folders)
        restored = [
            jt.restore_checkpoint(config, seed, folder / "checkpoints" / f"step_{step:09d}")
            for seed, folder in zip(seeds, folders, strict=True)
        ]
        states = [state for state, _ in restored]
        rows = [meta.get("rows", []) for _, meta in restored]
        best = [meta.get("best") for _, meta in restored]
        wall_before = max(meta.get("wall_s", 0.0) for _, meta in restored)
    else:
        states = [jt.init_seed(config, seed) for seed in seeds]
        rows, best, wall_before = [[] for _ in seeds], [None for _ in seeds], 0.0
    for seed, folder in zip(seeds, folders, strict=True):
        record = {**to_dict(config), "seed": seed, "backend": "jax"}
        if sources:
            record["reward_sources"] = dict(sources)
        write_text_atomic(folder / "config.toml", tomli_w.dumps(record))
    lanes = LANES * math.ceil(count / LANES)
    stack = jt.stack([*states, *[states[0]] * (lanes - count)])  # padding: results dropped
    spec = ObservationSpec.from_env(config.env)
    timesteps = int(states[0].timesteps)
    last: list[dict[str, Any]] = [{"step": timesteps} for _ in seeds]
    while timesteps < run.total_steps:
        chunk = min(run.eval_every - timesteps % run.eval_every, run.total_steps - timesteps)
        stack = jt.train_chunk(config, stack, chunk)
        timesteps += chunk
        results = jt.evaluate(config, stack)[:count]
        wall = wall_before + time.perf_counter() - started
        seeds_state = jt.unstack(stack, count)
        checkpoint = timesteps % run.checkpoint_every < run.eval_every or (
            timesteps >= run.total_steps
        )
        for i, (seed, folder, result) in enumerate(zip(seeds, folders, results, strict=True)):
            last[i] = {"step": timesteps, **result, "steps_per_s": timesteps / max(wall, 1e-9)}
            rows[i].append(last[i])
            _write_progress(folder / "progress.csv", rows[i])
            if better(result, best[i], run.max_rms_power_rate_w_s):
                best[i] = {**result, "step": timesteps}
                meta = _policy_meta(config, seed, best[i])
                meta["training"]["backend"] = "jax"
                save_policy(folder, jt.numpy_actor(seeds_state[i]), spec, meta)
            if checkpoint:
                jt.save_checkpoint(
                    seeds_state[i],
                    folder / "checkpoints" / f"step_{timesteps:09d}",
                    {"rows": rows[i], "best": best[i], "wall_s": wall},
                )
        if progress is not None:
            progress(timesteps, last[0])
    wall = wall_before + time.perf_counter() - started
    summaries = []
    for i, (seed, folder) in enumerate(zip(seeds, folders, strict=True)):
        plot_curve(rows[i], folder / "curve.png")
        summary = {
            "seed": seed,
            "backend": "jax",
            "steps": timesteps,
            "wall_s": wall,
            "steps_per_s": timesteps / max(wall, 1e-9),
            "seeds_in_program": count,
            "best": best[i],
            "final": last[i],
            "tensorboard": False,
        }
        write_json_atomic(folder / "summary.json", summary)
        summaries.append(summary)
    return summaries


def _common_checkpoint(folders: Sequence[Path]) -> int:
    """The newest checkpoint step every folder has (a kill may land between seeds' writes)."""
    common: set[int] | None = None
    for folder in folders:
        steps = {
            int(p.name.removeprefix("step_"))
            for p in (folder / "checkpoints").glob("step_*")
            if p.is_dir() and not p.name.endswith(".tmp") and (p / "state.json").exists()
        }
        common = steps if common is None else common & steps
    if not common:
        raise ConfigError(
            f"no checkpoint to resume from that every seed has (looked in "
            f"{', '.join(str(f / 'checkpoints') for f in folders)})"
        )
    return max(common)
