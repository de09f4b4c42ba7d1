"""Randomised variants of the sine, rhine and platoon scenarios (``validate --variants``).

Each draw changes what the study's single cases hold fixed (river phase, wavelengths and
stream; the leader's speed schedule or engine powers; up- or downstream; start kilometre
and lateral offset; start speeds and gaps; the platoon's drop time and depth), within
:class:`ais_follow.validation.config.VariantConfig`'s ranges. A draw is excluded only where
its leader's speed through the water falls below the study's 2 m/s floor (a leader at
0.02 MW drifting backwards upstream), or where its first follower collides with the leader
even at zero power from the start (no controller can avoid that); the excluded draws are
kept and reported with their reason, and more than ``max_excluded_share`` of them is an
error.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pandas as pd

from ais_follow.errors import ConfigError
from ais_follow.river.profile import RiverProfile
from ais_follow.sim.observation import FollowerState
from ais_follow.sim.simulator import EnvConfig
from ais_follow.validation.config import VARIANT_SCENARIOS, VariantConfig
from ais_follow.validation.scenarios import (
    ChainCase,
    Leader,
    ProfileRiver,
    RiverModel,
    SineRiver,
    platoon_case,
    power_schedule,
    rhine_case,
    run_cases,
    sine_case,
    smooth_steps,
)

SPEED_TOLERANCE_MS = 0.01
"""Allowed below the leader's speed floor, m/s: a sine leader's speed is prescribed through
the water at the stream where the step starts, so at 2 m/s it reads up to 0.002 m/s less
where the stream changes along the step."""


MAX_DRAWS_PER_VARIANT = 10
"""Draws per wanted variant after which drawing gives up (a range that excludes nearly all)."""


@dataclass(frozen=True)
class Variant:
    """One drawn variant: its case and the parameters that describe it (for the report)."""

    scenario: str
    draw: int
    case: ChainCase
    parameters: dict[str, float]


def _direction(rng: np.random.Generator, config: VariantConfig) -> int:
    return -1 if rng.random() < config.upstream_share else 1


def _uniform(rng: np.random.Generator, bounds: tuple[float, float]) -> float:
    return float(rng.uniform(*bounds))


def _start_speeds(
    river: RiverModel,
    speeds_through_water_ms: np.ndarray,
    gap_m: float,
    offsets_m: np.ndarray,
    length_m: float,
) -> tuple[float, ...]:
    """Speeds over ground at the start (m/s): through the water plus the stream there."""
    position = -np.arange(len(speeds_through_water_ms)) * (gap_m + length_m)
    _, _, stream = river.at(position, offsets_m)
    return tuple(float(v) for v in np.ravel(speeds_through_water_ms + stream))


def draw_sine(
    rng: np.random.Generator, config: VariantConfig, env: EnvConfig, draw: int
) -> Variant:
    """A variant of the sinus river (:func:`ais_follow.validation.scenarios.sine_case`)."""
    base = sine_case()
    default = SineRiver()
    log_low, log_high = (math.log(f) for f in config.wavelength_factor)

    def factor() -> float:
        return math.exp(rng.uniform(log_low, log_high))

    stream = _uniform(rng, config.stream_mean_ms)
    direction = _direction(rng, config)
    river = SineRiver(
        depth_wavelength_m=default.depth_wavelength_m * factor(),
        depth_phase_rad=rng.uniform(0, 2 * math.pi),
        area_wavelength_m=default.area_wavelength_m * factor(),
        area_phase_rad=rng.uniform(0, 2 * math.pi),
        stream_mean_ms=stream,
        stream_amplitude_ms=default.stream_amplitude_ms * stream / default.stream_mean_ms,
        stream_wavelength_m=default.stream_wavelength_m * factor(),
        stream_phase_rad=rng.uniform(0, 2 * math.pi),
        direction=direction,
    )
    schedule = base.leader.speed_through_water_ms
    starts = [0.0] + [
        t + rng.uniform(-config.schedule_shift_s, config.schedule_shift_s)
        for t in schedule.starts_s[1:]
    ]
    levels = [schedule.values[0]] + [
        _uniform(rng, config.leader_speed_ms) for _ in schedule.values[1:]
    ]
    ramp = _uniform(rng, config.ramp_s)
    gap = _uniform(rng, config.initial_gap_m)
    follower = _uniform(rng, config.start_speed_ms)
    speeds = _start_speeds(
        river, np.array([levels[0], follower]), gap, np.zeros(2), env.vessel.length_m
    )
    case = ChainCase(
        river,
        Leader(speed_through_water_ms=smooth_steps(list(zip(starts, levels, strict=True)), ramp)),
        base.duration_s,
        gap,
        speeds,
    )
    parameters = {
        "direction": direction,
        "stream_mean_ms": stream,
        "depth_wavelength_m": river.depth_wavelength_m,
        "area_wavelength_m": river.area_wavelength_m,
        "stream_wavelength_m": river.stream_wavelength_m,
        "ramp_s": ramp,
        "initial_gap_m": gap,
        "follower_start_speed_through_water_ms": follower,
        **{f"leader_level_{k}_ms": v for k, v in enumerate(levels)},
        **{f"leader_level_{k}_start_s": t for k, t in enumerate(starts)},
    }
    return Variant("sine", draw, case, parameters)


def _start_km(
    rng: np.random.Generator, config: VariantConfig, profile: RiverProfile, direction: int
) -> float:
    """A start km in the first ``start_km_share`` of the profile seen along the travel."""
    first, last = float(profile.km[0]), float(profile.km[-1])
    into = rng.uniform(0.0, config.start_km_share) * (last - first)
    km_grows_along_travel = direction * profile.km_per_downstream_km > 0
    return first + into if km_grows_along_travel else last - into


def _profile_start(
    rng: np.random.Generator, config: VariantConfig, env: EnvConfig, profile: RiverProfile
) -> tuple[int, float, ProfileRiver]:
    """Direction, start km and the river along the travel of a profile variant."""
    direction = _direction(rng, config)
    km = _start_km(rng, config, profile, direction)
    return direction, km, ProfileRiver(profile, km, env.vessel.draught_m, direction)


def draw_rhine(
    rng: np.random.Generator,
    config: VariantConfig,
    env: EnvConfig,
    draw: int,
    profile: RiverProfile,
) -> Variant:
    """A variant of the Middle Rhine case (:func:`ais_follow.validation.scenarios.rhine_case`)."""
    base = rhine_case(profile, draught_m=env.vessel.draught_m)
    direction, km, river = _profile_start(rng, config, env, profile)
    powers = [_uniform(rng, config.leader_power_w) for _ in range(2)]
    change = rng.uniform(0.25, 0.75) * base.duration_s
    offsets = np.array([_uniform(rng, config.offset_m), _uniform(rng, config.offset_m)])
    gap = _uniform(rng, config.initial_gap_m)
    start = np.array([_uniform(rng, config.start_speed_ms) for _ in range(2)])
    speeds = _start_speeds(river, start, gap, offsets, env.vessel.length_m)
    leader = Leader(
        power_w=power_schedule([(0.0, powers[0]), (change, powers[1])]), offset_m=offsets[0]
    )
    case = ChainCase(
        river, leader, base.duration_s, gap, speeds, follower_offset_m=float(offsets[1])
    )
    parameters = {
        "direction": direction,
        "km_start": km,
        "leader_power_0_w": powers[0],
        "leader_power_1_w": powers[1],
        "leader_power_change_s": change,
        "leader_offset_m": offsets[0],
        "follower_offset_m": offsets[1],
        "initial_gap_m": gap,
        "leader_start_speed_through_water_ms": start[0],
        "follower_start_speed_through_water_ms": start[1],
    }
    return Variant("rhine", draw, case, parameters)


def draw_platoon(
    rng: np.random.Generator,
    config: VariantConfig,
    env: EnvConfig,
    draw: int,
    profile: RiverProfile,
) -> Variant:
    """A variant of the platoon (:func:`ais_follow.validation.scenarios.platoon_case`)."""
    base = platoon_case(profile, env.vessel.draught_m)
    direction, km, river = _profile_start(rng, config, env, profile)
    drop = _uniform(rng, config.drop_time_s)
    drop_power = _uniform(
        rng, config.drop_power_w if direction > 0 else config.upstream_drop_power_w
    )
    starts = [0.0, 1000.0 + rng.uniform(-400, 400), min(2000.0 - rng.uniform(0, 400), drop)]
    powers = [_uniform(rng, config.leader_power_w) for _ in range(4)]
    schedule = [
        *zip(starts, powers[:3], strict=True),
        (drop, drop_power),
        (drop + config.drop_duration_s, powers[3]),
    ]
    offset = _uniform(rng, config.offset_m)
    gap = _uniform(rng, config.platoon_gap_m)
    start_speed = _uniform(rng, config.start_speed_ms)
    n = base.n_followers + 1
    speeds = _start_speeds(
        river, np.full(n, start_speed), gap, np.full(n, offset), env.vessel.length_m
    )
    case = ChainCase(
        river,
        Leader(power_w=power_schedule(schedule), offset_m=offset),
        base.duration_s,
        gap,
        speeds,
        n_followers=base.n_followers,
        follower_offset_m=offset,
        disturbance_s=drop,
    )
    parameters = {
        "direction": direction,
        "km_start": km,
        "drop_time_s": drop,
        "drop_power_w": drop_power,
        **{f"leader_power_{k}_w": p for k, p in enumerate(powers)},
        **{f"leader_power_{k}_start_s": t for k, t in enumerate(starts)},
        "offset_m": offset,
        "initial_gap_m": gap,
        "start_speed_through_water_ms": start_speed,
    }
    return Variant("platoon", draw, case, parameters)


@dataclass(frozen=True)
class VariantSet:
    """The accepted variants of one scenario and every excluded draw.

    ``excluded`` has one row per excluded draw: ``scenario``, ``draw``, the leader's minimum
    speed through the water (m/s) and the draw's parameters.
    """

    scenario: str
    variants: list[Variant]
    excluded: pd.DataFrame


LEADER_BELOW_FLOOR = "leader below the speed floor"
"""``excluded_reason`` of a draw whose leader falls below ``min_leader_speed_ms``."""
UNAVOIDABLE_COLLISION = "collision at zero power"
"""``excluded_reason`` of a draw whose first follower collides even at zero power."""
EXCLUSION_COLUMNS = ("excluded_reason", "leader_min_speed_through_water_ms", "zero_power_min_gap_m")
"""Columns an excluded draw's row has besides its parameters (empty for the accepted ones)."""


@dataclass(frozen=True)
class ZeroPower:
    """A controller that keeps every engine at 0 W (the most a follower can do to fall back)."""

    name: str = "zero_power"

    def __call__(self, state: FollowerState) -> np.ndarray:
        """0 W for each follower."""
        return np.zeros_like(np.asarray(state.speed_ms, float))


def zero_power_min_gap(env: EnvConfig, cases: list[ChainCase]) -> np.ndarray:
    """Each case's lowest gap (m) of its first follower to the leader at zero power."""
    return _draw_checks(env, cases, with_followers=True)[1]


def _draw_checks(
    env: EnvConfig, cases: list[ChainCase], with_followers: bool
) -> tuple[np.ndarray, np.ndarray]:
    """Each case's lowest leader speed and first follower's lowest gap, from one run.

    The leader's speed through the water, m/s; the gap at zero power, m (infinite without
    followers). The leader's run does not depend on its followers, so the zero-power run gives both.
    """
    run = run_cases(env, cases, ZeroPower() if with_followers else None)
    leader = run.series["speed_through_water_ms"][:, :, 0].min(axis=0)
    if not with_followers:
        return leader, np.full(len(cases), np.inf)
    return leader, run.series["gap_m"][:, :, 1].min(axis=0)


def _exclusion_reason(config: VariantConfig, leader_min_ms: float, gap_m: float) -> str | None:
    """Why a draw is excluded (``None``: accepted).

    From its leader's lowest speed through the water (m/s) and its first follower's lowest
    gap at zero power (m).
    """
    if leader_min_ms < config.min_leader_speed_ms - SPEED_TOLERANCE_MS:
        return LEADER_BELOW_FLOOR
    if gap_m < 0.0:
        return UNAVOIDABLE_COLLISION
    return None


def leader_min_speed(env: EnvConfig, cases: list[ChainCase]) -> np.ndarray:
    """Each case's minimum leader speed through the water over the run, m/s (leaders alone)."""
    return _draw_checks(env, cases, with_followers=False)[0]


def draw_variants(
    scenario: str,
    n: int,
    seed: int,
    env: EnvConfig,
    profile: RiverProfile,
    config: VariantConfig | None = None,
) -> VariantSet:
    """``n`` accepted variants of ``scenario``, drawn from ``seed``.

    Draws are made in batches and checked with the leader alone (its run does not depend on
    the followers) and, with ``config.exclude_unavoidable_collisions``, with the followers at
    zero power (:func:`zero_power_min_gap`: a first follower below 0 m collides whatever
    drives it); the first ``n`` accepted draws are kept, in draw order, so a seed gives the
    same variants whatever else runs.

    Raises
    ------
    ConfigError
        For an unknown scenario, or where more than ``max_excluded_share`` of the draws
        are excluded.
    """
    config = config or VariantConfig()
    if scenario not in VARIANT_SCENARIOS:
        raise ConfigError(f"variants exist for {list(VARIANT_SCENARIOS)}, not {scenario!r}")
    if n < 1:
        raise ConfigError(f"variants must be at least 1, got {n}")
    drawer: Callable[[np.random.Generator, int], Variant]
    index = VARIANT_SCENARIOS.index(scenario)
    rng = np.random.default_rng(np.random.SeedSequence([seed, index]))
    if scenario == "sine":
        drawer = lambda g, d: draw_sine(g, config, env, d)  # noqa: E731
    elif scenario == "rhine":
        drawer = lambda g, d: draw_rhine(g, config, env, d, profile)  # noqa: E731
    else:
        drawer = lambda g, d: draw_platoon(g, config, env, d, profile)  # noqa: E731
    accepted: list[Variant] = []
    excluded: list[dict[str, float | str]] = []
    draws = 0
    most_draws = MAX_DRAWS_PER_VARIANT * n + 20
    while len(accepted) < n:
        if draws >= most_draws:
            raise ConfigError(
                f"{scenario}: only {len(accepted)} of {n} variants accepted in {draws} draws "
                f"(the leader falls below {config.min_leader_speed_ms} m/s through the water "
                "in the others); narrow the ranges"
            )
        # as many as should give the rest at the acceptance so far (at least 1 in 10)
        share = max(len(accepted) / draws if draws else 1.0, 0.1)
        size = min(math.ceil((n - len(accepted)) / share) + 2, most_draws - draws)
        batch = [drawer(rng, draws + k) for k in range(size)]
        cases = [v.case for v in batch]
        lowest, least_gap = _draw_checks(env, cases, config.exclude_unavoidable_collisions)
        for variant, speed, gap in zip(batch, lowest, least_gap, strict=True):
            if len(accepted) == n:
                break  # the rest of the batch is not counted as drawn
            draws += 1
            reason = _exclusion_reason(config, speed, gap)
            if reason is None:
                accepted.append(variant)
                continue
            values = (reason, float(speed), float(gap))
            excluded.append(
                {
                    "scenario": scenario,
                    "draw": variant.draw,
                    **dict(zip(EXCLUSION_COLUMNS, values, strict=True)),
                    **variant.parameters,
                }
            )
    if len(excluded) > config.max_excluded_share * draws:
        raise ConfigError(
            f"{scenario}: {len(excluded)} of {draws} variant draws excluded (leader below "
            f"{config.min_leader_speed_ms} m/s through the water, or a collision even at "
            f"zero power), more than max_excluded_share {config.max_excluded_share}; narrow "
            "the ranges"
        )
    return VariantSet(scenario, accepted, pd.DataFrame(excluded))
