"""Validation scenarios of the study: a leader and a string of followers in a river.

:func:`run_chain` moves a leader (prescribed speed through the water, or the same vessel
dynamics at a given engine power) and ``k`` followers behind it, each driven by a controller,
through a river whose depth, cross-section and stream depend on position (and, for the Middle
Rhine, on the lateral offset). The scenario builders set up the study's cases:

- ``sine``: an artificial river of sinus functions of position; a smooth leader that starts at
  2 m/s through the water, then accelerates and decelerates a few times; gap 600 m;
- ``rhine``: the Middle Rhine profile; the leader at constant 0.5 MW downstream; the follower
  at a constant lateral displacement, so both see different river conditions;
- ``platoon``: five followers behind a leader whose power jumps, including a drop to almost
  zero, at zero lateral offset on the Middle Rhine.

The AR(1) scenario runs in :class:`ais_follow.simulator.FollowingSimulator` itself.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pandas as pd

from ais_follow import dynamics
from ais_follow.controllers import Controller, FollowerState
from ais_follow.river_profile import RiverProfile
from ais_follow.simulator import EnvConfig


class RiverModel:
    """River state as a function of downstream position and lateral offset."""

    def at(
        self, position_m: np.ndarray, offset_m: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Depth below keel (m), cross-section (m^2), stream (m/s, positive downstream)."""
        raise NotImplementedError


@dataclass(frozen=True)
class SineRiver(RiverModel):
    """An artificial river: depth, cross-section and stream as sinus functions of position (m)."""

    depth_mean_m: float = 4.0
    depth_amplitude_m: float = 1.5
    depth_wavelength_m: float = 8_000.0
    area_mean_m2: float = 1500.0
    area_amplitude_m2: float = 400.0
    area_wavelength_m: float = 12_000.0
    stream_mean_ms: float = 1.2
    stream_amplitude_ms: float = 0.5
    stream_wavelength_m: float = 10_000.0

    def at(
        self, position_m: np.ndarray, offset_m: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """See :meth:`RiverModel.at`."""
        x = np.asarray(position_m, float)
        depth = self.depth_mean_m + self.depth_amplitude_m * np.sin(
            2 * np.pi * x / self.depth_wavelength_m
        )
        area = self.area_mean_m2 + self.area_amplitude_m2 * np.sin(
            2 * np.pi * x / self.area_wavelength_m + 1.0
        )
        stream = self.stream_mean_ms + self.stream_amplitude_ms * np.sin(
            2 * np.pi * x / self.stream_wavelength_m + 2.0
        )
        return depth, area, stream


@dataclass(frozen=True)
class ProfileRiver(RiverModel):
    """A river profile table (e.g. the Middle Rhine) along a straight stretch from ``km_start``."""

    profile: RiverProfile
    km_start: float
    draught_m: float = 2.8

    def at(
        self, position_m: np.ndarray, offset_m: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """See :meth:`RiverModel.at` (position downstream from ``km_start``, m)."""
        km = self.km_start + np.asarray(position_m, float) / 1000.0
        state = self.profile.sample(km, offset_m)
        return np.maximum(state.depth_m - self.draught_m, 0.0), state.area_m2, state.stream_ms


@dataclass(frozen=True)
class Leader:
    """The leader: ``speed_through_water_ms(t)`` prescribed, or ``power_w(t)`` with dynamics."""

    speed_through_water_ms: Callable[[float], float] | None = None
    power_w: Callable[[float], float] | None = None
    offset_m: float = 0.0


def smooth_steps(levels: list[tuple[float, float]], ramp_s: float) -> Callable[[float], float]:
    """A function of time through ``(start s, value)`` levels, with smooth ramps of ``ramp_s``."""

    def value(t: float) -> float:
        current = levels[0][1]
        for start, target in levels[1:]:
            if t <= start:
                break
            x = min((t - start) / ramp_s, 1.0)
            current = current + (target - current) * x * x * (3 - 2 * x)
        return current

    return value


def power_schedule(levels: list[tuple[float, float]]) -> Callable[[float], float]:
    """A step function of time through ``(start time s, power W)`` levels (jumps)."""

    def value(t: float) -> float:
        power = levels[0][1]
        for start, target in levels:
            if t >= start:
                power = target
        return power

    return value


def run_chain(
    config: EnvConfig,
    river: RiverModel,
    leader: Leader,
    controller: Controller,
    n_followers: int = 1,
    *,
    duration_s: float,
    initial_gap_m: float,
    initial_speed_ms: float,
    follower_offset_m: float = 0.0,
) -> pd.DataFrame:
    """Simulate a leader and a string of followers; one row per vessel and step.

    Returns
    -------
    pandas.DataFrame
        ``time_s``, ``vessel`` (0 leader, 1.. followers), ``position_m`` (bow, downstream),
        ``speed_ms``, ``speed_through_water_ms``, ``power_w``, ``gap_m`` (to the predecessor),
        ``time_gap_s``, ``depth_below_keel_m``, ``cross_section_m2``, ``stream_ms``,
        ``reward``, ``grounded``.
    """
    vessel, dt = config.vessel, config.dt_s
    length = vessel.length_m
    n = n_followers + 1
    offsets = np.r_[leader.offset_m, np.full(n_followers, follower_offset_m)]
    position = -np.arange(n) * (initial_gap_m + length)
    speed = np.full(n, initial_speed_ms)
    power = np.zeros(n)
    previous_power = power.copy()
    rows = []
    steps = int(duration_s / dt)
    for k in range(steps + 1):
        t = k * dt
        depth, area, stream = river.at(position, offsets)
        gap = np.r_[np.nan, position[:-1] - length - position[1:]]
        state = FollowerState(
            speed[1:], power[1:], gap[1:], speed[:-1], depth[1:], area[1:], stream[1:]
        )
        through_water = speed - stream
        terms = config.reward.terms(
            gap, through_water, (power - previous_power) / dt, dt, vessel.p_max_w
        )
        water_depth = dynamics.water_depth(vessel, depth)
        grounded = depth - dynamics.squat(vessel, through_water, area, water_depth) < 0
        rows.append(
            (
                t,
                position.copy(),
                speed.copy(),
                through_water,
                power.copy(),
                gap,
                terms["time_gap_s"],
                depth,
                area,
                stream,
                terms["reward"],
                grounded,
            )
        )
        if k == steps:
            break
        new_power = np.empty(n)
        new_power[1:] = controller(state)
        if leader.power_w is not None:
            new_power[0] = leader.power_w(t)
        else:
            new_power[0] = 0.0
        geometry = dynamics.RiverGeometry(depth, area, stream)
        new_speed, new_position, _ = dynamics.step(vessel, new_power, speed, position, geometry, dt)
        if leader.speed_through_water_ms is not None:
            new_speed[0] = leader.speed_through_water_ms(t + dt) + stream[0]
            new_position[0] = position[0] + (speed[0] + new_speed[0]) * dt / 2
        previous_power = power
        position, speed, power = new_position, new_speed, new_power
    return _rows_to_frame(rows, n)


def _rows_to_frame(rows: list, n: int) -> pd.DataFrame:
    names = (
        "position_m",
        "speed_ms",
        "speed_through_water_ms",
        "power_w",
        "gap_m",
        "time_gap_s",
        "depth_below_keel_m",
        "cross_section_m2",
        "stream_ms",
        "reward",
        "grounded",
    )
    columns = {name: np.concatenate([r[i + 1] for r in rows]) for i, name in enumerate(names)}
    times = np.repeat([r[0] for r in rows], n)
    vessels = np.tile(np.arange(n), len(rows))
    return pd.DataFrame({"time_s": times, "vessel": vessels, **columns})


def sine_scenario(config: EnvConfig, controller: Controller) -> pd.DataFrame:
    """The artificial river: leader at 2 m/s through the water, then smooth speed changes."""
    leader = Leader(
        speed_through_water_ms=smooth_steps(
            [(0, 2.0), (1500, 3.5), (3000, 2.5), (4200, 4.0), (5400, 3.0)], 300.0
        )
    )
    return run_chain(
        config,
        SineRiver(),
        leader,
        controller,
        duration_s=6500,
        initial_gap_m=600.0,
        initial_speed_ms=3.0,
    )


def rhine_scenario(
    config: EnvConfig, controller: Controller, profile: RiverProfile, offset_m: float = 40.0
) -> pd.DataFrame:
    """Middle Rhine downstream from km 530: leader at 0.5 MW, follower offset laterally."""
    river = ProfileRiver(profile, km_start=530.0, draught_m=config.vessel.draught_m)
    leader = Leader(power_w=lambda t: 0.5e6, offset_m=-10.0)
    return run_chain(
        config,
        river,
        leader,
        controller,
        duration_s=8000,
        initial_gap_m=600.0,
        initial_speed_ms=5.0,
        follower_offset_m=offset_m,
    )


PLATOON_POWER = [(0, 0.5e6), (1000, 0.9e6), (2000, 0.35e6), (2800, 0.02e6), (3600, 0.6e6)]
"""Leader power (start s, W) in the platoon: jumps, with a drop to almost zero at 2800 s."""


def platoon_scenario(
    config: EnvConfig, controller: Controller, profile: RiverProfile
) -> pd.DataFrame:
    """Five followers behind a leader with jumps in engine power, zero offset, Middle Rhine."""
    river = ProfileRiver(profile, km_start=540.0, draught_m=config.vessel.draught_m)
    leader = Leader(power_w=power_schedule(PLATOON_POWER))
    return run_chain(
        config,
        river,
        leader,
        controller,
        n_followers=5,
        duration_s=5000,
        initial_gap_m=300.0,
        initial_speed_ms=5.0,
    )
