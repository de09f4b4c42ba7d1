"""Training runs on the JAX backend: run folders like stable-baselines3's, seeds in groups.

Every seed writes the same folder as a stable-baselines3 run (``config.toml``,
``progress.csv``, ``curve.png``, ``policy.safetensors`` + ``policy.json``, ``summary.json``,
``checkpoints/step_*``), with pickle-free checkpoints of the whole seed state
(:func:`ais_follow.rl.jax_backend.save_checkpoint`). Every seed runs the same compiled
single-seed program, one seed after the other within its group, so a seed's numbers do not
depend on which seeds share its group (a stacked, ``vmap``-ed program would change with the
stack width: XLA vectorises it differently, and a seed's rounding with it). Groups run as
processes, one per core, each pinned to its core (XLA sizes its thread pool by the process's
CPU affinity; on one core it steps small programs about twice as fast as across two).
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import shutil
import time
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ProcessPoolExecutor
from pathlib import Path
from queue import Empty
from typing import Any

import tomli_w

from ais_follow.atomic import write_json_atomic, write_text_atomic
from ais_follow.configs import to_dict
from ais_follow.errors import ConfigError
from ais_follow.rl.config import TrainConfig
from ais_follow.rl.evaluation import better

KEEP_CHECKPOINTS = 2
"""Checkpoints kept per seed (the newest two: a kill while one is written leaves the other;
each holds the whole replay buffer, about 7.6 MB at the study's 100 000 transitions)."""

Progress = Callable[[int, dict[str, float] | None], None]


def groups_of(seeds: Sequence[int], cores: int) -> list[list[int]]:
    """Split seeds into ``min(cores, len(seeds))`` groups of about equal size (round robin)."""
    count = max(1, min(cores, len(seeds)))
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
        ``(step, latest evaluation of the first seed)``: the step every seed has reached
        (relayed from the group processes where there are several).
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
    context = multiprocessing.get_context("spawn")  # never fork a process that runs XLA
    with contextlib.ExitStack() as stack:
        queue = stack.enter_context(context.Manager()).Queue() if progress else None
        jobs = [
            (
                config,
                [str(by_seed[s]) for s in group],
                group,
                resume,
                sources,
                available[i % cores],
                (queue, i),
            )
            for i, group in enumerate(groups)
        ]
        pool = stack.enter_context(ProcessPoolExecutor(len(groups), mp_context=context))
        futures = [pool.submit(_train_group_pinned, job) for job in jobs]
        if progress is not None:
            _relay_progress(futures, queue, len(groups), progress)
        results = [r for future in futures for r in future.result()]
    order = {s: i for i, s in enumerate(seeds)}
    return sorted(results, key=lambda r: order[r["seed"]])


def _relay_progress(futures: list[Future], queue: Any, groups: int, progress: Progress) -> None:
    """Report the step all groups have reached, with the first group's latest evaluation."""
    steps = [0] * groups
    latest: dict[str, float] | None = None

    def relay(group: int, step: int, result: dict[str, float] | None) -> None:
        nonlocal latest
        steps[group] = step
        latest = result if group == 0 else latest
        progress(min(steps), latest)

    while not all(f.done() for f in futures):
        with contextlib.suppress(Empty):
            relay(*queue.get(timeout=0.5))
    while True:  # what the groups put before they ended
        try:
            relay(*queue.get_nowait())
        except Empty:
            return


def _train_group_pinned(args: tuple) -> list[dict[str, Any]]:
    config, folders, seeds, resume, sources, core, (queue, group) = args
    os.sched_setaffinity(0, {core})  # before JAX starts: its thread pool follows the affinity

    def report(step: int, result: dict[str, float] | None) -> None:
        queue.put((group, step, result))

    progress = report if queue is not None else None
    return train_group(config, [Path(f) for f in folders], seeds, resume, progress, sources)


def train_group(
    config: TrainConfig,
    folders: Sequence[Path],
    seeds: Sequence[int],
    resume: bool,
    progress: Progress | None,
    sources: dict[str, str] | None,
) -> list[dict[str, Any]]:
    """Train one group of seeds in this process, seed after seed every ``eval_every`` steps."""
    from ais_follow.rl import jax_backend as jt

    run = config.run
    started = time.perf_counter()
    count = len(seeds)
    states, rows, best, wall_before = _start(config, folders, seeds, resume, sources)
    timesteps = int(states[0].timesteps)
    last: list[dict[str, Any]] = [{"step": timesteps} for _ in seeds]
    while timesteps < run.total_steps:
        chunk = min(run.eval_every - timesteps % run.eval_every, run.total_steps - timesteps)
        reached = timesteps + chunk
        checkpoint = reached % run.checkpoint_every < run.eval_every or reached >= run.total_steps
        for i in range(count):
            states[i] = jt.train_chunk(config, states[i], chunk)
            result = jt.evaluate(config, states[i])
            wall = wall_before + time.perf_counter() - started
            # a seed's share of the group's steps per second so far
            rate = (timesteps * count + chunk * (i + 1)) / count / max(wall, 1e-9)
            last[i] = {"step": reached, **result, "steps_per_s": rate}
            rows[i].append(last[i])
            best[i] = _record(
                config, folders[i], seeds[i], states[i].nets.actor, result, rows[i], best[i]
            )
            if checkpoint:
                jt.save_checkpoint(
                    states[i],
                    folders[i] / "checkpoints" / f"step_{reached:09d}",
                    {"rows": rows[i], "best": best[i], "wall_s": wall},
                )
                _prune_checkpoints(folders[i], KEEP_CHECKPOINTS)
        timesteps = reached
        if progress is not None:
            progress(timesteps, last[0])
    wall = wall_before + time.perf_counter() - started
    return [
        _finish(folder, seed, timesteps, wall, count, row, b, latest)
        for folder, seed, row, b, latest in zip(folders, seeds, rows, best, last, strict=True)
    ]


def _start(
    config: TrainConfig,
    folders: Sequence[Path],
    seeds: Sequence[int],
    resume: bool,
    sources: dict[str, str] | None,
) -> tuple[list[Any], list[list[dict]], list[dict | None], float]:
    """Fresh or restored seed states, evaluation histories, best evaluations and wall time."""
    from ais_follow.rl import jax_backend as jt

    for seed, folder in zip(seeds, folders, strict=True):
        folder.mkdir(parents=True, exist_ok=True)
        record = {**to_dict(config), "seed": seed, "backend": "jax"}
        if sources:
            record["reward_sources"] = dict(sources)
        write_text_atomic(folder / "config.toml", tomli_w.dumps(record))
    if not resume:
        states = [jt.init_seed(config, seed) for seed in seeds]
        return states, [[] for _ in seeds], [None for _ in seeds], 0.0
    step = _common_checkpoint(folders)
    restored = [
        jt.restore_checkpoint(config, seed, folder / "checkpoints" / f"step_{step:09d}")
        for seed, folder in zip(seeds, folders, strict=True)
    ]
    return (
        [state for state, _ in restored],
        [meta.get("rows", []) for _, meta in restored],
        [meta.get("best") for _, meta in restored],
        max(meta.get("wall_s", 0.0) for _, meta in restored),
    )


def _record(
    config: TrainConfig,
    folder: Path,
    seed: int,
    actor: Any,
    result: dict[str, float],
    rows: list[dict],
    best: dict | None,
) -> dict | None:
    """Write ``progress.csv``; save ``actor`` where ``result`` is the best so far.

    Returns the best evaluation after this one.
    """
    from ais_follow.rl import jax_backend as jt
    from ais_follow.rl.job import _policy_meta, _write_progress
    from ais_follow.rl.policy import save_policy
    from ais_follow.sim.observation import ObservationSpec

    _write_progress(folder / "progress.csv", rows)
    if not better(result, best, config.run.max_rms_power_rate_w_s):
        return best
    best = {**result, "step": rows[-1]["step"]}
    meta = _policy_meta(config, seed, best)
    meta["training"]["backend"] = "jax"
    actor_of_run = jt.numpy_actor(actor).with_environment(config.env)
    save_policy(folder, actor_of_run, ObservationSpec.from_env(config.env), meta)
    return best


def _finish(
    folder: Path,
    seed: int,
    steps: int,
    wall: float,
    count: int,
    rows: list[dict],
    best: dict | None,
    last: dict,
) -> dict[str, Any]:
    """The curve and ``summary.json`` of one seed."""
    from ais_follow.rl.job import plot_curve

    plot_curve(rows, folder / "curve.png")
    summary = {
        "seed": seed,
        "backend": "jax",
        "steps": steps,
        "wall_s": wall,
        "steps_per_s": steps / max(wall, 1e-9),
        "seeds_in_group": count,
        "best": best,
        "final": last,
        "tensorboard": False,
    }
    write_json_atomic(folder / "summary.json", summary)
    return summary


def _checkpoint_steps(folder: Path) -> list[int]:
    """Steps of the complete checkpoints of a run folder, ascending."""
    return sorted(
        int(p.name.removeprefix("step_"))
        for p in (folder / "checkpoints").glob("step_*")
        if p.is_dir() and not p.name.endswith(".tmp") and (p / "state.json").exists()
    )


def _prune_checkpoints(folder: Path, keep: int) -> None:
    """Delete all but the newest ``keep`` checkpoints (each holds the whole replay buffer)."""
    for step in _checkpoint_steps(folder)[:-keep]:
        shutil.rmtree(folder / "checkpoints" / f"step_{step:09d}", ignore_errors=True)


def _common_checkpoint(folders: Sequence[Path]) -> int:
    """The newest checkpoint step every folder has (a kill may land between seeds' writes)."""
    common: set[int] | None = None
    for folder in folders:
        steps = set(_checkpoint_steps(folder))
        common = steps if common is None else common & steps
    if not common:
        raise ConfigError(
            f"no checkpoint to resume from that every seed has (looked in "
            f"{', '.join(str(f / 'checkpoints') for f in folders)})"
        )
    return max(common)
