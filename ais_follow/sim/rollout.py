"""The one batched rollout of AR(1) episodes, shared by training evaluation and validation.

Both the held-back evaluation of a training run (:func:`ais_follow.rl.evaluation.evaluate`)
and validation's AR(1) Monte-Carlo batch (:func:`ais_follow.validation.job.run_ar1`) step
their episodes through :func:`rollout`, so the two cannot drift apart.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np

from ais_follow.sim.observation import FollowerState
from ais_follow.sim.simulator import EnvConfig, FollowingSimulator

Act = Callable[[FollowerState], np.ndarray]
"""A batch controller: follower states to engine power shares ``P / P_max`` in [0, 1]."""


@dataclass(frozen=True)
class RolloutStep:
    """One step of every episode of a batch.

    Parameters
    ----------
    step
        0-based step index; the state after it is at ``(step + 1) * dt_s`` s.
    info
        The simulator's step arrays (:meth:`FollowingSimulator.step`).
    alive
        Episodes still running when this step began (neither collided nor grounded with
        termination before).
    """

    step: int
    info: dict[str, np.ndarray]
    alive: np.ndarray


def rollout(config: EnvConfig, act: Act, episodes: int, seed: int) -> Iterator[RolloutStep]:
    """Run ``episodes`` AR(1) episodes at once, yielding every step until all have ended.

    Parameters
    ----------
    config
        The environment (its processes, vessel, reward and episode length).
    act
        The controller, called with the follower states of the whole batch each step.
    episodes
        Batch size.
    seed
        Seed of the episodes (initial states and processes).
    """
    if episodes < 1:
        raise ValueError(f"episodes must be at least 1, got {episodes}")
    rng = np.random.default_rng(seed)
    sim = FollowingSimulator(config, n=episodes)
    sim.reset(rng)
    alive = np.ones(episodes, bool)
    for step in range(config.episode_steps):
        _, info = sim.step(act(sim.follower_state()), rng)
        yield RolloutStep(step, info, alive.copy())
        alive &= ~info["terminated"]
        if not alive.any():
            break
