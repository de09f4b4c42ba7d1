"""Cleaning rules for AIS reports, each counted by reason.

Two kinds of rule:

- *row rules* (:func:`clean_rows`) look at one report at a time and run on each chunk as it is
  read: 'not available' sentinels become missing values, non-vessel stations and reports
  without id, time or position are dropped, and so are reports outside the time window or box;
- *track rules* (:func:`clean_tracks`) need all reports of a vessel: exact duplicates are
  dropped, reports are sorted by time (the out-of-order ones counted), static data is joined
  to positions as of time, and isolated implausible jumps are dropped.

Every row that a rule drops is counted under exactly one reason (the first rule that drops it),
so that ``rows_in == rows_out + sum(dropped)``; every value a reader or rule changes is
flagged on its row and counted under ``altered`` only if the row is written
(:mod:`ais_follow.ingest.alterations`).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable

import numpy as np
import pandas as pd

from ais_follow.ingest.alterations import bit, count_alterations
from ais_follow.ingest.config import CleaningConfig
from ais_follow.ingest.schema import (
    FLOAT_FIELDS,
    KNOT_MS,
    RECORD_STATIC,
    STATIC_FIELDS,
    STATION_ATON,
    STATION_BASE,
    STATION_SAR_AIRCRAFT,
)

EARTH_RADIUS_M = 6_371_008.8
SOG_NOT_AVAILABLE_MS = 102.3 * KNOT_MS
MAX_JUMP_PASSES = 10


def times_ns(times: pd.Series) -> np.ndarray:
    """UTC times of a datetime column as int64 ns since the epoch (NaT as int64 min)."""
    return np.asarray(times.dt.as_unit("ns").array.asi8)


SOG_MAX_KN = 102.2
"""Largest speed AIS can report (102.3 kn means 'not available'), kn."""

DIMENSION_LIMITS_M: dict[str, float] = {
    "to_bow_m": 511.0,
    "to_stern_m": 511.0,
    "to_port_m": 63.0,
    "to_starboard_m": 63.0,
    "length_m": 1022.0,
    "beam_m": 126.0,
    "draught_m": 25.5,
}
"""Largest value each dimension field can carry in AIS (ITU-R M.1371), m."""

ZERO_MEANS_NOT_AVAILABLE = ("length_m", "beam_m", "draught_m")
"""Dimensions for which 0 means 'not available' (an antenna distance may be 0)."""


def _dimension_rules() -> list[tuple[str, str, Callable[[np.ndarray], np.ndarray]]]:
    rules: list[tuple[str, str, Callable[[np.ndarray], np.ndarray]]] = []
    for name, limit in DIMENSION_LIMITS_M.items():
        if name in ZERO_MEANS_NOT_AVAILABLE:
            rules.append((name, f"{name}_not_available", lambda v: v == 0))
        rules.append(
            (
                name,
                f"{name}_out_of_range",
                lambda v, limit=limit: (v < 0) | (v > limit) | np.isinf(v),
            )
        )
    return rules


SENTINEL_RULES: tuple[tuple[str, str, Callable[[np.ndarray], np.ndarray]], ...] = (
    ("sog_ms", "sog_not_available", lambda v: np.abs(v - SOG_NOT_AVAILABLE_MS) < 1e-6),
    ("sog_ms", "sog_out_of_range", lambda v: (v < 0) | (v > SOG_MAX_KN * KNOT_MS + 1e-9)),
    ("cog_deg", "cog_not_available", lambda v: v == 360.0),
    ("cog_deg", "cog_out_of_range", lambda v: (v < 0) | (v > 360)),
    ("heading_deg", "heading_not_available", lambda v: v == 511.0),
    ("heading_deg", "heading_out_of_range", lambda v: (v < 0) | (v >= 360)),
    *_dimension_rules(),
)
"""(column, alteration, test) in order: a value a test hits becomes missing (later tests of the
same column see it missing); infinities fail the range tests."""


def apply_sentinels(frame: pd.DataFrame) -> None:
    """Turn 'not available' and impossible values into missing values, in place.

    Parameters
    ----------
    frame
        Report frame (position rows or static records); its ``altered`` flags are set.

    Notes
    -----
    Latitude 91 and longitude 181 (not available) become missing, and the row is then dropped
    for having no position (counted as dropped only). The rest follow
    :data:`SENTINEL_RULES`: SOG 102.3 kn, COG 360 and heading 511 become missing
    (``*_not_available``); negative, non-finite or above 102.2 kn SOG, COG outside [0, 360]
    and heading outside [0, 360) too (``*_out_of_range``). Dimensions: length, beam and
    draught of 0 are not available; a negative or non-finite dimension, or one beyond what AIS
    can carry (:data:`DIMENSION_LIMITS_M`), is out of range. Each column and the flags are
    written back once.
    """
    frame.loc[frame["lat"].to_numpy() == 91.0, "lat"] = np.nan
    frame.loc[frame["lon"].to_numpy() == 181.0, "lon"] = np.nan
    flags = frame["altered"].to_numpy(copy=True)
    changed: dict[str, np.ndarray] = {}
    for column, reason, test in SENTINEL_RULES:
        values = changed.get(column)
        if values is None:
            values = frame[column].to_numpy(dtype=np.float64)  # copied only once it changes
        hit = test(values)
        if hit.any():
            if column not in changed:
                values = changed[column] = values.copy()
            values[hit] = np.nan
            flags[hit] |= bit(reason)
    for column, values in changed.items():
        frame[column] = values
    frame["altered"] = flags


def _row_drop_reasons(frame: pd.DataFrame, config: CleaningConfig) -> list[tuple[str, np.ndarray]]:
    """The row rules in order; a row is counted under the first that matches."""
    station = frame["station"]
    vessel = frame["vessel_id"]
    lat, lon = frame["lat"].to_numpy(), frame["lon"].to_numpy()
    time = frame["time"]
    rules: list[tuple[str, np.ndarray]] = [
        ("base_station", (station == STATION_BASE).to_numpy(dtype=bool)),
        ("aid_to_navigation", (station == STATION_ATON).to_numpy(dtype=bool)),
        ("sar_aircraft", (station == STATION_SAR_AIRCRAFT).to_numpy(dtype=bool)),
        ("no_vessel_id", vessel.fillna("").str.strip().str.len().to_numpy() == 0),
        ("no_time", time.isna().to_numpy()),
        ("position_not_available", np.isnan(lat) | np.isnan(lon)),
        ("position_out_of_range", (np.abs(lat) > 90) | (np.abs(lon) > 180)),
        ("position_zero", (lat == 0) & (lon == 0)),
    ]
    if config.start is not None or config.end is not None:
        outside = np.zeros(len(frame), dtype=bool)
        if config.start is not None:
            outside |= (time < config.start).to_numpy()
        if config.end is not None:
            outside |= (time >= config.end).to_numpy()
        rules.append(("outside_time_window", outside))
    if config.bbox is not None:
        west, south, east, north = config.bbox
        inside = (lon >= west) & (lon <= east) & (lat >= south) & (lat <= north)
        rules.append(("outside_bbox", ~inside))
    return rules


def clean_rows(
    frame: pd.DataFrame, config: CleaningConfig, dropped: Counter[str], altered: Counter[str]
) -> tuple[pd.DataFrame, pd.DataFrame, int]:
    """Apply the row rules to one chunk.

    Parameters
    ----------
    frame
        A report-frame chunk from a reader.
    config
        Cleaning settings.
    dropped
        Dropped position rows by reason, updated.
    altered
        Altered values of static records by reason, updated (static records are no output
        rows, so theirs are counted here, once; a position row's alterations are flagged
        and counted by :func:`clean_tracks` if the row is kept).

    Returns
    -------
    positions : pandas.DataFrame
        Position rows that pass.
    statics : pandas.DataFrame
        Static records (not rows of the output; joined to positions later).
    rows_in : int
        Number of position rows in the chunk.
    """
    is_static = (frame["record"] == RECORD_STATIC).to_numpy()
    statics = frame.loc[is_static].reset_index(drop=True)
    positions = frame.loc[~is_static].reset_index(drop=True)
    rows_in = len(positions)
    apply_sentinels(positions)
    if len(statics):
        apply_sentinels(statics)
        altered.update(count_alterations(statics["altered"].to_numpy()))
        statics = statics.loc[statics["vessel_id"].fillna("").str.strip().str.len() > 0]
        statics = statics.reset_index(drop=True)
    keep = np.ones(rows_in, dtype=bool)
    for reason, mask in _row_drop_reasons(positions, config):
        hit = keep & mask
        count = int(hit.sum())
        if count:
            dropped[reason] += count
            keep &= ~hit
    return positions.loc[keep].reset_index(drop=True), statics, rows_in


def _group_starts(codes: np.ndarray) -> np.ndarray:
    """For sorted group codes, the index of the first row of each row's group."""
    n_rows = len(codes)
    is_start = np.ones(n_rows, dtype=bool)
    is_start[1:] = codes[1:] != codes[:-1]
    start_index = np.where(is_start, np.arange(n_rows), 0)
    return np.maximum.accumulate(start_index) if n_rows else start_index


def fill_within_groups(
    values: np.ndarray, group_start: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Forward-fill NaNs within groups, then back-fill the leading NaNs of each group.

    Parameters
    ----------
    values
        Float array in group order.
    group_start
        Index of the first row of each row's group (from sorted group codes).

    Returns
    -------
    filled : numpy.ndarray
        The filled values.
    backfilled : numpy.ndarray
        Mask of the values that came from a later row (no earlier value in the group).
    """
    n_rows = len(values)
    if n_rows == 0:
        return values.copy(), np.zeros(0, dtype=bool)
    index = np.arange(n_rows)
    valid = ~np.isnan(values)
    last_valid = np.maximum.accumulate(np.where(valid, index, -1))
    ok = last_valid >= group_start
    filled = np.where(ok, values[np.maximum(last_valid, 0)], np.nan)
    # back-fill: next valid index within the group (group end from reversed starts)
    group_end = np.empty(n_rows, dtype=np.int64)
    is_end = np.ones(n_rows, dtype=bool)
    is_end[:-1] = group_start[1:] != group_start[:-1]
    end_index = np.where(is_end, index, n_rows)
    group_end[::-1] = np.minimum.accumulate(end_index[::-1])
    next_valid = np.minimum.accumulate(np.where(valid, index, n_rows)[::-1])[::-1]
    need = np.isnan(filled) & (next_valid <= group_end)
    filled[need] = values[next_valid[need]]
    return filled, need


def haversine_m(
    lat1: np.ndarray, lon1: np.ndarray, lat2: np.ndarray, lon2: np.ndarray
) -> np.ndarray:
    """Great-circle distance in m between WGS84 points given in degrees."""
    phi1, phi2 = np.radians(lat1), np.radians(lat2)
    dphi = phi2 - phi1
    dlmb = np.radians(lon2 - lon1)
    a = np.sin(dphi / 2) ** 2 + np.cos(phi1) * np.cos(phi2) * np.sin(dlmb / 2) ** 2
    return 2 * EARTH_RADIUS_M * np.arcsin(np.sqrt(np.clip(a, 0.0, 1.0)))


def distance_upper_bound_m(
    lat1: np.ndarray, lon1: np.ndarray, lat2: np.ndarray, lon2: np.ndarray
) -> np.ndarray:
    """An upper bound of the great-circle distance, m: ``R (|d lat| + |d lon|)`` in radians.

    The way along the meridian and then along the parallel is at least as long as the
    great circle, and the parallel's length ``R cos(lat) |d lon|`` is at most
    ``R |d lon|`` (the longitude difference taken the short way round).
    """
    dlon = np.abs(np.asarray(lon2, float) - lon1) % 360.0
    dlon = np.minimum(dlon, 360.0 - dlon)
    return EARTH_RADIUS_M * np.radians(np.abs(np.asarray(lat2, float) - lat1) + dlon)


BOUND_MARGIN = 1e-9
"""Relative margin on :func:`distance_upper_bound_m` against rounding in the haversine."""


def faster_than(
    lat: np.ndarray, lon: np.ndarray, dt_s: np.ndarray, max_speed_ms: float
) -> np.ndarray:
    """Whether each step between consecutive points implies a speed above ``max_speed_ms``.

    Exactly the haversine test, computed only where the cheap upper bound of the distance
    (:func:`distance_upper_bound_m`) does not already rule a jump out: nearly every step of
    a real track.
    """
    bound = distance_upper_bound_m(lat[:-1], lon[:-1], lat[1:], lon[1:])
    maybe = np.flatnonzero(bound * (1.0 + BOUND_MARGIN) > max_speed_ms * dt_s)
    faster = np.zeros(len(dt_s), dtype=bool)
    if len(maybe):
        dist = haversine_m(lat[maybe], lon[maybe], lat[maybe + 1], lon[maybe + 1])
        faster[maybe] = dist / dt_s[maybe] > max_speed_ms
    return faster


def implausible_jumps(
    codes: np.ndarray, time_ns: np.ndarray, lat: np.ndarray, lon: np.ndarray, max_speed_ms: float
) -> np.ndarray:
    """Mask of reports that make an isolated implausible jump in their vessel's track.

    Parameters
    ----------
    codes
        Vessel group codes, sorted (reports of a vessel contiguous and in time order).
    time_ns
        Report times, int64 ns.
    lat, lon
        Positions in degrees.
    max_speed_ms
        Largest plausible implied speed in m/s.

    Returns
    -------
    numpy.ndarray
        Boolean mask of reports to drop.

    Notes
    -----
    A report is dropped when the implied speed from its predecessor *and* to its successor
    both exceed ``max_speed_ms`` (a spike), when it is the last report and the jump into it
    is implausible, or when it is the first report, the jump out of it is implausible and its
    successor continues plausibly. Reports at the same second count as 1 s apart (AIS time
    resolution). Passes repeat on the remaining reports until none is dropped, so spikes a few
    reports apart are all found; a sustained displacement (a block of consistent reports after
    one jump) is kept, because which side is wrong cannot be told from speed alone.
    """
    n_rows = len(codes)
    drop = np.zeros(n_rows, dtype=bool)
    for _ in range(MAX_JUMP_PASSES):
        alive = np.flatnonzero(~drop)
        if len(alive) < 2:
            break
        c, t = codes[alive], time_ns[alive]
        dt_s = np.maximum(np.diff(t) / 1e9, 1.0)
        same = c[1:] == c[:-1]
        jump = faster_than(lat[alive], lon[alive], dt_s, max_speed_ms) & same
        if not jump.any():
            break
        jump_in = np.r_[False, jump]
        jump_out = np.r_[jump, False]
        has_prev = np.r_[False, same]
        has_next = np.r_[same, False]
        next_ok = np.r_[has_next[1:] & ~jump_out[1:], False]
        new = (jump_in & jump_out) | (jump_in & ~has_next) | (~has_prev & jump_out & next_ok)
        if not new.any():
            break
        drop[alive[new]] = True
    return drop


def exact_duplicates(frame: pd.DataFrame, columns: list[str]) -> np.ndarray:
    """Mask of rows equal in ``columns`` to an earlier row (missing equals missing).

    Rows are hashed (one 64-bit hash per row) to find candidates, which are then compared
    value by value with the first row of the same hash, so a hash collision never drops a row.

    Parameters
    ----------
    frame
        The rows.
    columns
        Columns that must all be equal.

    Returns
    -------
    numpy.ndarray
        Boolean mask, ``True`` for the second and later of equal rows.
    """
    if len(frame) < 2:
        return np.zeros(len(frame), dtype=bool)
    values = frame[columns]
    hashes = pd.util.hash_pandas_object(values, index=False).to_numpy()
    codes, _ = pd.factorize(hashes)
    first_of_code = np.full(codes.max() + 1, len(frame), dtype=np.int64)
    np.minimum.at(first_of_code, codes, np.arange(len(frame)))
    first = first_of_code[codes]
    candidate = np.flatnonzero(first != np.arange(len(frame)))
    if len(candidate) == 0:
        return np.zeros(len(frame), dtype=bool)
    here = values.iloc[candidate].reset_index(drop=True)
    there = values.iloc[first[candidate]].reset_index(drop=True)
    same = ((here == there) | (here.isna() & there.isna())).all(axis=1).to_numpy(dtype=bool)
    mask = np.zeros(len(frame), dtype=bool)
    mask[candidate[same]] = True
    return mask


def _sorted_duplicates(
    positions: pd.DataFrame,
    position_row: np.ndarray,
    codes: np.ndarray,
    time_ns: np.ndarray,
    is_static: np.ndarray,
) -> np.ndarray:
    """Exact duplicate position rows in sorted order (only same vessel and time are compared).

    ``position_row`` gives, for each sorted row, its row in ``positions`` (meaningless where
    ``is_static``).
    """
    sorted_positions = np.flatnonzero(~is_static)
    duplicate = np.zeros(len(codes), dtype=bool)
    if len(sorted_positions) < 2:
        return duplicate
    c, t = codes[sorted_positions], time_ns[sorted_positions]
    same_key = (c[1:] == c[:-1]) & (t[1:] == t[:-1])
    in_run = np.r_[same_key, False] | np.r_[False, same_key]
    candidates = sorted_positions[in_run]
    if len(candidates):
        subset = positions.iloc[position_row[candidates]]
        duplicate[candidates[exact_duplicates(subset, ["vessel_id", "time", *FLOAT_FIELDS])]] = True
    return duplicate


def out_of_order(codes: np.ndarray, seq_rank: np.ndarray) -> np.ndarray:
    """Mask of reports that arrived after a later report of the same vessel.

    Parameters
    ----------
    codes
        Vessel codes in (vessel, time, input order) sorted order.
    seq_rank
        Input position of each row (non-negative, distinct), in the same sorted order.

    Returns
    -------
    numpy.ndarray
        Rows that some later-timed report of the same vessel preceded in the input.
    """
    if len(codes) == 0:
        return np.zeros(0, dtype=bool)
    span = int(seq_rank.max()) + 1
    key = codes.astype(np.int64) * span + seq_rank
    suffix_min = np.minimum.accumulate(key[::-1])[::-1]
    later_min = np.r_[suffix_min[1:], np.iinfo(np.int64).max]
    return later_min < key


def track_order(codes: np.ndarray, time_ns: np.ndarray, is_static: np.ndarray) -> np.ndarray:
    """Row order by vessel, then time, static records first, then input order.

    The same order as ``np.lexsort((arange, ~is_static, time_ns, codes))``, in three stable
    sorts from the last key to the first: input that arrives in time order makes the time
    sort nearly linear, and vessel codes of 16 bits or fewer sort by radix.

    Parameters
    ----------
    codes
        Vessel codes (non-negative integers).
    time_ns
        Report times, ns since the epoch (int64; NaT as its integer sorts first).
    is_static
        Whether each row is a static record.
    """
    order = np.argsort(~is_static, kind="stable")
    order = order[np.argsort(time_ns[order], kind="stable")]
    narrow = codes.astype(np.uint16) if len(codes) and codes.max() < 1 << 16 else codes
    return order[np.argsort(narrow[order], kind="stable")]


def clean_tracks(
    positions: pd.DataFrame,
    statics: pd.DataFrame,
    config: CleaningConfig,
    dropped: Counter[str],
    altered: Counter[str],
) -> pd.DataFrame:
    """Apply the track rules to all reports of a set of vessels.

    Parameters
    ----------
    positions
        Position rows that passed the row rules (all rows of every vessel they contain).
    statics
        Static records of the same vessels.
    config
        Cleaning settings.
    dropped, altered
        Counters by reason, updated.

    Returns
    -------
    pandas.DataFrame
        Rows sorted by vessel and time (ties in input order), with static fields joined.
    """
    n_static = len(statics)
    vessel = pd.concat([statics["vessel_id"], positions["vessel_id"]], ignore_index=True)
    codes = pd.factorize(vessel, sort=True)[0]
    time_ns = np.concatenate([times_ns(statics["time"]), times_ns(positions["time"])])
    is_static = np.r_[np.ones(n_static, bool), np.zeros(len(positions), bool)]
    # Readers yield rows in file order and files come in order, so the index of the
    # concatenation is the input order. Sort by vessel, time, static records first, input order.
    order = track_order(codes, time_ns, is_static)
    codes, is_static, time_ns = codes[order], is_static[order], time_ns[order]
    duplicate = _sorted_duplicates(positions, order - n_static, codes, time_ns, is_static)
    if duplicate.any():
        dropped["duplicate"] += int(duplicate.sum())
        order, codes, is_static = order[~duplicate], codes[~duplicate], is_static[~duplicate]
    position_rows = order[~is_static] - n_static  # rows of ``positions``, in output order
    out = positions.take(position_rows).reset_index(drop=True)
    group_start = _group_starts(codes)
    backfilled = np.zeros(len(codes), dtype=bool)
    for name in STATIC_FIELDS:
        values = np.concatenate(
            [statics[name].to_numpy(np.float64), positions[name].to_numpy(np.float64)]
        )[order]
        missing = np.isnan(values)
        if missing.all() or not missing.any():
            continue
        filled, from_later = fill_within_groups(values, group_start)
        out[name] = filled[~is_static]
        backfilled |= from_later
    backfilled = backfilled[~is_static]
    codes = codes[~is_static]
    reordered = out_of_order(codes, position_rows)
    keep = np.ones(len(out), dtype=bool)
    if config.check_jumps and len(out):
        keep = ~implausible_jumps(
            codes,
            times_ns(out["time"]),
            out["lat"].to_numpy(),
            out["lon"].to_numpy(),
            config.max_speed_ms,
        )
        if not keep.all():
            dropped["implausible_jump"] += int((~keep).sum())
    # alterations of the rows written, each counted once
    altered.update(count_alterations(out["altered"].to_numpy()[keep]))
    for reason, mask in (("static_from_later_report", backfilled), ("reordered", reordered)):
        count = int((mask & keep).sum())
        if count:
            altered[reason] += count
    return out.loc[keep].reset_index(drop=True) if not keep.all() else out
