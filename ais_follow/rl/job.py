"""DDPG/TD3 training on ``aisfollow/VesselFollowing-v0``: stable-baselines3 or compiled JAX.

The study's settings are the default (``configs/paper.toml``). A run folder holds
``config.toml`` (the effective settings), ``progress.csv`` (periodic evaluation on held-back
episodes), ``curve.png``, ``policy.safetensors`` + ``policy.json`` (the best policy by the
safety-first rule: fewest collisions and groundings, then the highest mean return) and
``checkpoints/`` (weights, optimiser states, replay buffer and noise state, none pickled), from
which ``resume`` continues an interrupted run.
"""

from __future__ import annotations

import csv
import multiprocessing
import os
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict
from pathlib import Path
from typing import Any

import tomli_w

from ais_follow import __version__
from ais_follow.atomic import atomic_path, write_json_atomic, write_text_atomic
from ais_follow.budget import check_size
from ais_follow.configs import to_dict
from ais_follow.errors import ConfigError
from ais_follow.rl.config import TRANSITION_BYTES, TrainConfig
from ais_follow.rl.evaluation import better, evaluate
from ais_follow.rl.policy import save_policy
from ais_follow.rl.sb3_backend import (
    SMOOTHNESS_SB3,
    actor_from_model,
    make_model,
    restore_checkpoint,
    save_checkpoint,
)
from ais_follow.sim.observation import ObservationSpec

PROGRESS_FIELDS = (
    "step",
    "mean_return",
    "collisions",
    "groundings",
    "min_gap_m",
    "min_time_gap_s",
    "rms_power_rate_w_s",
    "steps_per_s",
)


def train_run(
    config: TrainConfig,
    out: str | Path,
    seed: int = 0,
    *,
    resume: bool = False,
    progress: Callable[[int, dict[str, float] | None], None] | None = None,
    sources: dict[str, str] | None = None,
) -> dict[str, Any]:
    """Train one seed into a run folder (see the module docstring for its layout).

    Parameters
    ----------
    config
        Settings.
    out
        Run folder.
    seed
        Seed of the model and the training environment.
    resume
        Continue from the newest checkpoint in ``out/checkpoints`` (error if there is none).
    progress
        Optional callback ``(step, latest evaluation or None)``.
    sources
        Where each reward field came from (:func:`ais_follow.rl.config.reward_sources`),
        recorded as ``[reward_sources]`` in ``config.toml``.

    Returns
    -------
    dict
        ``best`` evaluation, ``final`` evaluation, ``steps``, ``wall_s``, ``steps_per_s``.
    """
    import time

    from stable_baselines3.common.callbacks import BaseCallback

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    model = make_model(config, seed)
    rows: list[dict[str, float]] = []
    best: dict[str, float] | None = None
    wall_before = 0.0
    if resume:
        checkpoint = _latest_checkpoint(out)
        meta = restore_checkpoint(model, checkpoint)
        rows, best, wall_before = meta.get("rows", []), meta.get("best"), meta.get("wall_s", 0.0)
    record = {**to_dict(config), "seed": seed}
    if sources:
        record["reward_sources"] = dict(sources)
    write_text_atomic(out / "config.toml", tomli_w.dumps(record))
    board = _tensorboard(model, out / "tensorboard")

    class _Progress(BaseCallback):
        def _on_step(self) -> bool:
            if progress is not None and self.num_timesteps % 100 == 0:
                progress(self.num_timesteps, rows[-1] if rows else None)
            return True

    run = config.run
    started = time.perf_counter()
    last = {"step": model.num_timesteps}
    while model.num_timesteps < run.total_steps:
        chunk = min(
            run.eval_every - model.num_timesteps % run.eval_every,
            run.total_steps - model.num_timesteps,
        )
        model.learn(total_timesteps=chunk, reset_num_timesteps=False, callback=_Progress())
        wall = wall_before + time.perf_counter() - started
        actor = actor_from_model(model)
        result = evaluate(actor, config.env, run.eval_episodes, run.eval_seed)
        last = {
            "step": model.num_timesteps,
            **result,
            "steps_per_s": model.num_timesteps / max(wall, 1e-9),
        }
        rows.append(last)
        _write_progress(out / "progress.csv", rows)
        if board is not None:
            for name, value in result.items():
                board.add_scalar(f"eval/{name}", value, model.num_timesteps)
            board.flush()
        if better(result, best, run.max_rms_power_rate_w_s):
            best = {**result, "step": model.num_timesteps}
            save_policy(
                out,
                actor.with_environment(config.env),
                ObservationSpec.from_env(config.env),
                _policy_meta(config, seed, best),
            )
        if (
            model.num_timesteps % run.checkpoint_every < run.eval_every
            or model.num_timesteps >= run.total_steps
        ):
            save_checkpoint(
                model,
                out / "checkpoints" / f"step_{model.num_timesteps:09d}",
                {"rows": rows, "best": best, "wall_s": wall},
            )
        if progress is not None:
            progress(model.num_timesteps, last)
    wall = wall_before + time.perf_counter() - started
    if board is not None:
        board.close()
    plot_curve(rows, out / "curve.png")
    summary = {
        "seed": seed,
        "steps": int(model.num_timesteps),
        "wall_s": wall,
        "steps_per_s": model.num_timesteps / max(wall, 1e-9),
        "best": best,
        "final": last,
        "tensorboard": board is not None,
    }
    write_json_atomic(out / "summary.json", summary)
    return summary


def _tensorboard(model: Any, folder: Path) -> Any:
    """TensorBoard logs where ``tensorboard`` is installed, else ``None`` (CSV only).

    The evaluations go to ``folder/eval`` (a ``SummaryWriter``), and stable-baselines3's own
    training figures (actor and critic losses, episode returns) to ``folder/sb3``.
    """
    from stable_baselines3.common.logger import Logger, configure

    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:
        # an explicit logger without outputs; SB3's default makes a folder in /tmp per learn()
        model.set_logger(Logger(folder=None, output_formats=[]))
        return None
    model.set_logger(configure(str(folder / "sb3"), ["tensorboard"]))
    return SummaryWriter(str(folder / "eval"))


def _latest_checkpoint(out: Path) -> Path:
    folders = sorted(
        p
        for p in (out / "checkpoints").glob("step_*")
        if p.is_dir() and not p.name.endswith(".tmp")
    )
    if not folders:
        raise ConfigError(f"{out}: no checkpoint to resume from (looked in {out / 'checkpoints'})")
    return folders[-1]


def _policy_meta(config: TrainConfig, seed: int, best: dict[str, float]) -> dict[str, Any]:
    env = config.env
    return {
        "reward": asdict(env.reward),
        "training": {
            "seed": seed,
            "algorithm": asdict(config.algorithm),
            "shaping": asdict(config.shaping),
            "evaluation": best,
        },
        "aisfollow_version": __version__,
    }


def _write_progress(path: Path, rows: Sequence[dict[str, float]]) -> None:
    with atomic_path(path) as tmp, tmp.open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=PROGRESS_FIELDS)
        writer.writeheader()
        writer.writerows({k: row.get(k) for k in PROGRESS_FIELDS} for row in rows)


def plot_curve(rows: Sequence[dict[str, float]], path: str | Path) -> None:
    """Training curve: mean return and collisions of each evaluation."""
    from matplotlib.figure import Figure  # no pyplot: no global state, 0.2 s less import

    steps = [r["step"] for r in rows]
    fig = Figure(figsize=(7, 5), dpi=110)
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    ax1.plot(steps, [r["mean_return"] for r in rows], "o-")
    ax1.set_ylabel("mean return (held-back)")
    ax2.plot(steps, [r["collisions"] + r["groundings"] for r in rows], "o-", color="C3")
    ax2.set_ylabel("collisions + groundings")
    ax2.set_xlabel("training steps")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")


def _train_seed(args: tuple[TrainConfig, str, int, bool, dict[str, str] | None]) -> dict[str, Any]:
    config, out, seed, resume, sources = args
    return train_run(config, out, seed, resume=resume, sources=sources)


BACKENDS = ("sb3", "jax")
"""Training backends: stable-baselines3 (the reference) and the compiled JAX one."""


def train(
    config: TrainConfig,
    out: str | Path,
    seeds: Sequence[int] = (0,),
    *,
    resume: bool = False,
    progress: Callable[[int, dict[str, float] | None], None] | None = None,
    sources: dict[str, str] | None = None,
    backend: str = "sb3",
) -> list[dict[str, Any]]:
    """Train one run per seed.

    One seed writes into ``out``; several write into ``out/seed_<k>`` and a ``summary.csv``
    across seeds into ``out``. ``backend="sb3"``: one process per seed, in parallel up to the
    core count. ``backend="jax"``: one process per core, its seeds taking turns in one compiled
    single-seed program (:mod:`ais_follow.rl.jax_job`).
    """
    if backend not in BACKENDS:
        raise ConfigError(f"backend must be one of {list(BACKENDS)}, got {backend!r}")
    if backend == "sb3" and config.algorithm.extends_actor_loss:
        raise ConfigError(SMOOTHNESS_SB3)
    out = Path(out)
    if len(set(seeds)) != len(seeds):
        raise ConfigError(f"seeds must differ (each writes its own folder), got {list(seeds)}")
    if not seeds:
        raise ConfigError("give at least one seed")
    if negative := [s for s in seeds if s < 0]:
        raise ConfigError(f"seeds must be non-negative integers, got {negative}")
    folders = [out] if len(seeds) == 1 else [out / f"seed_{s}" for s in seeds]
    if backend == "jax":
        from ais_follow.rl.jax_job import train_jax

        buffers = config.algorithm.buffer_size * len(seeds)  # all seeds' buffers in one process
        check_size("buffer_size x seeds", buffers, buffers * TRANSITION_BYTES)
        results = train_jax(
            config, folders, seeds, resume=resume, progress=progress, sources=sources
        )
        if len(seeds) == 1:
            return results
    elif len(seeds) == 1:
        return [train_run(config, out, seeds[0], resume=resume, progress=progress, sources=sources)]
    else:
        workers = min(len(seeds), os.cpu_count() or 1)
        jobs = [(config, str(f), s, resume, sources) for f, s in zip(folders, seeds, strict=True)]
        # spawn, not fork: the environment may run JAX, which must not be forked
        context = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(max_workers=workers, mp_context=context) as pool:
            results = list(pool.map(_train_seed, jobs))
    with atomic_path(out / "summary.csv") as tmp, tmp.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(
            [
                "seed",
                "steps",
                "wall_s",
                "steps_per_s",
                "best_step",
                "best_collisions",
                "best_groundings",
                "best_mean_return",
            ]
        )
        for r in results:
            b = r["best"] or {}
            writer.writerow(
                [
                    r["seed"],
                    r["steps"],
                    f"{r['wall_s']:.1f}",
                    f"{r['steps_per_s']:.1f}",
                    b.get("step"),
                    b.get("collisions"),
                    b.get("groundings"),
                    b.get("mean_return"),
                ]
            )
    return results
