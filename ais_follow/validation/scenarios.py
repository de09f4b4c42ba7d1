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

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ais_follow.errors import InputError
from ais_follow.reward.function import RewardConfig
from ais_follow.river.profile import RiverProfile
from ais_follow.sim import dynamics
from ais_follow.sim.processes import ProcessConfig
from ais_follow.sim.simulator import EnvConfig, safety_state
from ais_follow.validation.controllers import Controller, FollowerState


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
    """A river profile table (e.g. the Middle Rhine) along a straight stretch from ``km_start``.

    ``direction`` is +1 for travel downstream (km growing), -1 upstream; positions are along
    the direction of travel and the stream is returned along it (negative against it).
    """

    profile: RiverProfile
    km_start: float
    draught_m: float = 2.8
    direction: int = 1

    def at(
        self, position_m: np.ndarray, offset_m: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """See :meth:`RiverModel.at` (position along the travel from ``km_start``, m)."""
        km = self.km_start + self.direction * np.asarray(position_m, float) / 1000.0
        state = self.profile.sample(km, offset_m)
        depth = np.maximum(state.depth_m - self.draught_m, 0.0)
        return depth, state.area_m2, self.direction * state.stream_ms


@dataclass(frozen=True)
class Leader:
    """The leader: prescribed speed, engine power with dynamics, or a replayed trajectory.

    Exactly one of ``speed_through_water_ms(t)`` (m/s), ``power_w(t)`` (W) or
    ``trajectory(t)`` (bow position m, speed over ground m/s, recorded) drives it.
    """

    speed_through_water_ms: Callable[[float], float] | None = None
    power_w: Callable[[float], float] | None = None
    offset_m: float = 0.0
    trajectory: Callable[[float], tuple[float, float]] | None = None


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
    initial_speed_ms: float | Sequence[float],
    follower_offset_m: float = 0.0,
    start_at_cruise_power: bool = False,
) -> pd.DataFrame:
    """Simulate a leader and a string of followers; one row per vessel and step.

    ``initial_speed_ms`` (over ground, m/s) is one speed for all vessels or one per vessel,
    leader first. Engines start at 0 W, as in the study, or with ``start_at_cruise_power``
    at the power that holds each vessel's initial speed (a run joined under way).

    Returns
    -------
    pandas.DataFrame
        ``time_s``, ``vessel`` (0 leader, 1.. followers), ``position_m`` (bow, downstream),
        ``speed_ms``, ``speed_through_water_ms``, ``power_w``, ``gap_m`` (to the predecessor),
        ``time_gap_s``, ``depth_below_keel_m``, ``cross_section_m2``, ``stream_ms``,
        ``reward``, ``collided``, ``grounded`` (:func:`ais_follow.sim.simulator.safety_state`).
    """
    vessel, dt = config.vessel, config.dt_s
    length = vessel.length_m
    n = n_followers + 1
    offsets = np.r_[leader.offset_m, np.full(n_followers, follower_offset_m)]
    position = -np.arange(n) * (initial_gap_m + length)
    speed = np.broadcast_to(np.asarray(initial_speed_ms, float), (n,)).copy()
    origin_m = leader.trajectory(0.0)[0] if leader.trajectory is not None else 0.0
    power = np.zeros(n)
    if start_at_cruise_power:
        geometry = dynamics.RiverGeometry(*river.at(position, offsets))
        power = dynamics.power_for_acceleration(vessel, np.zeros(n), speed, geometry)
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
        safety = safety_state(vessel, gap, depth, through_water, area)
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
                safety.collision,
                safety.grounding,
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
        if leader.trajectory is not None:
            recorded_position_m, new_speed[0] = leader.trajectory(t + dt)
            new_position[0] = recorded_position_m - origin_m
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
        "collided",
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
    event = _choose_event(samples, event_id, path)
    rows = samples[samples["event_id"] == event].sort_values("time")
    t_event = (rows["time"] - rows["time"].iloc[0]).dt.total_seconds().to_numpy()
    if t_event[-1] < min_duration_s:
        raise InputError(
            path, f"event {event} lasts {t_event[-1]:.0f} s, less than {min_duration_s:.0f} s"
        )
    return _pair_on_grid(rows, t_event, event)


def _choose_event(samples: pd.DataFrame, event_id: int | None, path: Path) -> int:
    if event_id is not None:
        if event_id not in set(samples["event_id"]):
            raise InputError(path, f"no event {event_id}", field="event_id")
        return int(event_id)
    usable = samples.groupby("event_id").agg(
        n=("time", "size"), with_time_gap=("time_gap_s", lambda v: v.notna().mean())
    )
    usable = usable[usable["with_time_gap"] == 1.0]
    if usable.empty:
        raise InputError(path, "no event has time gaps throughout")
    return int(usable["n"].idxmax())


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
