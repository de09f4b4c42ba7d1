"""The one batched rollout of AR(1) episodes, shared by training evaluation and validation.

Both the held-back evaluation of a training run (:func:`ais_follow.rl.evaluation.evaluate`)
and validation's AR(1) Monte-Carlo batch (:func:`ais_follow.validation.job.run_ar1`) step
their episodes through :func:`rollout`, so the two cannot drift apart. The per-episode
bookkeeping of an evaluation (:func:`accumulate`) is a pure function of arrays: the numpy
loop here and the compiled ``lax.scan`` of :func:`ais_follow.sim.jax_backend.rollout_summary`
share it, as they share the step (:func:`ais_follow.sim.simulator.step_batch`).

Episodes do not restart: an episode that has terminated keeps being stepped, and ``alive``
masks it out of everything that is counted.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from types import ModuleType
from typing import Any, NamedTuple

import numpy as np

from ais_follow.arrays import namespace
from ais_follow.sim.observation import FollowerState
from ais_follow.sim.simulator import (
    EnvConfig,
    draw_reset,
    draw_step,
    follower_state,
    reset_batch,
    step_batch,
)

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
        The simulator's step arrays (:func:`ais_follow.sim.simulator.step_batch`).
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
        Seed of the episodes (initial states and processes): a numpy ``Generator`` draws the
        reset and then each step's innovations (:func:`numpy_draws` gives the same numbers).
    """
    if episodes < 1:
        raise ValueError(f"episodes must be at least 1, got {episodes}")
    rng = np.random.default_rng(seed)
    state = reset_batch(config, draw_reset(rng, episodes))
    alive = np.ones(episodes, bool)
    leader_accel = np.zeros(episodes)  # sensed even where the config does not keep it
    for step in range(config.episode_steps):
        sensed = follower_state(state)
        if sensed.leader_accel_ms2 is None:
            sensed = replace(sensed, leader_accel_ms2=leader_accel)
        state, info = step_batch(config, state, act(sensed), draw_step(rng, episodes))
        leader_accel = info["leader_accel_ms2"]
        yield RolloutStep(step, info, alive.copy())
        alive &= ~info["terminated"]
        if not alive.any():
            break


def numpy_draws(config: EnvConfig, episodes: int, seed: int) -> tuple[Any, np.ndarray]:
    """The random numbers :func:`rollout` uses for ``seed``: reset draws and step normals.

    Returns
    -------
    reset : ResetDraws
        The reset's draws.
    normals : numpy.ndarray
        ``(episode_steps, ADVANCE_DRAWS, episodes)`` step innovations.
    """
    rng = np.random.default_rng(seed)
    reset = draw_reset(rng, episodes)
    normals = np.stack([draw_step(rng, episodes) for _ in range(config.episode_steps)])
    return reset, normals


class EpisodeSummary(NamedTuple):
    """Per-episode accumulators of an evaluation (arrays of the batch length; a JAX pytree).

    Parameters
    ----------
    returns
        Sum of the study's reward while alive.
    collided, grounded
        Whether the episode collided, grounded.
    min_gap_m
        Smallest gap while alive, m.
    min_time_gap_s
        Smallest finite time gap while alive, s.
    power_rate_sq_w2_s2
        Sum of squared power change rates while alive, leaving out the first step (its change
        is from the study's ``P_0 = 0``), (W/s)^2.
    power_rate_count
        Number of steps in that sum.
    previous_power_w
        Power of the last step, W.
    alive
        Episodes still running.
    """

    returns: np.ndarray
    collided: np.ndarray
    grounded: np.ndarray
    min_gap_m: np.ndarray
    min_time_gap_s: np.ndarray
    power_rate_sq_w2_s2: np.ndarray
    power_rate_count: np.ndarray
    previous_power_w: np.ndarray
    alive: np.ndarray


def start_summary(episodes: int, xp: ModuleType = np) -> EpisodeSummary:
    """Empty accumulators for ``episodes`` episodes in namespace ``xp``."""
    zeros = xp.zeros(episodes)
    return EpisodeSummary(
        returns=zeros,
        collided=xp.zeros(episodes, dtype=bool),
        grounded=xp.zeros(episodes, dtype=bool),
        min_gap_m=zeros + math.inf,
        min_time_gap_s=zeros + math.inf,
        power_rate_sq_w2_s2=zeros,
        power_rate_count=xp.zeros(episodes, dtype=xp.int64),
        previous_power_w=zeros,
        alive=xp.ones(episodes, dtype=bool),
    )


def accumulate(
    summary: EpisodeSummary, step: Any, info: dict[str, Any], dt_s: float
) -> EpisodeSummary:
    """The accumulators after one step (pure): what every evaluation counts.

    Parameters
    ----------
    summary
        Accumulators before the step.
    step
        0-based index of the step.
    info
        The step's arrays (:func:`ais_follow.sim.simulator.step_batch`).
    dt_s
        Step length, s.
    """
    xp = namespace(*summary, info["gap_m"])
    alive = summary.alive
    t = info["time_gap_s"]
    rate = (info["power_w"] - summary.previous_power_w) / dt_s
    rated = alive & (step > 0)
    return EpisodeSummary(
        returns=summary.returns + xp.where(alive, info["reward"], 0.0),
        collided=summary.collided | (alive & info["collision"]),
        grounded=summary.grounded | (alive & info["grounding"]),
        min_gap_m=xp.where(alive, xp.minimum(summary.min_gap_m, info["gap_m"]), summary.min_gap_m),
        min_time_gap_s=xp.where(
            alive & xp.isfinite(t), xp.minimum(summary.min_time_gap_s, t), summary.min_time_gap_s
        ),
        power_rate_sq_w2_s2=summary.power_rate_sq_w2_s2 + xp.where(rated, rate * rate, 0.0),
        power_rate_count=summary.power_rate_count + rated,
        previous_power_w=info["power_w"],
        alive=alive & ~info["terminated"],
    )


def summarise(summary: EpisodeSummary) -> dict[str, float]:
    """The evaluation figures of a batch.

    Returns
    -------
    dict
        ``mean_return`` (the study's reward, unshaped), ``collisions``, ``groundings``,
        ``min_gap_m``, ``min_time_gap_s`` and ``rms_power_rate_w_s`` over all episodes.
    """
    s = EpisodeSummary(*(np.asarray(a) for a in summary))
    count = int(s.power_rate_count.sum())
    return {
        "mean_return": float(s.returns.mean()),
        "collisions": int(s.collided.sum()),
        "groundings": int(s.grounded.sum()),
        "min_gap_m": float(s.min_gap_m.min()),
        "min_time_gap_s": float(s.min_time_gap_s.min()),
        "rms_power_rate_w_s": math.sqrt(float(s.power_rate_sq_w2_s2.sum()) / max(count, 1)),
    }


def evaluate_rollout(config: EnvConfig, act: Act, episodes: int, seed: int) -> dict[str, float]:
    """Roll out ``episodes`` episodes with :func:`rollout` and :func:`summarise` them."""
    summary = start_summary(episodes)
    for record in rollout(config, act, episodes, seed):
        summary = accumulate(summary, record.step, record.info, config.dt_s)
    return summarise(summary)
