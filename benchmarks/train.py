"""Training throughput: DDPG steps/s on the vessel-following env beside a trivial env.

Usage::

    .venv/bin/python benchmarks/train.py [--steps 5000] [--config configs/paper.toml]

Builds the stable-baselines3 DDPG of the config (the study's by default) with
:func:`ais_follow.rl.job.make_model` twice in this process: once on the shaped training
environment, once on a trivial environment with the same spaces (one multiply per step),
and times ``learn`` for ``--steps`` steps after the same ``learning_starts``. The trivial run
is the cost of the algorithm itself (network updates, replay buffer); the ratio shows what
the environment adds.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from env import TrivialEnv

from ais_follow.rl.config import load_train_config
from ais_follow.rl.sb3_backend import make_model


def steps_per_second(model, steps: int) -> float:
    """Steps/s of ``model.learn`` over ``steps`` steps (after a warm-up of 200)."""
    model.learn(total_timesteps=200)
    started = time.perf_counter()
    model.learn(total_timesteps=steps, reset_num_timesteps=False)
    return steps / (time.perf_counter() - started)


def main() -> None:
    """Run the benchmark and print the figures."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=5000)
    parser.add_argument("--config", type=Path, default=None)
    args = parser.parse_args()
    config = load_train_config(args.config)
    ours = steps_per_second(make_model(config, seed=0), args.steps)
    trivial = steps_per_second(make_model(config, seed=0, env=TrivialEnv()), args.steps)
    print(f"config: {args.config or 'the study (built-in default)'}, {args.steps} steps, 1 thread")
    print(f"DDPG on a trivial env:          {trivial:8.0f} steps/s  (the algorithm's own cost)")
    print(f"DDPG on VesselFollowing-v0:     {ours:8.0f} steps/s")
    print(f"ratio ours / trivial:           {ours / trivial:8.2f}")
    print(f"environment share of a step:    {1 - ours / trivial:8.1%}")


if __name__ == "__main__":
    main()
