"""Environment throughput: single-env steps/s and batched vessel-steps/s, beside a trivial env.

Usage::

    .venv/bin/python benchmarks/env.py [--steps 20000] [--batch 1000]

Prints, measured in this process:

- steps/s of a trivial gymnasium env (a Box observation, one multiply per step), the reference
  for what gymnasium's stepping itself costs;
- steps/s of ``aisfollow/VesselFollowing-v0`` at constant power (with resets);
- vessel-steps/s of the batched simulator with ``--batch`` followers;

and the ratios. Targets: 5 000 single-env steps/s, 1 000 000 batched vessel-steps/s (one core).
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

from ais_follow.sim.env import VesselFollowingEnv
from ais_follow.sim.simulator import FollowingSimulator


class TrivialEnv(gym.Env):
    """One multiply per step: the cost of gymnasium's stepping itself."""

    def __init__(self) -> None:
        self.action_space = gym.spaces.Box(0.0, 1.0, (1,), np.float32)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (7,), np.float32)
        self.state = np.zeros(7, np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple:
        super().reset(seed=seed)
        self.state[:] = 0.0
        return self.state.copy(), {}

    def step(self, action: np.ndarray) -> tuple:
        self.state *= 0.99
        return self.state.copy(), 0.0, False, False, {}


def steps_per_second(env: gym.Env, steps: int) -> float:
    """Steps/s at a constant action, resetting when an episode ends."""
    env.reset(seed=0)
    action = np.array([0.5], np.float32)
    started = time.perf_counter()
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - started)


def batched_vessel_steps_per_second(batch: int, steps: int) -> float:
    """Vessel-steps/s of the batched simulator."""
    rng = np.random.default_rng(0)
    simulator = FollowingSimulator(n=batch)
    simulator.reset(rng)
    action = np.full(batch, 0.5)
    started = time.perf_counter()
    for _ in range(steps):
        simulator.step(action, rng)
    return batch * steps / (time.perf_counter() - started)


def main() -> None:
    """Run the benchmark and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--batch", type=int, default=1000)
    args = parser.parse_args()
    trivial = steps_per_second(TrivialEnv(), args.steps)
    single = steps_per_second(VesselFollowingEnv(), args.steps)
    batched = batched_vessel_steps_per_second(args.batch, max(args.steps // args.batch, 200))
    print(f"trivial gymnasium env:        {trivial:12,.0f} steps/s")
    print(
        f"VesselFollowing-v0:           {single:12,.0f} steps/s  "
        f"({single / trivial:.3f} of trivial; target 5,000)"
    )
    print(
        f"batched simulator, N={args.batch}:  {batched:12,.0f} vessel-steps/s  "
        f"({batched / single:.0f}x single; target 1,000,000)"
    )


if __name__ == "__main__":
    main()
