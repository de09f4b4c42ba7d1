"""Training throughput: whole `aisfollow train` processes, JAX against stable-baselines3.

Usage::

    .venv/bin/python benchmarks/train.py [--steps 150000] [--config safe_tgap] [--seeds 32]

Runs, one after the other in this benchmark run, as whole processes (start, imports,
compile, the periodic evaluations on held-back episodes and every file the run writes):

1. ``aisfollow train --backend sb3`` with one seed, pinned to one core (torch on one
   thread), the baseline;
2. ``aisfollow train --backend jax`` with one seed, pinned to one core;
3. ``aisfollow train --backend jax`` with ``--seeds`` seeds over all cores (one process per
   core, its seeds taking turns in the same compiled single-seed program);

and prints wall times, seed-steps/s and the ratios to the baseline. Goals (issue 15): one
JAX seed at least 25x the baseline; the seeds together at least 80x its steps/s.
``--sb3-steps`` shortens the baseline (its steps/s is then taken from the shorter run; its
evaluations scale with it).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def run(command: list[str], core: int | None) -> float:
    """Wall time of a command, s (pinned to ``core`` if given)."""
    prefix = ["taskset", "-c", str(core)] if core is not None else []
    # cold compiles: JAX's persistent compilation cache stays off even where the caller set it
    env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}
    started = time.perf_counter()
    subprocess.run([*prefix, *command], check=True, stdout=subprocess.DEVNULL, env=env)
    return time.perf_counter() - started


def main() -> None:
    """Run the benchmark and print the figures."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=150_000)
    parser.add_argument("--sb3-steps", type=int, default=None)
    parser.add_argument("--config", default="safe_tgap")
    parser.add_argument("--seeds", type=int, default=32)
    args = parser.parse_args()
    cli = [sys.executable, "-m", "ais_follow", "train", "--config", args.config, "-q"]
    core = min(os.sched_getaffinity(0))
    sb3_steps = args.sb3_steps or args.steps
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        sb3 = run(
            [*cli, "--backend", "sb3", "--steps", str(sb3_steps), "--out", str(out / "sb3")],
            core,
        )
        one = run(
            [*cli, "--backend", "jax", "--steps", str(args.steps), "--out", str(out / "j1")],
            core,
        )
        seeds = ",".join(str(s) for s in range(args.seeds))
        many = run(
            [
                *cli,
                *("--backend", "jax", "--steps", str(args.steps), "--seeds", seeds),
                *("--out", str(out / "jn")),
            ],
            None,
        )
    base = sb3_steps / sb3
    rows = [
        ("sb3, 1 seed, 1 core", sb3_steps, sb3, base),
        ("jax, 1 seed, 1 core", args.steps, one, args.steps / one),
        (
            f"jax, {args.seeds} seeds, {len(os.sched_getaffinity(0))} cores",
            args.steps * args.seeds,
            many,
            args.steps * args.seeds / many,
        ),
    ]
    print(f"config {args.config}; whole processes (start, compile, evaluations, files)")
    for name, steps, wall, rate in rows:
        print(
            f"{name:28s} {steps:>10,} seed-steps {wall:8.1f} s {rate:10,.0f} seed-steps/s "
            f"{rate / base:7.1f}x sb3"
        )
    print("goals: jax 1 seed >= 25x sb3; jax many seeds >= 80x sb3 (aggregate)")


if __name__ == "__main__":
    main()
