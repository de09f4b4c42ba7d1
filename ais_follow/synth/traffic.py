"""Synthetic inland traffic with known following behaviour (the ground truth of ``synth``).

Vessels enter a river section at both ends at random times and travel along it in lanes
(downstream traffic on one side, upstream on the other, with scatter). Each has a cruise
speed through the water, so its speed over ground responds to the stream profile. A vessel
that catches up with a slower one in its lane follows it with a kinematic controller whose
desired bow-to-stern **time gap** (gap over its own speed through the water) is drawn per
vessel from a lognormal; in steady following the gap is that time gap times the speed. Where
the river is wide, some vessels overtake instead (they move out of the lane, pass, and move
back). Everything is vectorised over the vessels on the river; the loop is over time steps.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from ais_follow.river.axis import RiverAxis
from ais_follow.river.profile import RiverProfile
from ais_follow.synth.config import AisRealism, TrafficConfig
from ais_follow.synth.leaders import leaders_at_once

OVERTAKE_SHIFT_M = 40.0
"""Lateral move out of the lane, towards the river's middle, to overtake, m (never across
the middle: each direction keeps to its own side of the axis, so opposing traffic never
meets hull to hull)."""
SIDE_CLEARANCE_M = 1.0
"""Least distance between a hull and the axis line (the middle of the river), m."""
FALL_BACK_MS = 0.3
"""Largest speed deficit to the leader with which a follower opens a too-short gap, m/s."""
MIN_UPSTREAM_GROUND_SPEED_MS = 1.3
"""Least cruising speed over ground, m/s (against the stream vessels add power to keep it).

It is a cruising floor only: it never overrides keeping a safe gap. A follower closer than
its desired gap may drop below it (it queues), and every vessel brakes in time to keep
:data:`MIN_SAFE_GAP_M` to the vessel ahead."""
SETTLED_MARGIN = 1.1
"""A follower counts as deliberately following once its gap is within 10 % of the desired."""
MIN_SAFE_GAP_M = 50.0
"""Least bow-to-stern gap a skipper keeps to the vessel ahead in the lane, m (or half the
desired gap, where that is more)."""


def make_fleet(
    config: TrafficConfig, rng: np.random.Generator, realism: AisRealism | None = None
) -> pd.DataFrame:
    """Draw the vessels: entry time, direction, dimensions, antenna, speed, lane, time gap.

    ``realism`` sets the AIS installation of each vessel: where its antenna is (mostly aft
    of midships, the wheelhouse of an inland motor vessel) and whether it sends dimensions.

    Returns
    -------
    pandas.DataFrame
        One row per vessel, with lengths, beams, draughts and antenna distances in m, speeds
        in m/s, times in s from the start of the simulation.
    """
    span_h = config.hours + config.warmup_hours
    n = max(int(rng.poisson(config.vessels_per_day * span_h / 24.0)), 2)
    kind = rng.choice(
        ["cargo", "convoy", "small"],
        size=n,
        p=[
            1 - config.convoy_share - config.small_craft_share,
            config.convoy_share,
            config.small_craft_share,
        ],
    )
    cargo_length = rng.choice(
        [80.0, 86.0, 105.0, 110.0, 125.0, 135.0], size=n, p=[0.1, 0.15, 0.15, 0.35, 0.1, 0.15]
    )
    wide = rng.random(n) < 0.3  # a third of the 135 m vessels are 17.7 m wide (Jowi class)
    cargo_beam = np.select(
        [cargo_length <= 86, cargo_length <= 125], [9.5, 11.45], np.where(wide, 17.7, 11.45)
    )
    length = np.select(
        [kind == "convoy", kind == "small"],
        [rng.uniform(170, 190, n), rng.uniform(12, 25, n)],
        cargo_length,
    )
    beam = np.select(
        [kind == "convoy", kind == "small"], [22.8, rng.uniform(3.5, 5.0, n)], cargo_beam
    )
    draught = np.select([kind == "small"], [rng.uniform(0.8, 1.5, n)], rng.uniform(1.5, 3.5, n))
    length = np.round(length)  # AIS dimensions are whole metres
    realism = realism or AisRealism()
    aft = rng.random(n) < realism.antenna_aft_share
    to_bow = np.round(length * np.where(aft, rng.uniform(0.55, 0.92, n), rng.uniform(0.1, 0.9, n)))
    to_port = np.round(beam * rng.uniform(0.2, 0.8, n))
    cruise_tw = np.select(
        [kind == "convoy", kind == "small"],
        [rng.uniform(2.8, 3.4, n), rng.uniform(5.0, 7.0, n)],
        rng.uniform(3.4, 4.8, n),
    )
    direction = np.where(rng.random(n) < 0.5, 1, -1)
    lane = direction * config.lane_offset_m + rng.normal(0, config.lane_scatter_m, n)
    side = np.sign(direction * config.lane_offset_m)  # each direction on its own side
    lane = side * np.maximum(side * lane, beam / 2 + SIDE_CLEARANCE_M)
    fleet = pd.DataFrame(
        {
            "vessel_id": [f"{100_000_001 + i}" for i in range(n)],
            "kind": kind,
            "ais_class": np.where(kind == "small", "B", "A"),
            "entry_s": np.sort(
                rng.uniform(-config.warmup_hours * 3600.0, config.hours * 3600.0, n)
            ),
            "direction": direction,
            "length_m": length,
            "beam_m": beam,
            "draught_m": np.round(draught, 1),
            "to_bow_m": to_bow,
            "to_stern_m": length - to_bow,
            "to_port_m": to_port,
            "to_starboard_m": np.maximum(np.round(beam) - to_port, 1.0),
            "cruise_speed_through_water_ms": cruise_tw,
            "lane_offset_m": lane,
            "drawn_time_gap_s": rng.lognormal(config.mu, config.sigma, n),
            "overtaker": rng.random(n) < config.overtake_share,
            "ship_type": np.select([kind == "convoy", kind == "small"], [79, 37], 79),
            "eri_ship_type": np.select([kind == "convoy", kind == "small"], [8210, 8000], 8010),
            "sends_dimensions": rng.random(n) >= realism.no_dimensions_share,
        }
    )
    return fleet


def progress_to_km(axis: RiverAxis, progress_m: np.ndarray) -> np.ndarray:
    """River kilometre of downstream progress along the axis line (m)."""
    return axis.chainage_to_km(np.asarray(progress_m, float) * axis.downstream_sign)


@dataclass
class _State:
    """Kinematic state of every vessel (inactive ones are masked)."""

    active: np.ndarray
    done: np.ndarray
    centre_m: np.ndarray  # downstream progress of the hull centre along the axis line, m
    offset_m: np.ndarray  # lateral offset of the hull centre, m
    target_offset_m: np.ndarray
    speed_ms: np.ndarray  # speed over ground in the direction of travel, m/s
    overtaking: np.ndarray
    passing: np.ndarray  # index of the vessel being overtaken, or -1
    settled: np.ndarray  # index of the vessel followed at the desired gap, or -1


def simulate(
    fleet: pd.DataFrame,
    axis: RiverAxis,
    profile: RiverProfile,
    config: TrafficConfig,
    record_every_s: float = 1.0,
) -> pd.DataFrame:
    """Run the traffic model and return the true state of every vessel over time.

    Parameters
    ----------
    fleet
        Vessels from :func:`make_fleet`.
    axis
        River axis (kilometres grow downstream).
    profile
        River profile (stream and width).
    config
        Traffic settings.
    record_every_s
        Interval of the returned states, s (a multiple of ``config.dt_s``); states are
        returned for ``0 <= t <= hours``.

    Returns
    -------
    pandas.DataFrame
        Columns ``t_s``, ``vessel`` (fleet row), ``centre_m`` (downstream progress of the hull
        centre along the axis line, m; :func:`progress_to_km` gives its km), ``offset_m``,
        ``speed_ms``
        (over ground, in the direction of travel), ``stream_ms`` (at the vessel, positive
        downstream), ``speed_through_water_ms``, ``heading_offset_deg`` (drift angle from
        lateral motion), ``engaged`` (the vessel deliberately follows, keeping its drawn
        time gap: engaged behind the same leader since it came within
        :data:`SETTLED_MARGIN` of its desired gap) and ``target`` (the fleet row it follows,
        or -1).
    """
    n = len(fleet)
    d = fleet["direction"].to_numpy().astype(float)
    length = fleet["length_m"].to_numpy()
    beam = fleet["beam_m"].to_numpy()
    cruise = fleet["cruise_speed_through_water_ms"].to_numpy()
    lane = fleet["lane_offset_m"].to_numpy()
    t_gap = fleet["drawn_time_gap_s"].to_numpy()
    entry = fleet["entry_s"].to_numpy()
    overtaker = fleet["overtaker"].to_numpy()
    accel = np.where(fleet["kind"].to_numpy() == "small", 0.08, 0.015)
    # positions are downstream progress along the axis line, m (see progress_to_km)
    low, high = sorted((0.0, axis.downstream_sign * axis.line.length))
    start_m = np.where(d > 0, low + length / 2 + 10, high - length / 2 - 10)
    end_m = np.where(d > 0, high, low)
    state = _State(
        active=np.zeros(n, bool),
        done=np.zeros(n, bool),
        centre_m=start_m.copy(),
        offset_m=lane.copy(),
        target_offset_m=lane.copy(),
        speed_ms=np.zeros(n),
        overtaking=np.zeros(n, bool),
        passing=np.full(n, -1),
        settled=np.full(n, -1),
    )
    stream = np.zeros(n)
    width = np.full(n, 300.0)
    records: list[dict[str, np.ndarray]] = []
    dt = config.dt_s
    every = max(round(record_every_s / dt), 1)
    t_end = config.hours * 3600.0
    step = 0
    t = -config.warmup_hours * 3600.0
    while t <= t_end + 1e-9:
        _enter(state, entry, t, d, start_m, length, cruise, stream)
        idx = np.flatnonzero(state.active)
        if len(idx):
            if step % 10 == 0:
                km = progress_to_km(axis, state.centre_m[idx])
                river = profile.sample(km, state.offset_m[idx])
                stream[idx], width[idx] = river.stream_ms, river.width_m
            lateral_before = state.offset_m[idx].copy()
            engaged, target = _control(
                state,
                idx,
                d,
                length,
                beam,
                cruise,
                lane,
                t_gap,
                overtaker,
                accel,
                stream,
                width,
                config,
                dt,
            )
            drift = (state.offset_m[idx] - lateral_before) / dt
            if step % every == 0 and t >= 0:
                v_tw = state.speed_ms[idx] - d[idx] * stream[idx]
                records.append(
                    {
                        "t_s": np.full(len(idx), t),
                        "vessel": idx,
                        "centre_m": state.centre_m[idx].copy(),
                        "offset_m": state.offset_m[idx].copy(),
                        "speed_ms": state.speed_ms[idx].copy(),
                        "stream_ms": stream[idx].copy(),
                        "speed_through_water_ms": v_tw,
                        "heading_offset_deg": np.degrees(
                            np.arctan2(drift * d[idx], np.maximum(state.speed_ms[idx], 0.1))
                        ),
                        "engaged": engaged,
                        "target": target,
                    }
                )
            leaving = d[idx] * (state.centre_m[idx] - end_m[idx]) > 0
            state.active[idx[leaving]] = False
            state.done[idx[leaving]] = True
        t += dt
        step += 1
    if not records:
        return pd.DataFrame(
            columns=[
                "t_s",
                "vessel",
                "centre_m",
                "offset_m",
                "speed_ms",
                "stream_ms",
                "speed_through_water_ms",
                "heading_offset_deg",
                "engaged",
                "target",
            ]
        )
    return pd.DataFrame({k: np.concatenate([r[k] for r in records]) for k in records[0]})


def _enter(
    state: _State,
    entry: np.ndarray,
    t: float,
    d: np.ndarray,
    start_m: np.ndarray,
    length: np.ndarray,
    cruise: np.ndarray,
    stream: np.ndarray,
) -> None:
    """Start the vessels whose entry time has come, unless their entry is still occupied."""
    waiting = np.flatnonzero(~state.active & ~state.done & (entry <= t))
    for i in waiting:
        same = np.flatnonzero(state.active & (d == d[i]))
        if len(same) and np.min(np.abs(state.centre_m[same] - start_m[i])) < 400.0 + length[i]:
            continue  # entry blocked: wait for the vessel ahead to move on
        state.active[i] = True
        state.speed_ms[i] = max(cruise[i] + d[i] * stream[i], MIN_UPSTREAM_GROUND_SPEED_MS)


ALONGSIDE_MARGIN_M = 30.0
"""A lateral move waits while another hull is alongside, or less than this ahead or astern, m."""


def _cuts_in(
    centre_m: np.ndarray,
    offset_m: np.ndarray,
    drift_m: np.ndarray,
    length_m: np.ndarray,
    beam_m: np.ndarray,
) -> np.ndarray:
    """Which lateral moves would swing a hull into one alongside (either direction of travel).

    Parameters
    ----------
    centre_m, offset_m
        Hull centres: downstream progress and lateral offset, m.
    drift_m
        The lateral move of this step, m.
    length_m, beam_m
        Hull dimensions, m.

    Returns
    -------
    numpy.ndarray
        True where the move must wait (it would start a lateral overlap with a hull that
        overlaps longitudinally, within :data:`ALONGSIDE_MARGIN_M`).
    """
    moving = drift_m != 0
    if not moving.any():  # most steps: nothing to check
        return moving
    rows = np.flatnonzero(moving)  # only the hulls that move are checked, against all
    front, back = centre_m + length_m / 2, centre_m - length_m / 2
    alongside = (
        np.minimum(front[rows, None], front[None, :]) - np.maximum(back[rows, None], back[None, :])
        > -ALONGSIDE_MARGIN_M
    )
    alongside[np.arange(len(rows)), rows] = False  # a hull is not alongside itself
    half = beam_m / 2

    def lateral_overlap(offsets: np.ndarray) -> np.ndarray:
        low, high = offsets - half, offsets + half
        return (
            np.minimum(high[rows, None], high[None, :]) - np.maximum(low[rows, None], low[None, :])
            > 0
        )

    # against the others' moves of the same step too: two hulls drifting towards each other
    starts = lateral_overlap(offset_m + drift_m) & ~lateral_overlap(offset_m)
    waits = np.zeros(len(drift_m), dtype=bool)
    waits[rows] = (alongside & starts).any(axis=1)
    return waits


def _control(
    state: _State,
    idx: np.ndarray,
    d: np.ndarray,
    length: np.ndarray,
    beam: np.ndarray,
    cruise: np.ndarray,
    lane: np.ndarray,
    t_gap: np.ndarray,
    overtaker: np.ndarray,
    accel: np.ndarray,
    stream: np.ndarray,
    width: np.ndarray,
    config: TrafficConfig,
    dt: float,
) -> tuple[np.ndarray, np.ndarray]:
    """One step of speed and lane control for the active vessels ``idx``.

    Returns which of them deliberately follow (``engaged``) and the fleet row each follows
    (-1 for none).
    """
    di = d[idx]
    centre = state.centre_m[idx]
    left = state.offset_m[idx] - beam[idx] / 2
    right = state.offset_m[idx] + beam[idx] / 2
    leader_local, gap = leaders_at_once(di, centre, length[idx], left, right)
    has = leader_local >= 0
    lead = np.where(has, idx[np.maximum(leader_local, 0)], -1)
    # speed over ground at cruise; against a strong stream skippers add power so that they
    # keep at least MIN_UPSTREAM_GROUND_SPEED_MS over ground
    free = np.maximum(cruise[idx] + di * stream[idx], MIN_UPSTREAM_GROUND_SPEED_MS)
    v = state.speed_ms[idx]
    v_tw = np.maximum(v - di * stream[idx], 0.5)
    desired_gap = t_gap[idx] * v_tw
    v_lead = np.where(has, state.speed_ms[np.maximum(lead, 0)], np.inf)
    # overtaking: a fast overtaker behind a slower leader in a wide river moves out of lane
    wants_past = (
        has
        & overtaker[idx]
        & (free > v_lead + 0.3)
        & (gap < 1.2 * desired_gap + 300)
        & (width[idx] >= config.overtake_min_width_m)
    )
    start_pass = wants_past & ~state.overtaking[idx]
    state.overtaking[idx[start_pass]] = True
    state.passing[idx[start_pass]] = lead[start_pass]
    passer = idx[start_pass]
    side = np.sign(lane[passer])
    inner = np.maximum(np.abs(lane[passer]) - OVERTAKE_SHIFT_M, beam[passer] / 2 + SIDE_CLEARANCE_M)
    state.target_offset_m[passer] = side * inner
    # done passing once clear ahead of the vessel passed
    passing = state.passing[idx]
    passed_centre = state.centre_m[np.maximum(passing, 0)]
    clear = state.overtaking[idx] & (
        (passing < 0)
        | (
            di * (centre - passed_centre)
            > (length[idx] + length[np.maximum(passing, 0)]) / 2 + 150.0
        )
        | ~state.active[np.maximum(passing, 0)]
    )
    state.overtaking[idx[clear]] = False
    state.passing[idx[clear]] = -1
    state.target_offset_m[idx[clear]] = lane[idx[clear]]
    # following: close the gap error towards the drawn time gap, and take the leader's track
    engaged = has & ~state.overtaking[idx] & (gap < 2.5 * desired_gap + 500)
    # a skipper drops back to the desired gap slowly: at most FALL_BACK_MS slower than the
    # leader; at or beyond the desired gap never below the least cruising speed unless the
    # leader itself is slower, but closer than that below it too (queueing, not crawling)
    cruising_floor = np.minimum(v_lead, MIN_UPSTREAM_GROUND_SPEED_MS)
    floor = np.maximum(v_lead - FALL_BACK_MS, np.where(gap >= desired_gap, cruising_floor, 0.3))
    v_follow = np.maximum(v_lead + (gap - desired_gap) / config.following_tau_s, floor)
    target = np.where(engaged, np.minimum(free, v_follow), free)
    # everyone brakes in time: the closing speed at which the rate-limited deceleration
    # still stops the approach at the safe gap
    safe_gap = np.maximum(MIN_SAFE_GAP_M, 0.5 * desired_gap)
    room = np.maximum(gap - safe_gap, 0.0)
    v_safe = v_lead + np.sqrt(2.0 * accel[idx] * room) - np.where(gap < safe_gap, 0.1, 0.0)
    target = np.where(has, np.minimum(target, v_safe), target)
    target = np.maximum(target, 0.0)
    max_step = accel[idx] * dt  # np.minimum/maximum: np.clip costs more on small arrays
    step = np.minimum(np.maximum(target - v, -max_step), max_step)
    # an emergency brake keeps the kinematic model collision free
    close = has & (gap < 0.5 * safe_gap)
    new_v = np.where(close, np.minimum(v + step, v_lead), v + step)
    state.speed_ms[idx] = np.maximum(new_v, 0.0)
    follow_track = engaged & (gap < 1.5 * desired_gap + 300)
    state.target_offset_m[idx[follow_track]] = state.offset_m[lead[follow_track]]
    side = np.sign(lane[idx])  # never across the middle, whatever track is followed
    inner = beam[idx] / 2 + SIDE_CLEARANCE_M
    state.target_offset_m[idx] = side * np.maximum(side * state.target_offset_m[idx], inner)
    drift = np.minimum(
        np.maximum(state.target_offset_m[idx] - state.offset_m[idx], -0.3 * dt), 0.3 * dt
    )
    drift[_cuts_in(centre, state.offset_m[idx], drift, length[idx], beam[idx])] = 0.0
    state.offset_m[idx] += drift
    state.centre_m[idx] += di * state.speed_ms[idx] * dt
    # deliberately following: engaged behind the same leader since the gap first came within
    # SETTLED_MARGIN of the desired one (closing in or opening up is not following yet) ...
    same = engaged & (state.settled[idx] == lead)
    arrived = engaged & (np.abs(gap - desired_gap) <= (SETTLED_MARGIN - 1) * desired_gap)
    state.settled[idx] = np.where(same | arrived, lead, -1)
    # ... and while the following law sets its speed (not its own cruise speed: a leader
    # faster than the follower can go pulls away, and that is not following)
    deliberate = (state.settled[idx] >= 0) & (v_follow <= free)
    return deliberate, np.where(deliberate, state.settled[idx], -1)
