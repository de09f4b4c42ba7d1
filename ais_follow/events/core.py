"""Following-event detection: who follows whom, at what gap and time gap.

The pipeline, each step a function of arrays:

1. the reports are referenced to the river axis (chainage, lateral offset);
2. :func:`resample` puts every vessel on a common time grid (default 10 s), interpolating
   in river coordinates (so sparse reports along a bend do not cut the corner) across
   report gaps up to ``max_interp_gap_s`` (measured) or ``max_obstacle_gap_s`` (placed as an
   obstacle only), never across longer ones;
3. :func:`travel_state` finds each vessel's direction of travel from the chainage trend and
   its speed over ground along the axis;
4. :func:`hull_extents` places bow, stern and sides from the antenna position and the AIS
   dimensions (A/B/C/D), falling back to half the length or beam (flagged);
5. :func:`find_leaders` sorts vessels per time step and direction by progress and takes, for
   each, the nearest vessel ahead whose hull overlaps laterally (O(n log n), no pairs);
6. a sample is *following* when the leader travels the same way, the hulls overlap laterally,
   ``|v_follower - v_leader| < max_speed_diff`` and ``0 < gap <= max_gap``; the time gap is
   ``T = gap / v_through_water`` of the follower (only where that speed is above 0.5 m/s);
7. events are a pair's following episodes: runs of its following samples that bridge
   dropouts up to ``event_bridge_s`` while the follower follows no one else (hysteresis).

Vessels that cannot be measured (no dimensions, or inside a long report gap, see
:mod:`ais_follow.events.gaps`) stay in the leader search as obstacles, so the vessel behind
one is never paired with the vessel beyond.

Directions: ``+1`` downstream, ``-1`` upstream. "Progress" is the distance travelled in a
vessel's own direction along the axis, so "ahead" is larger progress.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from ais_follow.budget import check_size
from ais_follow.events.config import ExtractConfig
from ais_follow.events.gaps import (
    ABSENT,
    classify_gaps,
    grid_bytes,
    interval_histogram,
    is_long,
    median_interval_s,
)
from ais_follow.events.hulls import assumed_hull
from ais_follow.ingest.schema import HULL_FIELDS
from ais_follow.river.axis import RiverAxis
from ais_follow.river.profile import RiverProfile

DIRECTION_NAMES = {1: "downstream", -1: "upstream"}

EXTRACT_COLUMNS: tuple[str, ...] = (
    *("vessel_id", "time", "lat", "lon", "sog_ms", "cog_deg"),
    *HULL_FIELDS,
    "ship_type",
)
"""The track columns detection reads (of ``TRACK_COLUMNS``); both engines read only these.

``source`` (a string per row), ``heading_deg``, ``draught_m`` and ``eri_ship_type`` are not
used: leaving them unread is 40 % of the tracks' memory at archive scale.
"""

SAMPLE_COLUMNS = (
    "event_id",
    "time",
    "follower_id",
    "leader_id",
    "direction",
    "km",
    "offset_m",
    "follower_lat",
    "follower_lon",
    "leader_lat",
    "leader_lon",
    "gap_m",
    "time_gap_s",
    "time_gap_cap_s",
    "speed_diff_ms",
    "follower_speed_ms",
    "leader_speed_ms",
    "follower_speed_through_water_ms",
    "stream_ms",
    "lateral_overlap_m",
    "follower_length_m",
    "leader_length_m",
    "antenna_assumed",
    "beam_assumed",
    "leader_in_report_gap",
    "leader_hull_assumed",
)
"""Columns of the per-sample output (see ``docs/extract.md`` for units and meanings)."""


@dataclass
class ExtractCounts:
    """What extraction kept and dropped, by reason, in three units that never mix.

    ``reports_dropped`` counts input reports not gridded; ``dropped`` counts grid samples that
    are not following samples (each under the first reason that applies), so that
    ``grid_samples == sum(dropped) + following_samples``; ``skipped_grid_steps`` counts the grid
    steps inside *absent* report gaps (:mod:`ais_follow.events.gaps`), which never become
    samples. ``report_intervals`` is a histogram of the intervals between a vessel's
    consecutive reports (whole seconds), for the median the sparse-input check reads.
    """

    reports_in: int = 0
    vessels_in: int = 0
    grid_samples: int = 0
    reports_dropped: Counter[str] = field(default_factory=Counter)
    dropped: Counter[str] = field(default_factory=Counter)
    flagged: Counter[str] = field(default_factory=Counter)
    skipped_grid_steps: int = 0
    report_intervals: np.ndarray = field(default_factory=lambda: interval_histogram([]))
    following_samples: int = 0
    events: int = 0
    core_s: tuple[float, float] | None = None

    def owned(self, t_s: np.ndarray) -> np.ndarray:
        """Which of these times (s) this run counts: all, or those in its ``core_s`` window.

        A partition of a larger run (:mod:`ais_follow.scale.dask_engine`) sees its neighbours'
        edges too; it counts only what lies in ``[core_s[0], core_s[1])``, so that the
        partitions' counts add up to those of one run over everything.
        """
        t_s = np.asarray(t_s, float)
        if self.core_s is None:
            return np.ones(len(t_s), dtype=bool)
        return (t_s >= self.core_s[0]) & (t_s < self.core_s[1])

    def drop(self, reason: str, dropped: np.ndarray, t_s: np.ndarray) -> None:
        """Count the ``dropped`` grid samples (mask) at times ``t_s`` (s) under ``reason``."""
        self.dropped[reason] += int((np.asarray(dropped, bool) & self.owned(t_s)).sum())

    def drop_reports(self, reason: str, dropped: np.ndarray, t_s: np.ndarray) -> None:
        """Count the ``dropped`` input reports (mask) at times ``t_s`` (s) under ``reason``."""
        self.reports_dropped[reason] += int((np.asarray(dropped, bool) & self.owned(t_s)).sum())

    def flag(self, reason: str, flagged: np.ndarray, t_s: np.ndarray) -> None:
        """Count the ``flagged`` rows (boolean mask) at times ``t_s`` (s) under ``reason``."""
        self.flagged[reason] += int((np.asarray(flagged, bool) & self.owned(t_s)).sum())

    def add(self, other: ExtractCounts) -> None:
        """Add another partition's counts (not ``vessels_in``, which does not add up)."""
        self.reports_in += other.reports_in
        self.grid_samples += other.grid_samples
        self.reports_dropped.update(other.reports_dropped)
        self.dropped.update(other.dropped)
        self.flagged.update(other.flagged)
        self.skipped_grid_steps += other.skipped_grid_steps
        self.report_intervals = self.report_intervals + other.report_intervals

    def as_dict(self) -> dict:
        """JSON-ready dict."""
        return {
            "reports_in": self.reports_in,
            "vessels_in": self.vessels_in,
            "reports_dropped": dict(sorted(self.reports_dropped.items())),
            "grid_samples": self.grid_samples,
            "dropped": dict(sorted(self.dropped.items())),
            "flagged": dict(sorted(self.flagged.items())),
            "skipped_grid_steps": self.skipped_grid_steps,
            "median_report_interval_s": median_interval_s(self.report_intervals),
            "following_samples": self.following_samples,
            "events": self.events,
        }


def _runs(codes: np.ndarray, t: np.ndarray, step: float) -> np.ndarray:
    """Run id per row: a new run where the vessel changes or time does not advance by ``step``."""
    new = np.ones(len(codes), dtype=bool)
    if len(codes) > 1:
        new[1:] = (codes[1:] != codes[:-1]) | (np.abs(np.diff(t) - step) > 1e-6)
    return np.cumsum(new) - 1


def resample(
    codes: np.ndarray,
    t_s: np.ndarray,
    values: dict[str, np.ndarray],
    grid_s: float,
    max_gap_s: float,
    max_obstacle_gap_s: float = 0.0,
) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray], np.ndarray, np.ndarray]:
    """Linearly interpolate reports onto a common time grid, never across absent gaps.

    Each vessel's reports are first split into segments at *absent* report gaps (longer
    than ``max_obstacle_gap_s`` and ``max_gap_s``, see :mod:`ais_follow.events.gaps`); only
    the grid steps inside a segment are made, so memory follows the reported time, not the
    span (one report dated 1970 among 2024's costs nothing). Grid samples strictly inside a
    *bridged* gap (longer than ``max_gap_s``, at most ``max_obstacle_gap_s``) are made too
    and flagged.

    Parameters
    ----------
    codes
        Vessel code per report, sorted (with ``t_s`` within each vessel, strictly increasing).
    t_s
        Report times, s (any epoch).
    values
        Arrays to interpolate linearly (e.g. x, y, speed); NaN propagates.
    grid_s
        Grid step, s; grid times are multiples of it.
    max_gap_s
        Largest report gap across which a vessel is measured, s.
    max_obstacle_gap_s
        Largest report gap across which it is still placed (flagged), s; ``0``: none.

    Returns
    -------
    grid_codes, grid_t : numpy.ndarray
        Vessel code and time (s) of each grid sample.
    grid_values : dict
        Interpolated arrays.
    absent_gaps : numpy.ndarray
        ``(n, 2)`` start and end time (s) of each absent report gap: the grid steps strictly
        inside are left out (count them with :func:`grid_steps_inside`).
    in_report_gap : numpy.ndarray
        Per grid sample, True strictly inside a bridged gap (not measured).
    """
    if len(codes) == 0:
        empty = {k: v[:0] for k, v in values.items()}
        return codes, t_s, empty, np.zeros((0, 2)), np.zeros(0, dtype=bool)
    same = codes[1:] == codes[:-1]
    gap_class = classify_gaps(np.diff(t_s), max_gap_s, max_obstacle_gap_s)
    absent = same & (gap_class == ABSENT)
    absent_gaps = np.column_stack([t_s[:-1][absent], t_s[1:][absent]])
    starts = np.flatnonzero(np.r_[True, ~same | absent])
    ends = np.r_[starts[1:], len(codes)] - 1
    first = np.ceil(t_s[starts] / grid_s - 1e-9) * grid_s
    last = np.floor(t_s[ends] / grid_s + 1e-9) * grid_s
    counts = np.maximum(((last - first) / grid_s).round().astype(np.int64) + 1, 0)
    check_size(
        "the grid (reports x max_obstacle_gap_s / grid_s)",
        int(counts.sum()),
        grid_bytes(int(counts.sum())),
    )
    segment_of = np.repeat(np.arange(len(starts)), counts)
    step_in = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    grid_t = first[segment_of] + step_in * grid_s
    # index of the last report at or before each grid time, within its segment: one search
    # over a key of (segment, time since the segment's start), increasing through the arrays
    lo, hi = starts[segment_of], ends[segment_of]
    report_segment = np.cumsum(np.r_[True, ~same | absent]) - 1
    origin = t_s[starts]
    stride = float((t_s[ends] - origin).max()) + 2 * grid_s + 1.0
    report_key = report_segment * stride + (t_s - origin[report_segment])
    grid_key = segment_of * stride + (grid_t - origin[segment_of])
    prev = np.searchsorted(report_key, grid_key + 1e-6, side="right") - 1
    prev = np.clip(prev, lo, hi)
    nxt = np.minimum(prev + 1, hi)
    t0, t1 = t_s[prev], t_s[nxt]
    exact = np.abs(grid_t - t0) < 1e-6
    gap = t1 - t0
    weight = np.where(exact | (gap <= 0), 0.0, (grid_t - t0) / np.where(gap > 0, gap, 1.0))
    out = {k: v[prev] + weight * (v[nxt] - v[prev]) for k, v in values.items()}
    in_report_gap = ~exact & is_long(gap, max_gap_s)
    return codes[starts][segment_of], grid_t, out, absent_gaps, in_report_gap


def grid_steps_inside(
    long_gaps: np.ndarray, grid_s: float, window_s: tuple[float, float] | None = None
) -> int:
    """How many grid steps lie strictly inside long report gaps (and inside a window).

    Parameters
    ----------
    long_gaps
        ``(n, 2)`` gap start and end times, s (from :func:`resample`).
    grid_s
        Grid step, s.
    window_s
        ``[start, end)`` in s to count in; ``None``: everywhere.

    Returns
    -------
    int
        The number of grid multiples ``k * grid_s`` with ``start < t < end`` of some gap.
    """
    if len(long_gaps) == 0:
        return 0
    first = np.floor((long_gaps[:, 0] + 1e-6) / grid_s) + 1  # k * grid_s > start
    last = np.ceil((long_gaps[:, 1] - 1e-6) / grid_s) - 1  # k * grid_s < end
    if window_s is not None:  # and start_w <= k * grid_s < end_w
        first = np.maximum(first, np.ceil(window_s[0] / grid_s - 1e-9))
        last = np.minimum(last, np.ceil(window_s[1] / grid_s - 1e-9) - 1)
    return int(np.maximum(last - first + 1, 0).sum())


def window_bounds(
    codes: np.ndarray, t_s: np.ndarray, grid_s: float, window_s: float
) -> tuple[np.ndarray, np.ndarray]:
    """First and last index of a centred window of ``window_s`` around each grid sample.

    Windows never reach across a vessel change or a hole in the grid.
    """
    n = len(codes)
    run = _runs(codes, t_s, grid_s)
    starts = np.flatnonzero(np.r_[True, run[1:] != run[:-1]]) if n else np.zeros(0, int)
    run_start = starts[run]
    run_end = np.r_[starts[1:], n][run] - 1
    half = max(round(window_s / grid_s / 2), 1)
    index = np.arange(n)
    return np.maximum(index - half, run_start), np.minimum(index + half, run_end)


def centred_mean(values: np.ndarray, first: np.ndarray, last: np.ndarray) -> np.ndarray:
    """Mean of ``values[first:last + 1]`` for each row (NaN-aware).

    Each window is summed on its own, first to last, so a sample's mean does not depend on
    what lies outside its window (a running cumulative sum would carry rounding from the
    start of the array, and partitions of a run would differ in the last bits).
    """
    values = np.asarray(values, float)
    n = len(values)
    total = np.zeros(n)
    count = np.zeros(n, dtype=np.int64)
    if n == 0:
        return total
    valid = ~np.isnan(values)
    for step in range(int((last - first).max()) + 1):
        index = first + step
        inside = index <= last
        index = np.minimum(index, n - 1)
        use = inside & valid[index]
        total += np.where(use, values[index], 0.0)
        count += use
    return np.where(count > 0, total / np.maximum(count, 1), np.nan)


def travel_state(
    codes: np.ndarray,
    t_s: np.ndarray,
    progress_m: np.ndarray,
    sog_along_ms: np.ndarray,
    offset_m: np.ndarray,
    grid_s: float,
    window_s: float,
    min_axis_speed_ms: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Direction of travel, speed along the axis and lateral offset, over a centred window.

    Parameters
    ----------
    codes, t_s
        Vessel code and time (s) per grid sample, sorted by vessel and time.
    progress_m
        Downstream chainage, m (grows downstream).
    sog_along_ms
        Speed over ground projected on the downstream axis direction, m/s (NaN where SOG or
        COG is not available).
    offset_m
        Lateral offset of the antenna, m.
    grid_s
        Grid step, s.
    window_s
        Width of the centred window, s.
    min_axis_speed_ms
        Trend speed below which the direction is 0 (none), m/s.

    Returns
    -------
    direction : numpy.ndarray
        +1 downstream, -1 upstream, 0 none (int8), from the chainage trend over the window.
    speed_ms : numpy.ndarray
        Signed speed over ground along the axis, m/s, positive downstream: the window mean of
        the projected SOG where available, else the chainage trend.
    offset_m : numpy.ndarray
        Window mean of the lateral offset, m (GPS noise of single reports averaged out, so
        that marginal lateral overlaps do not flicker).
    """
    if len(codes) == 0:
        return np.zeros(0, np.int8), np.zeros(0), np.zeros(0)
    bwd, fwd = window_bounds(codes, t_s, grid_s, window_s)
    dt = t_s[fwd] - t_s[bwd]
    trend = np.where(dt > 0, (progress_m[fwd] - progress_m[bwd]) / np.where(dt > 0, dt, 1), np.nan)
    direction = np.where(trend > min_axis_speed_ms, 1, np.where(trend < -min_axis_speed_ms, -1, 0))
    sog = centred_mean(sog_along_ms, bwd, fwd)
    speed = np.where(np.isnan(sog), trend, sog)
    return direction.astype(np.int8), speed, centred_mean(offset_m, bwd, fwd)


def hull_extents(
    direction: np.ndarray,
    progress_m: np.ndarray,
    offset_m: np.ndarray,
    to_bow_m: np.ndarray,
    to_stern_m: np.ndarray,
    to_port_m: np.ndarray,
    to_starboard_m: np.ndarray,
    length_m: np.ndarray,
    beam_m: np.ndarray,
) -> dict[str, np.ndarray]:
    """Bow, stern and side positions of each hull.

    Parameters
    ----------
    direction
        +1 downstream, -1 upstream.
    progress_m
        Downstream chainage of the antenna, m.
    offset_m
        Lateral offset of the antenna, m, positive to starboard looking downstream.
    to_bow_m, to_stern_m, to_port_m, to_starboard_m
        AIS dimensions A, B, C, D, m (NaN if not available).
    length_m, beam_m
        Length and beam, m (used, centred on the antenna, where A/B or C/D are missing).

    Returns
    -------
    dict
        ``bow_m`` and ``stern_m`` (downstream chainage, m), ``hull_length_m`` (bow to
        stern, m, from the dimensions as given, not from the two chainages' difference),
        ``left_m`` and ``right_m`` (lateral extent in offset coordinates, m,
        ``left_m < right_m``), and masks
        ``antenna_assumed`` (A/B missing, length used), ``beam_assumed`` (C/D missing,
        beam used), ``no_length`` and ``no_beam`` (nothing to place the hull with).
    """
    d = direction.astype(float)
    have_ab = ~np.isnan(to_bow_m) & ~np.isnan(to_stern_m)
    bow_ahead = np.where(have_ab, to_bow_m, length_m / 2)
    stern_behind = np.where(have_ab, to_stern_m, length_m / 2)
    have_cd = ~np.isnan(to_port_m) & ~np.isnan(to_starboard_m)
    # heading downstream (d = +1) the starboard side is at positive offset; upstream, negative
    starboard = np.where(have_cd, to_starboard_m, beam_m / 2)
    port = np.where(have_cd, to_port_m, beam_m / 2)
    left = np.where(d > 0, offset_m - port, offset_m - starboard)
    right = np.where(d > 0, offset_m + starboard, offset_m + port)
    return {
        "bow_m": progress_m + d * bow_ahead,
        "stern_m": progress_m - d * stern_behind,
        "hull_length_m": bow_ahead + stern_behind,
        "left_m": left,
        "right_m": right,
        "antenna_assumed": ~have_ab & ~np.isnan(length_m),
        "beam_assumed": ~have_cd & ~np.isnan(beam_m),
        "no_length": np.isnan(bow_ahead) | np.isnan(stern_behind),
        "no_beam": np.isnan(left) | np.isnan(right),
    }


def find_leaders(
    time_key: np.ndarray,
    direction: np.ndarray,
    progress_m: np.ndarray,
    left_m: np.ndarray,
    right_m: np.ndarray,
    lookahead: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Nearest vessel ahead, in the same direction, whose hull overlaps laterally.

    Parameters
    ----------
    time_key
        Integer time step of each sample (samples of one step are compared).
    direction
        +1 / -1 per sample (0 samples are never leaders or followers).
    progress_m
        Antenna chainage, m (downstream positive); "ahead" is further in the sample's own
        direction.
    left_m, right_m
        Lateral hull extent, m.
    lookahead
        How many vessels ahead in progress order are checked.

    Returns
    -------
    leader : numpy.ndarray
        Index of the leader sample, or -1.
    overlap_m : numpy.ndarray
        Lateral overlap with the leader, m (NaN without leader).

    Notes
    -----
    Samples are sorted once by (time, direction, progress in the direction of travel); each
    sample then looks at the next ``lookahead`` samples of its group, so the cost is
    O(n log n + n * lookahead). A vessel ahead without lateral overlap (e.g. being overtaken
    side by side) is passed over.
    """
    n = len(time_key)
    leader = np.full(n, -1, dtype=np.int64)
    overlap = np.full(n, np.nan)
    if n == 0:
        return leader, overlap
    own_progress = direction * progress_m
    order = np.lexsort((own_progress, direction, time_key))
    tk, dr = time_key[order], direction[order]
    lo, hi = left_m[order], right_m[order]
    found = np.zeros(n, dtype=bool)
    for step in range(1, lookahead + 1):
        j = np.arange(n) + step
        valid = j < n
        j = np.minimum(j, n - 1)
        same = valid & (tk[j] == tk) & (dr[j] == dr) & (dr != 0)
        lap = np.minimum(hi, hi[j]) - np.maximum(lo, lo[j])
        hit = same & ~found & (lap > 0)
        leader[order[hit]] = order[j[hit]]
        overlap[order[hit]] = lap[hit]
        found |= hit
    return leader, overlap


def label_events(
    follower: np.ndarray, leader: np.ndarray, t_s: np.ndarray, bridge_s: float
) -> np.ndarray:
    """Event id per following sample: a pair's following episodes, bridging short dropouts.

    The rule (hysteresis on the study's per-sample criteria): in each follower's following
    samples in time order, an event goes on while the leader stays the same and the next
    sample comes at most ``bridge_s`` later. A sample with another leader always ends the
    event, so a bridge never spans a time the follower followed someone else.

    Parameters
    ----------
    follower, leader
        Integer vessel codes of each following sample (one sample per follower and time).
    t_s
        Times, s.
    bridge_s
        Longest dropout bridged, s (the grid step: none).

    Returns
    -------
    numpy.ndarray
        Event ids 0..n_events-1, numbered in (follower, leader, start time) order.
    """
    if len(t_s) == 0:
        return np.zeros(0, dtype=np.int64)
    order = np.lexsort((t_s, follower))
    f, lead, t = follower[order], leader[order], t_s[order]
    new = np.r_[True, (f[1:] != f[:-1]) | (lead[1:] != lead[:-1]) | (np.diff(t) > bridge_s + 1e-6)]
    run = np.cumsum(new) - 1
    first = np.flatnonzero(new)
    rank = np.empty(len(first), dtype=np.int64)
    rank[np.lexsort((t[first], lead[first], f[first]))] = np.arange(len(first))
    ids = np.empty(len(t_s), dtype=np.int64)
    ids[order] = rank[run]
    return ids


def _grid_tracks(
    tracks: pd.DataFrame, axis: RiverAxis, config: ExtractConfig, counts: ExtractCounts
) -> tuple[pd.DataFrame, np.ndarray]:
    """Resample tracks to the grid and reference them to the axis."""
    all_t_s = tracks["time"].dt.as_unit("ns").array.asi8 / 1e9
    counts.reports_in += int(counts.owned(all_t_s).sum())
    has_time = tracks["time"].notna().to_numpy()
    counts.drop_reports("report_without_time", ~has_time, all_t_s)
    has_position = tracks[["lat", "lon"]].notna().all(axis=1).to_numpy() & has_time
    counts.drop_reports("report_without_position", has_time & ~has_position, all_t_s)
    frame = tracks.loc[has_position]
    codes, names = pd.factorize(frame["vessel_id"], sort=True)
    t_s = all_t_s[has_position]
    order = np.lexsort((t_s, codes))
    codes, t_s = codes[order], t_s[order]
    frame = frame.iloc[order]
    repeated = np.zeros(len(codes), dtype=bool)  # (no reports: none)
    repeated[1:] = (codes[1:] == codes[:-1]) & (np.diff(t_s) <= 0)
    counts.drop_reports("report_at_same_time", repeated, t_s)
    keep = ~repeated
    x, y = axis.to_xy(frame["lat"].to_numpy(), frame["lon"].to_numpy())
    reported = axis.locate_xy(x, y)  # river coordinates of the reports themselves
    cog = np.radians(frame["cog_deg"].to_numpy())
    sog = frame["sog_ms"].to_numpy()
    values = {
        "x": x,
        "y": y,
        "chainage_m": reported.chainage_m,
        "offset_m": reported.offset_m,
        "on_axis": reported.on_axis.astype(float),
        "ve": sog * np.sin(cog),
        "vn": sog * np.cos(cog),
    }
    for name in HULL_FIELDS:
        values[name] = frame[name].to_numpy(float)
    values["ship_type"] = frame["ship_type"].to_numpy(float)
    values = {k: v[keep] for k, v in values.items()}
    codes, t_s = codes[keep], t_s[keep]
    later = np.flatnonzero(codes[1:] == codes[:-1]) + 1
    owned = counts.owned(t_s[later])
    counts.report_intervals += interval_histogram((t_s[later] - t_s[later - 1])[owned])
    g_codes, g_t, g, absent_gaps, in_report_gap = resample(
        codes, t_s, values, config.grid_s, config.max_interp_gap_s, config.max_obstacle_gap_s
    )
    counts.skipped_grid_steps += grid_steps_inside(absent_gaps, config.grid_s, counts.core_s)
    counts.grid_samples += int(counts.owned(g_t).sum())
    km = axis.chainage_to_km(g["chainage_m"])
    grid = pd.DataFrame(
        {
            "code": g_codes,
            "t_s": g_t,
            "km": km,
            "offset_m": g["offset_m"],
            "progress_m": g["chainage_m"] * axis.downstream_sign,
            "bearing_deg": axis.bearing_at(km) if len(km) else km,
            "on_axis": g["on_axis"] > 1 - 1e-9,  # both reports around the sample on the axis
            "in_report_gap": in_report_gap,
            "x_m": g["x"],
            "y_m": g["y"],
            **{k: g[k] for k in g if k not in ("x", "y", "chainage_m", "offset_m", "on_axis")},
        }
    )
    return grid, np.asarray(names)


def _keep(grid: pd.DataFrame, mask: np.ndarray, reason: str, counts: ExtractCounts) -> pd.DataFrame:
    counts.drop(reason, ~mask, grid["t_s"].to_numpy())
    return grid.loc[mask].reset_index(drop=True)


def extract_events(
    tracks: pd.DataFrame,
    axis: RiverAxis,
    profile: RiverProfile,
    config: ExtractConfig | None = None,
) -> tuple[pd.DataFrame, pd.DataFrame, ExtractCounts]:
    """Detect following samples and events in canonical tracks.

    Parameters
    ----------
    tracks
        Canonical tracks (see ``docs/schema.md``).
    axis
        The river axis.
    profile
        The river profile (stream for the speed through water).
    config
        Extraction settings.

    Returns
    -------
    samples : pandas.DataFrame
        One row per following sample, :data:`SAMPLE_COLUMNS`.
    summary : pandas.DataFrame
        One row per event.
    counts : ExtractCounts
        Kept and dropped counts by reason.
    """
    config = config or ExtractConfig()
    samples, counts = detect_following(tracks, axis, profile, config)
    return finish_events(samples, counts, config)


def detect_following(
    tracks: pd.DataFrame,
    axis: RiverAxis,
    profile: RiverProfile,
    config: ExtractConfig,
    core_s: tuple[float, float] | None = None,
) -> tuple[pd.DataFrame, ExtractCounts]:
    """Following samples (without event ids) and counts, for all of ``tracks`` or a window.

    Parameters
    ----------
    tracks, axis, profile, config
        As for :func:`extract_events`.
    core_s
        ``(start, end)`` in s since the epoch: return and count only samples (and reports)
        in ``[start, end)``. The tracks should then reach :func:`partition_margin_s` beyond
        both ends, so that every sample of the window is the same as in one run over all.

    Returns
    -------
    samples : pandas.DataFrame
        Following samples with ``t_s``, ids and the :data:`SAMPLE_COLUMNS` values except
        ``event_id``.
    counts : ExtractCounts
        Counts of the window (``following_samples`` and ``events`` are left to
        :func:`finish_events`).
    """
    counts = ExtractCounts(vessels_in=int(tracks["vessel_id"].nunique()), core_s=core_s)
    grid, names = _grid_tracks(tracks, axis, config, counts)
    grid = _keep(grid, grid["on_axis"].to_numpy(), "beyond_axis_ends", counts)
    grid = _keep(
        grid, np.abs(grid["offset_m"].to_numpy()) <= config.max_offset_m, "far_from_axis", counts
    )
    bearing = np.radians(grid["bearing_deg"].to_numpy())
    along = grid["ve"].to_numpy() * np.sin(bearing) + grid["vn"].to_numpy() * np.cos(bearing)
    in_gap = grid["in_report_gap"].to_numpy()
    direction, speed, offset = travel_state(
        grid["code"].to_numpy() * 2 + in_gap,  # windows never mix measured and bridged steps
        grid["t_s"].to_numpy(),
        grid["progress_m"].to_numpy(),
        along,
        grid["offset_m"].to_numpy(),
        config.grid_s,
        config.direction_window_s,
        config.min_axis_speed_ms,
    )
    grid["direction"], grid["speed_ms"], grid["offset_m"] = direction, speed, offset
    grid = _keep(grid, direction != 0, "no_direction_of_travel", counts)
    grid = _with_hulls(grid, config)
    follower = _followers(grid, counts)
    samples = _following(grid, follower, profile, config, counts)
    samples = _window(samples, config, counts)
    return _named(_with_lonlat(samples, axis), names), counts


def _with_hulls(grid: pd.DataFrame, config: ExtractConfig) -> pd.DataFrame:
    """Hull extents of every grid sample; assumed hulls (flagged) where dimensions are missing."""
    columns = ("offset_m", "to_bow_m", "to_stern_m", "to_port_m", "to_starboard_m")
    direction, progress = grid["direction"].to_numpy(), grid["progress_m"].to_numpy()
    sides = [grid[c].to_numpy() for c in columns]
    length, beam = grid["length_m"].to_numpy(), grid["beam_m"].to_numpy()
    hull = hull_extents(direction, progress, *sides, length, beam)
    no_length, no_beam = hull["no_length"], hull["no_beam"]
    if (no_length | no_beam).any():
        ship_type = grid["ship_type"].to_numpy()
        typical_length, typical_beam = assumed_hull(
            ship_type, config.assumed_length_m, config.assumed_beam_m
        )
        length = np.where(np.isnan(length), typical_length, length)
        beam = np.where(np.isnan(beam), typical_beam, beam)
        hull = hull_extents(direction, progress, *sides, length, beam)
    out = grid.assign(**{k: v for k, v in hull.items() if k not in ("no_length", "no_beam")})
    return out.assign(no_length=no_length, no_beam=no_beam, hull_assumed=no_length | no_beam)


def _followers(grid: pd.DataFrame, counts: ExtractCounts) -> np.ndarray:
    """Which grid samples can be followers: measured, with a known hull. Counts the others.

    The rest stay in the grid as obstacles of the leader search.
    """
    t_s = grid["t_s"].to_numpy()
    no_length, no_beam = grid["no_length"].to_numpy(), grid["no_beam"].to_numpy()
    in_gap = grid["in_report_gap"].to_numpy()
    counts.drop("no_length", no_length, t_s)
    counts.drop("no_beam", no_beam & ~no_length, t_s)
    counts.drop("follower_in_report_gap", in_gap & ~no_length & ~no_beam, t_s)
    follower = ~(no_length | no_beam | in_gap)
    counts.flag("antenna_assumed_centre", grid["antenna_assumed"].to_numpy() & follower, t_s)
    counts.flag("beam_assumed_centre", grid["beam_assumed"].to_numpy() & follower, t_s)
    return follower


def _with_lonlat(samples: pd.DataFrame, axis: RiverAxis) -> pd.DataFrame:
    """Follower and leader positions (grid, axis CRS) as WGS84 latitude and longitude."""
    out = samples.copy()
    for who in ("follower", "leader"):
        lon, lat = axis.to_lonlat(out[f"{who}_x_m"].to_numpy(), out[f"{who}_y_m"].to_numpy())
        out[f"{who}_lat"], out[f"{who}_lon"] = lat, lon
    return out.drop(columns=[f"{w}_{c}_m" for w in ("follower", "leader") for c in ("x", "y")])


def partition_margin_s(config: ExtractConfig) -> float:
    """How far (s) a time partition's tracks must reach beyond its window.

    A grid sample depends on reports up to ``max_interp_gap_s`` away, and its travel state
    on grid samples up to half of ``direction_window_s`` away; two grid steps are added.
    """
    return config.max_interp_gap_s + config.direction_window_s + 2 * config.grid_s


def finish_events(
    samples: pd.DataFrame, counts: ExtractCounts, config: ExtractConfig
) -> tuple[pd.DataFrame, pd.DataFrame, ExtractCounts]:
    """Number the events of following samples (from one run or many partitions) and summarise.

    Parameters
    ----------
    samples
        Output of :func:`detect_following` (concatenated over partitions).
    counts
        Their counts; ``following_samples`` and ``events`` are set here.
    config
        Extraction settings (the grid step).

    Returns
    -------
    samples, summary, counts
        As :func:`extract_events`.
    """
    n = len(samples)
    ids = np.concatenate([samples["follower_id"].to_numpy(), samples["leader_id"].to_numpy()])
    codes, _ = pd.factorize(ids, sort=True)  # the order of pd.factorize over all vessels
    t_s = samples["t_s"].to_numpy()
    events = label_events(codes[:n], codes[n:], t_s, config.event_bridge_s)
    out = samples.assign(event_id=events)
    counts.following_samples = n
    counts.events = int(events.max() + 1) if n else 0
    out = out.sort_values(["event_id", "time"]).reset_index(drop=True)
    out = out[list(SAMPLE_COLUMNS)]
    return out, summarise(out), counts


def _following(
    grid: pd.DataFrame,
    follower: np.ndarray,
    profile: RiverProfile,
    config: ExtractConfig,
    counts: ExtractCounts,
) -> pd.DataFrame:
    """Leaders, gaps and the following criteria of the ``follower`` grid samples.

    Every grid sample is a possible leader; a following sample whose leader is in a report
    gap or has an assumed hull is counted under its own reason (``leader_in_report_gap``,
    ``leader_hull_assumed``) and not kept.
    """
    d = grid["direction"].to_numpy()
    time_key = np.round(grid["t_s"].to_numpy() / config.grid_s).astype(np.int64)
    leader, overlap = find_leaders(
        time_key,
        d,
        grid["progress_m"].to_numpy(),
        grid["left_m"].to_numpy(),
        grid["right_m"].to_numpy(),
        config.lookahead,
    )
    has = follower & (leader >= 0)
    counts.drop("no_leader_with_lateral_overlap", follower & ~has, grid["t_s"].to_numpy())
    f = grid.loc[has].reset_index(drop=True)
    lead = grid.iloc[leader[has]].reset_index(drop=True)
    df = f["direction"].to_numpy()
    gap = df * (lead["stern_m"].to_numpy() - f["bow_m"].to_numpy())
    v_f, v_l = df * f["speed_ms"].to_numpy(), df * lead["speed_ms"].to_numpy()
    river = profile.sample(f["km"].to_numpy(), f["offset_m"].to_numpy())
    through_water = df * (f["speed_ms"].to_numpy() - river.stream_ms)
    moving = through_water > config.min_speed_through_water_ms
    speed_tw = np.where(moving, through_water, 1.0)
    time_gap = np.where(moving, gap / speed_tw, np.nan)
    time_gap_cap = np.where(moving, config.max_gap_m / speed_tw, np.nan)
    table = pd.DataFrame(
        {
            "code_f": f["code"].to_numpy(),
            "code_l": lead["code"].to_numpy(),
            "t_s": f["t_s"].to_numpy(),
            "direction": df,
            "km": f["km"].to_numpy(),
            "offset_m": f["offset_m"].to_numpy(),
            "follower_x_m": f["x_m"].to_numpy(),
            "follower_y_m": f["y_m"].to_numpy(),
            "leader_x_m": lead["x_m"].to_numpy(),
            "leader_y_m": lead["y_m"].to_numpy(),
            "gap_m": gap,
            "time_gap_s": time_gap,
            "time_gap_cap_s": time_gap_cap,
            "speed_diff_ms": v_f - v_l,
            "follower_speed_ms": v_f,
            "leader_speed_ms": v_l,
            "follower_speed_through_water_ms": through_water,
            "stream_ms": river.stream_ms,
            "lateral_overlap_m": overlap[has],
            "follower_length_m": f["hull_length_m"].to_numpy(),
            "leader_length_m": lead["hull_length_m"].to_numpy(),
            "antenna_assumed": f["antenna_assumed"].to_numpy() | lead["antenna_assumed"].to_numpy(),
            "beam_assumed": f["beam_assumed"].to_numpy() | lead["beam_assumed"].to_numpy(),
        }
    )
    rules = [
        ("hulls_overlap_longitudinally", gap > 0),
        ("gap_above_max", gap <= config.max_gap_m),
        ("speed_difference_above_max", np.abs(v_f - v_l) < config.max_speed_diff_ms),
    ]
    uncertain = [
        ("leader_in_report_gap", lead["in_report_gap"].to_numpy()),
        ("leader_hull_assumed", lead["hull_assumed"].to_numpy()),
    ]
    if config.uncertain_leaders == "drop":
        rules += [(reason, ~flag) for reason, flag in uncertain]
    keep = np.ones(len(table), dtype=bool)
    t_s = table["t_s"].to_numpy()
    for reason, ok in rules:
        counts.drop(reason, keep & ~ok, t_s)
        keep &= ok
    for reason, flag in uncertain:  # all False when dropped
        table[reason] = flag & keep
        counts.flag(reason, flag & keep, t_s)
    counts.flag("time_gap_not_computed_slow_through_water", keep & ~moving, t_s)
    return table.loc[keep].reset_index(drop=True)


def _window(samples: pd.DataFrame, config: ExtractConfig, counts: ExtractCounts) -> pd.DataFrame:
    keep = np.ones(len(samples), dtype=bool)
    km, t = samples["km"].to_numpy(), samples["t_s"].to_numpy()
    if config.from_km is not None:
        keep &= km >= config.from_km
    if config.to_km is not None:
        keep &= km <= config.to_km
    counts.drop("outside_km_range", ~keep, t)
    in_time = np.ones(len(samples), dtype=bool)
    if config.start is not None:
        in_time &= t >= config.start.timestamp()
    if config.end is not None:
        in_time &= t < config.end.timestamp()
    counts.drop("outside_time_window", keep & ~in_time, t)
    return samples.loc[keep & in_time & counts.owned(t)].reset_index(drop=True)


def _named(samples: pd.DataFrame, names: np.ndarray) -> pd.DataFrame:
    out = samples.copy()
    out["time"] = pd.to_datetime(np.round(out["t_s"].to_numpy() * 1e9).astype(np.int64), utc=True)
    out["follower_id"] = names[out["code_f"].to_numpy()] if len(out) else pd.Series([], dtype=str)
    out["leader_id"] = names[out["code_l"].to_numpy()] if len(out) else pd.Series([], dtype=str)
    out["direction"] = out["direction"].map(DIRECTION_NAMES)
    return out.drop(columns=["code_f", "code_l"])


def summarise(samples: pd.DataFrame) -> pd.DataFrame:
    """One row per event: pair, direction, time span, kilometres, gap and time-gap statistics.

    Parameters
    ----------
    samples
        Following samples (:data:`SAMPLE_COLUMNS`).

    Returns
    -------
    pandas.DataFrame
        Event summary; durations in s, gaps in m, time gaps in s.
    """
    grouped = samples.groupby("event_id", sort=True)
    summary = grouped.agg(
        follower_id=("follower_id", "first"),
        leader_id=("leader_id", "first"),
        direction=("direction", "first"),
        start=("time", "min"),
        end=("time", "max"),
        n_samples=("time", "size"),
        km_start=("km", "first"),
        km_end=("km", "last"),
        mean_gap_m=("gap_m", "mean"),
        min_gap_m=("gap_m", "min"),
        mean_time_gap_s=("time_gap_s", "mean"),
        median_time_gap_s=("time_gap_s", "median"),
        min_time_gap_s=("time_gap_s", "min"),
        mean_speed_through_water_ms=("follower_speed_through_water_ms", "mean"),
        follower_length_m=("follower_length_m", "first"),
    ).reset_index()
    summary.insert(6, "duration_s", (summary["end"] - summary["start"]).dt.total_seconds())
    return summary
