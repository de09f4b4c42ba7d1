"""Environment throughput, numpy and JAX, beside a trivial env (one process, one core).

Usage::

    .venv/bin/python benchmarks/env.py [--steps 20000] [--batches 1,1000,100000]

Prints, measured in this process:

- steps/s of a trivial gymnasium env (a Box observation, one multiply per step), the reference
  for what gymnasium's stepping itself costs;
- steps/s of ``aisfollow/VesselFollowing-v0`` at constant power (with resets), on the numpy
  and on the JAX backend (first step, which compiles, included);
- vessel-steps/s of the batched simulator for each batch size: numpy (a Python loop over
  :func:`~ais_follow.sim.simulator.step_batch`, numpy ``Generator``), and JAX (the same step
  in a compiled ``lax.scan`` with ``jax.random``), the latter both with its compile time
  counted (first call) and warm (second call, other key);

and every figure as a ratio to the trivial env. The process is pinned to one core unless
``--all-cores`` is given. Targets: 5 000 single-env steps/s, 1 000 000
batched vessel-steps/s on one core.
"""

from __future__ import annotations

import argparse
import os
import time

import gymnasium as gym
import numpy as np

from ais_follow.sim.env import VesselFollowingEnv
from ais_follow.sim.simulator import EnvConfig, FollowingSimulator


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
    """Steps/s at a constant action, resetting when an episode ends (first reset timed)."""
    started = time.perf_counter()
    env.reset(seed=0)
    action = np.array([0.5], np.float32)
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - started)


def numpy_vessel_steps_per_second(batch: int, steps: int) -> float:
    """Vessel-steps/s of the numpy batched simulator."""
    rng = np.random.default_rng(0)
    simulator = FollowingSimulator(n=batch)
    simulator.reset(rng)
    action = np.full(batch, 0.5)
    started = time.perf_counter()
    for _ in range(steps):
        simulator.step(action, rng)
    return batch * steps / (time.perf_counter() - started)


def jax_vessel_steps_per_second(batch: int, steps: int) -> tuple[float, float]:
    """Vessel-steps/s of the compiled JAX scan: (compile included, warm)."""
    import jax
    import jax.numpy as jnp

    from ais_follow.sim import jax_backend as jb

    config = EnvConfig()

    @jax.jit
    def run(key: jax.Array) -> jax.Array:
        reset_key, steps_key = jax.random.split(key)
        state = jb.reset_batch(config, jb.draw_reset(reset_key, batch))

        def body(carry: tuple, k: jax.Array) -> tuple:
            state, total = carry
            state, info = jb.step_batch(config, state, jnp.full(batch, 0.5), jb.draw_step(k, batch))
            return (state, total + info["reward"]), None

        (_, total), _ = jax.lax.scan(
            body, (state, jnp.zeros(batch)), jax.random.split(steps_key, steps)
        )
        return total

    figures = []
    for seed in (0, 1):
        started = time.perf_counter()
        jax.block_until_ready(run(jax.random.key(seed)))
        figures.append(batch * steps / (time.perf_counter() - started))
    return figures[0], figures[1]


def main() -> None:
    """Run the benchmark and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--batches", default="1,1000,100000")
    parser.add_argument(
        "--all-cores", action="store_true", help="do not pin the process to one core"
    )
    args = parser.parse_args()
    if not args.all_cores:
        # the targets are per core; XLA sizes its thread pool by the affinity (set it before
        # the first JAX computation), and on 2 cores its pool costs small steps about 2x
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    batches = [int(b) for b in args.batches.split(",")]
    trivial = steps_per_second(TrivialEnv(), args.steps)
    rows = [("trivial gymnasium env", "steps/s", trivial)]
    for backend in ("numpy", "jax"):
        env = VesselFollowingEnv(backend=backend)
        rows.append(
            (f"VesselFollowing-v0, {backend}", "steps/s", steps_per_second(env, args.steps))
        )
    for batch in batches:
        steps = max(min(args.steps, 2_000_000 // batch), 20)
        rows.append(
            (
                f"batched numpy, N={batch}",
                "vessel-steps/s",
                numpy_vessel_steps_per_second(batch, steps),
            )
        )
        cold, warm = jax_vessel_steps_per_second(batch, max(steps, 200))
        rows.append((f"batched JAX, N={batch}, with compile", "vessel-steps/s", cold))
        rows.append((f"batched JAX, N={batch}, warm", "vessel-steps/s", warm))
    for name, unit, value in rows:
        print(f"{name:40s} {value:14,.0f} {unit:15s} ({value / trivial:8.4f} of trivial)")
    print("targets: 5,000 single-env steps/s; 1,000,000 batched vessel-steps/s (one core)")


if __name__ == "__main__":
    main()
