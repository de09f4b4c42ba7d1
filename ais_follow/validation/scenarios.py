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
  zero, at zero lateral offset on the Middle Rhine;
- ``replay``: a recorded leader/follower pair from an events file; the leader's recorded
  trajectory is replayed and the controller drives behind it in the same river, beside the
  recorded follower.

The AR(1) scenario runs in :class:`ais_follow.sim.simulator.FollowingSimulator` itself.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields, is_dataclass, replace
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import pandas as pd

from ais_follow.errors import AisFollowWarning, InputError
from ais_follow.reward.function import RewardConfig
from ais_follow.river.profile import RiverProfile
from ais_follow.sim import dynamics
from ais_follow.sim.processes import ProcessConfig
from ais_follow.sim.simulator import EnvConfig, safety_state
from ais_follow.validation.controllers import (
    Controller,
    FollowerState,
    GuardTrace,
    guard_trace,
    reset_controller,
)


class RiverModel:
    """River state as a function of downstream position and lateral offset."""

    def at(
        self, position_m: np.ndarray, offset_m: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Depth below keel (m), cross-section (m^2), stream (m/s, positive downstream)."""
        raise NotImplementedError


VALIDATION_DEPTH_FLOOR_M = 0.3
"""Depth below keel floor of the validation world's AR(1) depth process, m (the study's
process is clipped at 0 m, where about 40 % of 500 s episodes ground for any controller)."""


def validation_world(reward: RewardConfig) -> EnvConfig:
    """The fixed AR(1) world every policy is validated in, whatever it was trained on.

    The study's vessel and Table 2 processes, 500 steps of 1 s, the depth floored at
    :data:`VALIDATION_DEPTH_FLOOR_M`, episodes ending on grounding (and groundings counted),
    the study's start (600 m, speeds uniform in [2, 6] m/s). Only the scoring ``reward``
    comes from outside; a policy's training config decides nothing here but its own
    observations (which its ``policy.json`` carries).
    """
    return EnvConfig(
        processes=ProcessConfig(min_depth_below_keel_m=VALIDATION_DEPTH_FLOOR_M),
        reward=reward,
    )


def _column(value: float | np.ndarray) -> float | np.ndarray:
    """A per-case parameter ``(B,)`` as a column ``(B, 1)`` against ``(B, vessels)``."""
    return np.asarray(value, float).reshape(-1, 1) if np.ndim(value) else value


@dataclass(frozen=True)
class SineRiver(RiverModel):
    """An artificial river: depth, cross-section and stream as sinus functions of position.

    Every field may also be an array of one value per case (a batch of variants, see
    :func:`stack_cases`). ``direction`` is +1 for travel with the stream (downstream), -1
    against it: the stream is returned along the travel.

    Parameters
    ----------
    depth_mean_m, depth_amplitude_m, depth_wavelength_m, depth_phase_rad
        Depth below keel: mean (m), amplitude (m), wavelength (m) and phase (rad).
    area_mean_m2, area_amplitude_m2, area_wavelength_m, area_phase_rad
        Wetted cross-section: mean and amplitude (m^2), wavelength (m), phase (rad).
    stream_mean_ms, stream_amplitude_ms, stream_wavelength_m, stream_phase_rad
        Stream speed: mean and amplitude (m/s, downstream), wavelength (m), phase (rad).
    direction
        +1 downstream, -1 upstream.
    """

    depth_mean_m: float = 4.0
    depth_amplitude_m: float = 1.5
    depth_wavelength_m: float = 8_000.0
    depth_phase_rad: float = 0.0
    area_mean_m2: float = 1500.0
    area_amplitude_m2: float = 400.0
    area_wavelength_m: float = 12_000.0
    area_phase_rad: float = 1.0
    stream_mean_ms: float = 1.2
    stream_amplitude_ms: float = 0.5
    stream_wavelength_m: float = 10_000.0
    stream_phase_rad: float = 2.0
    direction: float = 1.0

    def at(
        self, position_m: np.ndarray, offset_m: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """See :meth:`RiverModel.at` (positions ``(vessels,)`` or ``(B, vessels)``, m)."""
        x = np.asarray(position_m, float)

        def wave(mean: float, amplitude: float, wavelength: float, phase: float) -> np.ndarray:
            angle = 2 * np.pi * x / _column(wavelength) + _column(phase)
            return _column(mean) + _column(amplitude) * np.sin(angle)

        depth = wave(
            self.depth_mean_m, self.depth_amplitude_m, self.depth_wavelength_m, self.depth_phase_rad
        )
        area = wave(
            self.area_mean_m2, self.area_amplitude_m2, self.area_wavelength_m, self.area_phase_rad
        )
        stream = wave(
            self.stream_mean_ms,
            self.stream_amplitude_ms,
            self.stream_wavelength_m,
            self.stream_phase_rad,
        )
        return depth, area, _column(self.direction) * stream


@dataclass(frozen=True)
class ProfileRiver(RiverModel):
    """A river profile table (e.g. the Middle Rhine) along a straight stretch from ``km_start``.

    ``direction`` is +1 for travel downstream, -1 upstream; the km grow or fall downstream
    as the profile says (``RiverProfile.km_increases_downstream``). Positions are along
    the direction of travel and the stream is returned along it (negative against it).
    ``km_start`` and ``direction`` may be arrays of one value per case; beyond the table's
    ends the profile holds its end values.
    """

    profile: RiverProfile
    km_start: float
    draught_m: float = 2.8
    direction: float = 1

    def at(
        self, position_m: np.ndarray, offset_m: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """See :meth:`RiverModel.at` (position along the travel from ``km_start``, m)."""
        position = np.asarray(position_m, float)
        direction = _column(self.direction)
        km_along = direction * self.profile.km_per_downstream_km  # km per km of travel
        km = _column(self.km_start) + km_along * position / 1000.0
        offset = np.broadcast_to(np.asarray(offset_m, float), km.shape)
        state = self.profile.sample(km.ravel(), offset.ravel())
        depth = np.maximum(state.depth_m - self.draught_m, 0.0).reshape(km.shape)
        stream = direction * state.stream_ms.reshape(km.shape)
        return depth, state.area_m2.reshape(km.shape), stream


@dataclass(frozen=True)
class SmoothSteps:
    """A function of time through levels joined by smooth (cubic) ramps.

    Parameters
    ----------
    starts_s
        When each level's ramp starts, s (the first level holds from the start).
    values
        The levels, in the unit of what they drive (m/s for a leader's speed).
    ramp_s
        Duration of each ramp, s.
    """

    starts_s: tuple[float, ...]
    values: tuple[float, ...]
    ramp_s: float

    def __call__(self, t: float) -> np.ndarray:
        """The value at ``t`` s (one per case for a stacked schedule)."""
        starts, values = np.asarray(self.starts_s, float), np.asarray(self.values, float)
        current = values[..., 0]
        for k in range(1, values.shape[-1]):
            x = np.clip((t - starts[..., k]) / np.asarray(self.ramp_s, float), 0.0, 1.0)
            current = current + (values[..., k] - current) * x * x * (3 - 2 * x)
        return current


def smooth_steps(levels: list[tuple[float, float]], ramp_s: float) -> SmoothSteps:
    """A function of time through ``(start s, value)`` levels, with smooth ramps of ``ramp_s``."""
    return SmoothSteps(tuple(t for t, _ in levels), tuple(v for _, v in levels), ramp_s)


@dataclass(frozen=True)
class PowerSteps:
    """Engine power as a step function of time: ``powers_w[k]`` (W) from ``starts_s[k]`` (s)."""

    starts_s: tuple[float, ...]
    powers_w: tuple[float, ...]

    def __call__(self, t: float) -> np.ndarray:
        """The power at ``t`` s, W (one per case for a stacked schedule)."""
        starts, powers = np.asarray(self.starts_s, float), np.asarray(self.powers_w, float)
        index = np.maximum((t >= starts).sum(axis=-1) - 1, 0)
        return np.take_along_axis(powers, np.asarray(index)[..., None], axis=-1)[..., 0]


def power_schedule(levels: list[tuple[float, float]]) -> PowerSteps:
    """A step function of time through ``(start time s, power W)`` levels (jumps)."""
    return PowerSteps(tuple(t for t, _ in levels), tuple(p for _, p in levels))


@dataclass(frozen=True)
class Leader:
    """The leader: prescribed speed, engine power with dynamics, or a replayed trajectory.

    Exactly one of ``speed_through_water_ms(t)`` (m/s), ``power_w(t)`` (W) or
    ``trajectory(t)`` (bow position m, speed over ground m/s, recorded) drives it.
    ``offset_m`` is its lateral offset, m.
    """

    speed_through_water_ms: Callable[[float], np.ndarray] | None = None
    power_w: Callable[[float], np.ndarray] | None = None
    offset_m: float = 0.0
    trajectory: Callable[[float], tuple[float, float]] | None = None


@dataclass(frozen=True)
class ChainCase:
    """One run of a leader and a string of followers (a scenario or one of its variants).

    Parameters
    ----------
    river
        The river along the travel.
    leader
        What drives the leader.
    duration_s
        Length of the run, s.
    initial_gap_m
        Bow-to-stern gap between neighbours at the start, m.
    initial_speed_ms
        Speed over ground at the start, m/s: one for all vessels or one per vessel, leader
        first.
    n_followers
        Followers behind the leader.
    follower_offset_m
        Lateral offset of the followers, m.
    start_at_cruise_power
        Engines start at the power that holds each vessel's initial speed (a run joined
        under way) instead of the study's ``P_0 = 0``.
    disturbance_s
        When the leader's disturbance starts (the platoon's power drop), s; the string-stability
        window is placed around it.
    """

    river: RiverModel
    leader: Leader
    duration_s: float
    initial_gap_m: float
    initial_speed_ms: float | tuple[float, ...]
    n_followers: int = 1
    follower_offset_m: float = 0.0
    start_at_cruise_power: bool = False
    disturbance_s: float | None = None


def _same(a: Any, b: Any) -> bool:
    if a is b:
        return True
    if isinstance(a, int | float | tuple | np.number) and isinstance(
        b, int | float | tuple | np.number
    ):
        return bool(np.shape(a) == np.shape(b) and np.array_equal(a, b))
    return False


def _stacked(items: Sequence[Any], name: str) -> Any:
    """One value where all items agree, else the items stacked along a first (case) axis."""
    first = items[0]
    if all(_same(item, first) for item in items[1:]):
        return first
    if is_dataclass(first) and all(type(item) is type(first) for item in items):
        return replace(
            first,
            **{
                f.name: _stacked([getattr(item, f.name) for item in items], f.name)
                for f in fields(first)
            },
        )
    if callable(first) or not isinstance(first, int | float | tuple | np.number):
        raise ValueError(f"cases differ in {name!r}, which cannot be batched")
    return np.asarray(items, float)


def stack_cases(cases: Sequence[ChainCase]) -> ChainCase:
    """Many cases as one, every differing parameter an array with one value per case.

    The cases must share their river and leader types, duration, number of followers and
    start rule; parameters may differ.

    Raises
    ------
    ValueError
        Where cases differ in something that cannot be batched.
    """
    if not cases:
        raise ValueError("no cases to stack")
    for name in ("duration_s", "n_followers", "start_at_cruise_power"):
        if len({getattr(case, name) for case in cases}) > 1:
            raise ValueError(f"cases differ in {name!r}, which cannot be batched")
    return _stacked(_aligned(list(cases)), "case")


def _aligned(cases: list[ChainCase]) -> list[ChainCase]:
    """The cases in one form where they say the same in two (each run unchanged, bit for bit).

    A start speed for all vessels becomes one per vessel where another case gives one per
    vessel, and a leader's schedule (:class:`PowerSteps`, :class:`SmoothSteps`) with fewer
    levels than another's is padded with its last level from ``inf`` s on, which never
    starts: a study case then batches with its variants.
    """
    lengths = {len(c.initial_speed_ms) for c in cases if isinstance(c.initial_speed_ms, tuple)}
    if len(lengths) == 1:
        (vessels,) = lengths
        cases = [
            c
            if isinstance(c.initial_speed_ms, tuple)
            else replace(c, initial_speed_ms=(float(c.initial_speed_ms),) * vessels)
            for c in cases
        ]
    for name in ("speed_through_water_ms", "power_w"):
        schedules = [getattr(c.leader, name) for c in cases]
        if all(isinstance(f, PowerSteps) for f in schedules) or all(
            isinstance(f, SmoothSteps) for f in schedules
        ):
            levels = max(len(f.starts_s) for f in schedules)
            cases = [
                replace(c, leader=replace(c.leader, **{name: _padded(f, levels)}))
                for c, f in zip(cases, schedules, strict=True)
            ]
    return cases


def _padded(schedule: PowerSteps | SmoothSteps, levels: int) -> PowerSteps | SmoothSteps:
    """``schedule`` with its last level repeated from ``inf`` s on, up to ``levels`` levels."""
    extra = levels - len(schedule.starts_s)
    if extra <= 0:
        return schedule
    starts = (*schedule.starts_s, *(math.inf,) * extra)
    if isinstance(schedule, PowerSteps):
        return PowerSteps(starts, (*schedule.powers_w, *schedule.powers_w[-1:] * extra))
    return replace(
        schedule, starts_s=starts, values=(*schedule.values, *schedule.values[-1:] * extra)
    )


CHAIN_FIELDS = (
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
    "collided",
    "grounded",
    "asked_power_w",
    "guard_cap_w",
)
"""Per vessel and step, what :func:`run_cases` records (``gap_m`` to the predecessor;
``asked_power_w`` and ``guard_cap_w``, W, what the controller asked for and its guard allowed
for the step's power, NaN where it keeps no trace, for the leader and at the start:
:func:`ais_follow.validation.controllers.guard_trace`)."""


class ChainRun(NamedTuple):
    """A batch of chain runs, vessel 0 the leader of each case.

    ``time_s`` has shape ``(steps + 1,)`` (s); ``series`` holds each of
    :data:`CHAIN_FIELDS` as an array ``(steps + 1, cases, vessels)``.
    """

    time_s: np.ndarray
    series: dict[str, np.ndarray]

    @property
    def n_cases(self) -> int:
        """Number of cases in the batch."""
        return int(self.series["speed_ms"].shape[1])

    def frame(self, case: int = 0) -> pd.DataFrame:
        """One case as a long frame: one row per vessel and step (see :func:`run_chain`)."""
        steps, _, n = self.series["speed_ms"].shape
        columns = {name: self.series[name][:, case, :].ravel() for name in CHAIN_FIELDS}
        return pd.DataFrame(
            {"time_s": np.repeat(self.time_s, n), "vessel": np.tile(np.arange(n), steps), **columns}
        )


def _initial_state(
    config: EnvConfig, case: ChainCase, river: RiverModel, n_cases: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Offsets, positions, speeds and powers ``(B, vessels)`` at the start."""
    vessel = config.vessel
    n = case.n_followers + 1
    offsets = np.empty((n_cases, n))
    offsets[:, 0] = case.leader.offset_m
    offsets[:, 1:] = np.reshape(case.follower_offset_m, (-1, 1))
    gap = np.reshape(np.asarray(case.initial_gap_m, float), (-1, 1))
    position = -np.arange(n) * (gap + vessel.length_m) * np.ones((n_cases, 1))
    speed_in = case.initial_speed_ms
    if isinstance(speed_in, np.ndarray) and speed_in.ndim == 1:  # one per case
        speed_in = speed_in.reshape(-1, 1)
    speed_in = np.asarray(speed_in, float)
    if speed_in.ndim and speed_in.shape[-1] > n:  # per vessel, of a run without followers
        speed_in = speed_in[..., :n]
    speed = np.broadcast_to(speed_in, (n_cases, n)).copy()
    power = np.zeros((n_cases, n))
    if case.start_at_cruise_power:
        geometry = dynamics.RiverGeometry(*river.at(position, offsets))
        power = dynamics.power_for_acceleration(vessel, np.zeros_like(speed), speed, geometry)
    return offsets, position, speed, power


def run_cases(
    config: EnvConfig, cases: ChainCase | Sequence[ChainCase], controller: Controller | None
) -> ChainRun:
    """Simulate a batch of cases at once: a leader and a string of followers in each.

    Every vessel uses ``config``'s vessel and step; the followers are driven by
    ``controller`` (one call per step for all followers of all cases; each senses the speed
    and the last step's change of speed of the vessel ahead of it), the leader by the
    case's :class:`Leader`. Engines start at 0 W, as in the study, unless the case starts at
    cruise power. ``controller=None`` runs the leaders alone (cases without followers).

    Returns
    -------
    ChainRun
        Every step of every vessel of every case (:data:`CHAIN_FIELDS`): positions along the
        travel (bow, m), speeds (m/s), power (W), gap to the predecessor (m), time gap (s),
        the river at each vessel, the reward with ``config.reward``, and
        :func:`ais_follow.sim.simulator.safety_state`'s collision and grounding.
    """
    batch = list(cases) if isinstance(cases, Sequence) else [cases]
    case = stack_cases(batch)
    if controller is None:
        case = replace(case, n_followers=0)
    reset_controller(controller)
    vessel, dt = config.vessel, config.dt_s
    length, n_cases, n = vessel.length_m, len(batch), case.n_followers + 1
    river, leader = case.river, case.leader
    offsets, position, speed, power = _initial_state(config, case, river, n_cases)
    origin_m = leader.trajectory(0.0)[0] if leader.trajectory is not None else 0.0
    previous_power = power.copy()
    previous_speed = speed.copy()  # the vessel ahead's acceleration is 0 at the start
    steps = int(case.duration_s / dt)
    series = {name: np.empty((steps + 1, n_cases, n)) for name in CHAIN_FIELDS}
    lead_gap = np.full((n_cases, 1), np.nan)
    asked, cap = np.full((n_cases, n), np.nan), np.full((n_cases, n), np.nan)
    for k in range(steps + 1):
        t = k * dt
        depth, area, stream = river.at(position, offsets)
        gap = np.concatenate([lead_gap, position[:, :-1] - length - position[:, 1:]], axis=1)
        through_water = speed - stream
        terms = config.reward.terms(
            gap, through_water, (power - previous_power) / dt, dt, vessel.p_max_w
        )
        safety = safety_state(vessel, gap, depth, through_water, area)
        for name, value in (
            ("position_m", position),
            ("speed_ms", speed),
            ("speed_through_water_ms", through_water),
            ("power_w", power),
            ("gap_m", gap),
            ("time_gap_s", terms["time_gap_s"]),
            ("depth_below_keel_m", depth),
            ("cross_section_m2", area),
            ("stream_ms", stream),
            ("reward", terms["reward"]),
            ("collided", safety.collision),
            ("grounded", safety.grounding),
            ("asked_power_w", asked),
            ("guard_cap_w", cap),
        ):
            series[name][k] = value
        if k == steps:
            break
        new_power = np.empty((n_cases, n))
        if controller is not None and n > 1:
            state = FollowerState(
                *(
                    a.ravel()
                    for a in (
                        speed[:, 1:],
                        power[:, 1:],
                        gap[:, 1:],
                        speed[:, :-1],
                        depth[:, 1:],
                        area[:, 1:],
                        stream[:, 1:],
                        (speed[:, :-1] - previous_speed[:, :-1]) / dt,
                    )
                )
            )
            new_power[:, 1:] = np.reshape(controller(state), (n_cases, n - 1))
            asked, cap = _traced(guard_trace(controller), n_cases, n)
        new_power[:, 0] = leader.power_w(t) if leader.power_w is not None else 0.0
        geometry = dynamics.RiverGeometry(depth, area, stream)
        new_speed, new_position, _ = dynamics.step(vessel, new_power, speed, position, geometry, dt)
        if leader.speed_through_water_ms is not None:
            new_speed[:, 0] = leader.speed_through_water_ms(t + dt) + stream[:, 0]
            new_position[:, 0] = position[:, 0] + (speed[:, 0] + new_speed[:, 0]) * dt / 2
        if leader.trajectory is not None:
            recorded_position_m, new_speed[:, 0] = leader.trajectory(t + dt)
            new_position[:, 0] = recorded_position_m - origin_m
        previous_power, previous_speed = power, speed
        position, speed, power = new_position, new_speed, new_power
    return ChainRun(np.arange(steps + 1) * dt, series)


def _traced(trace: GuardTrace | None, n_cases: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    """A controller's trace as ``(cases, vessels)`` arrays, the leaders' NaN, W."""
    asked, cap = np.full((n_cases, n), np.nan), np.full((n_cases, n), np.nan)
    if trace is not None:
        asked[:, 1:] = np.reshape(trace.asked_power_w, (n_cases, n - 1))
        cap[:, 1:] = np.reshape(trace.guard_cap_w, (n_cases, n - 1))
    return asked, cap


def run_chain(
    config: EnvConfig,
    river: RiverModel,
    leader: Leader,
    controller: Controller,
    n_followers: int = 1,
    *,
    duration_s: float,
    initial_gap_m: float,
    initial_speed_ms: float | Sequence[float],
    follower_offset_m: float = 0.0,
    start_at_cruise_power: bool = False,
) -> pd.DataFrame:
    """Simulate a leader and a string of followers (one case); one row per vessel and step.

    ``initial_speed_ms`` (over ground, m/s) is one speed for all vessels or one per vessel,
    leader first. Engines start at 0 W, as in the study, or with ``start_at_cruise_power``
    at the power that holds each vessel's initial speed (a run joined under way).

    Returns
    -------
    pandas.DataFrame
        ``time_s``, ``vessel`` (0 leader, 1.. followers) and :data:`CHAIN_FIELDS`:
        ``position_m`` (bow, downstream), ``speed_ms``, ``speed_through_water_ms``,
        ``power_w``, ``gap_m`` (to the predecessor), ``time_gap_s``, ``depth_below_keel_m``,
        ``cross_section_m2``, ``stream_ms``, ``reward``, ``collided``, ``grounded``
        (:func:`ais_follow.sim.simulator.safety_state`).
    """
    speeds = initial_speed_ms if np.ndim(initial_speed_ms) == 0 else tuple(initial_speed_ms)
    case = ChainCase(
        river,
        leader,
        duration_s,
        initial_gap_m,
        speeds,  # type: ignore[arg-type]
        n_followers,
        follower_offset_m,
        start_at_cruise_power,
    )
    return run_cases(config, case, controller).frame(0)


def sine_case() -> ChainCase:
    """The artificial river: leader at 2 m/s through the water, then smooth speed changes."""
    leader = Leader(
        speed_through_water_ms=smooth_steps(
            [(0, 2.0), (1500, 3.5), (3000, 2.5), (4200, 4.0), (5400, 3.0)], 300.0
        )
    )
    return ChainCase(SineRiver(), leader, 6500.0, 600.0, 3.0)


RHINE_START_KM = 530.0
"""Where the study's Rhine case starts on the Middle Rhine, km (downstream)."""
PLATOON_START_KM = 540.0
"""Where the study's platoon starts on the Middle Rhine, km (downstream)."""


def study_start(profile: RiverProfile, study_km: float) -> float:
    """``study_km`` where ``profile`` holds it, else the profile's upstream end, km."""
    first, last = float(profile.km[0]), float(profile.km[-1])
    return study_km if first <= study_km <= last else profile.upstream_end_km


def study_start_km(profile: RiverProfile, study_km: float, scenario: str) -> float:
    """The study's start km where ``profile`` holds it, else the profile's upstream end, warned.

    Another river's profile (``--profile``) need not hold the Middle Rhine's km 530 or 540.
    Beyond a table's ends the profile holds its end values, so starting there would run the
    case on a river of constant depth, width and stream, not on the profile given.

    Parameters
    ----------
    profile
        The river profile.
    study_km
        The study's start, km.
    scenario
        The scenario's name, for the warning.

    Returns
    -------
    float
        The start, km; downstream from there.
    """
    start = study_start(profile, study_km)
    if start == study_km:
        return start
    first, last = float(profile.km[0]), float(profile.km[-1])
    warnings.warn(
        f"{scenario}: the study's start, km {study_km:g}, is outside the profile's km "
        f"{first:g} to {last:g}; the case starts at the profile's upstream end, km {start:g},"
        " and runs downstream from there",
        AisFollowWarning,
        stacklevel=2,
    )
    return start


def rhine_case(profile: RiverProfile, offset_m: float = 40.0, draught_m: float = 2.8) -> ChainCase:
    """Middle Rhine downstream from km 530: leader at 0.5 MW, follower offset laterally.

    On another profile without km 530, from its upstream end (:func:`study_start_km`).
    """
    km_start = study_start_km(profile, RHINE_START_KM, "rhine")
    river = ProfileRiver(profile, km_start=km_start, draught_m=draught_m)
    leader = Leader(power_w=power_schedule([(0, 0.5e6)]), offset_m=-10.0)
    return ChainCase(river, leader, 8000.0, 600.0, 5.0, follower_offset_m=offset_m)


PLATOON_POWER = [(0, 0.5e6), (1000, 0.9e6), (2000, 0.35e6), (2800, 0.02e6), (3600, 0.6e6)]
"""Leader power (start s, W) in the platoon: jumps, with a drop to almost zero at 2800 s."""
PLATOON_DROP_S = 2800.0
"""When the platoon leader's power drops to almost zero, s (the string-stability window)."""


def platoon_case(profile: RiverProfile, draught_m: float = 2.8) -> ChainCase:
    """Five followers behind a leader with jumps in engine power, zero offset, Middle Rhine.

    From km 540; on another profile without it, from its upstream end (:func:`study_start_km`).
    """
    km_start = study_start_km(profile, PLATOON_START_KM, "platoon")
    river = ProfileRiver(profile, km_start=km_start, draught_m=draught_m)
    leader = Leader(power_w=power_schedule(PLATOON_POWER))
    return ChainCase(river, leader, 5000.0, 300.0, 5.0, n_followers=5, disturbance_s=PLATOON_DROP_S)


def study_case(scenario: str, profile: RiverProfile, draught_m: float = 2.8) -> ChainCase:
    """The study's case of ``scenario``: ``sine``, ``rhine`` or ``platoon``."""
    if scenario == "sine":
        return sine_case()
    if scenario == "rhine":
        return rhine_case(profile, draught_m=draught_m)
    if scenario == "platoon":
        return platoon_case(profile, draught_m)
    raise ValueError(f"no study case of scenario {scenario!r}; known: sine, rhine, platoon")


def sine_scenario(config: EnvConfig, controller: Controller) -> pd.DataFrame:
    """The artificial river (:func:`sine_case`), one row per vessel and step."""
    return run_cases(config, sine_case(), controller).frame(0)


def rhine_scenario(
    config: EnvConfig, controller: Controller, profile: RiverProfile, offset_m: float = 40.0
) -> pd.DataFrame:
    """The Middle Rhine case (:func:`rhine_case`), one row per vessel and step."""
    case = rhine_case(profile, offset_m, config.vessel.draught_m)
    return run_cases(config, case, controller).frame(0)


def platoon_scenario(
    config: EnvConfig, controller: Controller, profile: RiverProfile
) -> pd.DataFrame:
    """The platoon (:func:`platoon_case`), one row per vessel and step."""
    case = platoon_case(profile, config.vessel.draught_m)
    return run_cases(config, case, controller).frame(0)


@dataclass(frozen=True)
class RecordedPair:
    """A recorded leader/follower pair (one event of an events file) on a 1 s grid.

    Parameters
    ----------
    event_id, follower_id, leader_id, start
        Which event it is.
    direction
        +1 downstream, -1 upstream.
    km_start
        The follower's river kilometre at the start.
    offset_m
        The follower's mean lateral offset, m.
    time_s
        Time from the start, s (step 1 s).
    leader_stern_m
        Leader stern position along the travel, m, with the follower's bow at 0 at the start:
        the first gap plus the integral of the leader's speed.
    leader_speed_ms, follower_speed_ms
        Recorded speeds over ground along the travel, m/s.
    follower_gap_m, follower_time_gap_s
        Recorded bow-to-stern gap (m) and time gap (s) of the follower.
    """

    event_id: int
    follower_id: str
    leader_id: str
    start: pd.Timestamp
    direction: int
    km_start: float
    offset_m: float
    time_s: np.ndarray
    leader_stern_m: np.ndarray
    leader_speed_ms: np.ndarray
    follower_speed_ms: np.ndarray
    follower_gap_m: np.ndarray
    follower_time_gap_s: np.ndarray


REPLAY_COLUMNS = (
    "event_id",
    "time",
    "follower_id",
    "leader_id",
    "direction",
    "km",
    "offset_m",
    "gap_m",
    "time_gap_s",
    "follower_speed_ms",
    "leader_speed_ms",
)


def load_recorded_pair(
    events_path: str | Path, event_id: int | None = None, min_duration_s: float = 600.0
) -> RecordedPair:
    """Read one event of an ``aisfollow extract`` samples file for replay.

    Parameters
    ----------
    events_path
        The per-sample output of ``aisfollow extract`` (Parquet or CSV).
    event_id
        The event to replay; ``None``: the longest event with time gaps throughout.
    min_duration_s
        Shortest event accepted, s.

    Raises
    ------
    InputError
        For a missing file or column, an unknown event or one that is too short.
    """
    path = Path(events_path)
    samples = _read_samples(path)
    event = _choose_event(samples, event_id, path)
    return _recorded_pair(samples, event, path, min_duration_s)


def load_recorded_pairs(
    events_path: str | Path, per_direction: int, min_duration_s: float = 600.0
) -> list[RecordedPair]:
    """The longest recorded events of each direction of an events file, for replay.

    Chooses as :func:`load_recorded_pair` does by default (time gaps throughout, no
    dropout longer than :data:`MAX_REPLAY_DROPOUT_S`, at least ``min_duration_s`` s long),
    up to ``per_direction`` upstream and as many downstream, longest first (upstream ones
    first). A direction with fewer such events gives fewer.

    Raises
    ------
    InputError
        For a missing file or column, or where no event qualifies.
    """
    path = Path(events_path)
    samples = _read_samples(path)
    usable = _recorded_throughout(_usable_events(samples, path))
    usable = usable[usable["duration_s"] >= min_duration_s]
    if usable.empty:
        raise InputError(
            path,
            f"no event lasts {min_duration_s:.0f} s with time gaps throughout and no dropout "
            f"over {MAX_REPLAY_DROPOUT_S:.0f} s",
        )
    chosen = [
        int(event)
        for direction in ("upstream", "downstream")
        for event in usable[usable["direction"] == direction]
        .sort_values(["n", "duration_s"], ascending=False)
        .index[:per_direction]
    ]
    return [_recorded_pair(samples, event, path, min_duration_s) for event in chosen]


def _read_samples(path: Path) -> pd.DataFrame:
    try:
        samples = (
            pd.read_csv(path, parse_dates=["time"])
            if path.suffix.lower() == ".csv"
            else pd.read_parquet(path)
        )
    except (OSError, ValueError) as error:
        raise InputError(path, f"cannot read events: {error}") from None
    missing = [c for c in REPLAY_COLUMNS if c not in samples]
    if missing:
        raise InputError(path, f"not an events file of `aisfollow extract`: no {missing}")
    if samples.empty:
        raise InputError(path, "holds no following samples")
    return samples


def _recorded_pair(
    samples: pd.DataFrame, event: int, path: Path, min_duration_s: float
) -> RecordedPair:
    rows = samples[samples["event_id"] == event].sort_values("time")
    t_event = (rows["time"] - rows["time"].iloc[0]).dt.total_seconds().to_numpy()
    if t_event[-1] < min_duration_s:
        raise InputError(
            path, f"event {event} lasts {t_event[-1]:.0f} s, less than {min_duration_s:.0f} s"
        )
    return _pair_on_grid(rows, t_event, event)


MAX_REPLAY_DROPOUT_S = 30.0
"""The default replay event has no dropout between samples longer than this, s (where any
event qualifies): the leader is replayed from its record, not interpolated across minutes."""


def _usable_events(samples: pd.DataFrame, path: Path) -> pd.DataFrame:
    """Events with time gaps throughout: samples, duration (s), longest dropout (s), direction."""
    ordered = samples.sort_values(["event_id", "time"])
    step_s = ordered.groupby("event_id")["time"].diff().dt.total_seconds()
    usable = (
        ordered.assign(step_s=step_s)
        .groupby("event_id")
        .agg(
            n=("time", "size"),
            duration_s=("step_s", "sum"),
            with_time_gap=("time_gap_s", lambda v: v.notna().mean()),
            longest_dropout_s=("step_s", "max"),
            direction=("direction", "first"),
        )
    )
    usable = usable[usable["with_time_gap"] == 1.0]
    if usable.empty:
        raise InputError(path, "no event has time gaps throughout")
    return usable


def _recorded_throughout(usable: pd.DataFrame) -> pd.DataFrame:
    """Events without a dropout over :data:`MAX_REPLAY_DROPOUT_S`.

    Events bridge dropouts (extract's hysteresis); a replay should not invent the leader.
    """
    return usable[usable["longest_dropout_s"].fillna(0.0) <= MAX_REPLAY_DROPOUT_S]


def _choose_event(samples: pd.DataFrame, event_id: int | None, path: Path) -> int:
    if event_id is not None:
        if event_id not in set(samples["event_id"]):
            raise InputError(path, f"no event {event_id}", field="event_id")
        return int(event_id)
    usable = _usable_events(samples, path)
    recorded = _recorded_throughout(usable)
    return int((recorded if not recorded.empty else usable)["n"].idxmax())


def _pair_on_grid(rows: pd.DataFrame, t_event: np.ndarray, event: int) -> RecordedPair:
    grid = np.arange(0.0, np.floor(t_event[-1]) + 1.0)

    def on_grid(column: str) -> np.ndarray:
        return np.interp(grid, t_event, rows[column].to_numpy(float))

    leader_speed = on_grid("leader_speed_ms")
    travelled = np.r_[0.0, np.cumsum((leader_speed[1:] + leader_speed[:-1]) / 2.0)]
    gap = on_grid("gap_m")
    return RecordedPair(
        event_id=event,
        follower_id=str(rows["follower_id"].iloc[0]),
        leader_id=str(rows["leader_id"].iloc[0]),
        start=rows["time"].iloc[0],
        direction=1 if rows["direction"].iloc[0] == "downstream" else -1,
        km_start=float(rows["km"].iloc[0]),
        offset_m=float(rows["offset_m"].mean()),
        time_s=grid,
        leader_stern_m=gap[0] + travelled,
        leader_speed_ms=leader_speed,
        follower_speed_ms=on_grid("follower_speed_ms"),
        follower_gap_m=gap,
        follower_time_gap_s=on_grid("time_gap_s"),
    )


def replay_scenario(
    config: EnvConfig, controller: Controller, profile: RiverProfile, pair: RecordedPair
) -> pd.DataFrame:
    """The recorded leader replayed, the controller following it from the recorded start.

    The follower starts at the recorded gap and speed, with the engine power that holds that
    speed, at the recorded follower's mean lateral offset, in the river ``profile``. The
    follower rows carry the recorded follower's ``recorded_speed_ms`` and
    ``recorded_gap_m`` for comparison.
    """
    length = config.vessel.length_m

    def trajectory(t: float) -> tuple[float, float]:
        stern = float(np.interp(t, pair.time_s, pair.leader_stern_m))
        return stern + length, float(np.interp(t, pair.time_s, pair.leader_speed_ms))

    river = ProfileRiver(
        profile, pair.km_start, draught_m=config.vessel.draught_m, direction=pair.direction
    )
    frame = run_chain(
        config,
        river,
        Leader(trajectory=trajectory, offset_m=pair.offset_m),
        controller,
        duration_s=float(pair.time_s[-1]),
        initial_gap_m=float(pair.follower_gap_m[0]),
        initial_speed_ms=[pair.leader_speed_ms[0], pair.follower_speed_ms[0]],
        follower_offset_m=pair.offset_m,
        start_at_cruise_power=True,
    )
    follower = frame["vessel"] == 1
    frame["recorded_speed_ms"] = np.nan
    frame["recorded_gap_m"] = np.nan
    times = frame.loc[follower, "time_s"].to_numpy()
    frame.loc[follower, "recorded_speed_ms"] = np.interp(times, pair.time_s, pair.follower_speed_ms)
    frame.loc[follower, "recorded_gap_m"] = np.interp(times, pair.time_s, pair.follower_gap_m)
    return frame
