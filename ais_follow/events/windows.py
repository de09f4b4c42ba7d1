"""Time windows of an extraction: the same samples and counts in pieces of bounded memory.

A grid sample depends on reports at most :func:`~ais_follow.events.core.partition_margin_s`
away, and on each vessel's reports around a long report gap, however long; so a window
``[start, end)`` is extracted exactly from its reports in ``[start - margin, end + margin)``
plus, per vessel, the nearest positioned report on either side of that range (its
*anchors*). Every count is taken in the window that owns it (``ExtractCounts.core_s``),
so the windows' samples and counts add up to those of one run over everything (tested).
Both engines use this: the pandas engine window by window in one process (the grid of
one window in memory at a time), the Dask engine one window per task.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pandas as pd

from ais_follow.errors import ConfigError
from ais_follow.events.config import WINDOW_HOURS, ExtractConfig
from ais_follow.events.core import ExtractCounts, detect_following, partition_margin_s
from ais_follow.river.axis import RiverAxis
from ais_follow.river.profile import RiverProfile


def data_windows(keys: np.ndarray, partition_ns: int) -> list[tuple[int, int]]:
    """Windows ``[start, end)`` (ns) covering the data, each run of empty ones merged into one.

    Parameters
    ----------
    keys
        ``t_ns // partition_ns`` of the reports (any order, repeats allowed).
    partition_ns
        Window length, ns.

    Returns
    -------
    list
        One window per occupied ``partition_ns`` slot, and one window for each stretch
        without reports between them: a report dated 1970 among 2024's makes three windows,
        not 80,000 (an empty stretch only carries the long gaps that span it, whose grid is
        bounded by ``max_obstacle_gap_s``).
    """
    occupied = np.unique(np.asarray(keys, np.int64))
    windows: list[tuple[int, int]] = []
    for here, following in itertools.pairwise(occupied):
        windows.append((int(here) * partition_ns, (int(here) + 1) * partition_ns))
        if following > here + 1:
            windows.append(((int(here) + 1) * partition_ns, int(following) * partition_ns))
    if len(occupied):
        last = int(occupied[-1])
        windows.append((last * partition_ns, (last + 1) * partition_ns))
    return windows


def by_vessel(
    frame: pd.DataFrame, t_ns: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Positioned rows sorted by vessel and time: row indices, vessel segments, times (ns)."""
    positioned = np.flatnonzero(frame[["lat", "lon"]].notna().all(axis=1).to_numpy())
    codes, _ = pd.factorize(frame["vessel_id"].to_numpy()[positioned])
    order = np.lexsort((t_ns[positioned], codes))
    rows, codes = positioned[order], codes[order]
    starts = np.flatnonzero(np.r_[True, codes[1:] != codes[:-1]]) if len(rows) else rows[:0]
    ends = np.r_[starts[1:], len(rows)]
    return rows, starts, ends, t_ns[rows]


def anchor_rows(
    rows: np.ndarray,
    starts: np.ndarray,
    ends: np.ndarray,
    times: np.ndarray,
    low: int,
    high: int,
) -> np.ndarray:
    """Anchor rows: per vessel, the last report before ``low`` and the first at or after ``high``.

    ``low`` and ``high`` are in ns; a vessel without reports on a side has no anchor there.
    """
    if len(rows) == 0:
        return rows
    below = np.add.reduceat((times < low).astype(np.int64), starts)
    not_above = np.add.reduceat((times < high).astype(np.int64), starts)
    last_below = (starts + below - 1)[below > 0]
    first_above = (starts + not_above)[starts + not_above < ends]
    return rows[np.concatenate([last_below, first_above])]


def window_rows(
    t_ns: np.ndarray,
    index: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    window_ns: tuple[int, int],
    margin_ns: int,
) -> np.ndarray:
    """Row numbers a window needs: its reports with margins, then the anchors.

    Parameters
    ----------
    t_ns
        Report times, ns since the epoch.
    index
        :func:`by_vessel` of the same frame.
    window_ns
        The window ``[start, end)``, ns.
    margin_ns
        :func:`~ais_follow.events.core.partition_margin_s`, ns.
    """
    low, high = window_ns[0] - margin_ns, window_ns[1] + margin_ns
    inside = np.flatnonzero((t_ns >= low) & (t_ns < high))
    return np.concatenate([inside, anchor_rows(*index, low, high)])


def detect_in_windows(
    tracks: pd.DataFrame,
    axis: RiverAxis,
    profile: RiverProfile,
    config: ExtractConfig,
    window_hours: float = WINDOW_HOURS,
) -> tuple[pd.DataFrame, ExtractCounts]:
    """:func:`~ais_follow.events.core.detect_following` window by window, in one process.

    The same samples and counts as one run over all of ``tracks`` (add event ids with
    :func:`~ais_follow.events.core.finish_events`), with only one window's grid in memory
    at a time.

    Parameters
    ----------
    tracks, axis, profile, config
        As for :func:`~ais_follow.events.core.extract_events`.
    window_hours
        Length of the windows, h; tracks spanning less are done in one piece.
    """
    if not window_hours > 0:
        raise ConfigError(f"window_hours (--partition-hours) must be positive, got {window_hours}")
    timed = tracks["time"].notna().to_numpy()
    if not timed.all():  # counted here: a report without time lies in no window
        counts = ExtractCounts()
        counts.reports_in = counts.reports_dropped["report_without_time"] = int((~timed).sum())
        samples, rest = detect_in_windows(tracks.loc[timed], axis, profile, config, window_hours)
        rest.add(counts)
        rest.vessels_in = int(tracks["vessel_id"].nunique())
        return samples, rest
    t_ns = tracks["time"].dt.as_unit("ns").array.asi8
    window_ns = int(window_hours * 3.6e12)
    if len(t_ns) == 0 or t_ns.max() - t_ns.min() < window_ns:
        return detect_following(tracks, axis, profile, config)
    margin_ns = int(math.ceil(partition_margin_s(config)) * 1e9)
    index = by_vessel(tracks, t_ns)
    counts = ExtractCounts(vessels_in=int(tracks["vessel_id"].nunique()))
    frames = []
    for window in data_windows(t_ns // window_ns, window_ns):
        rows = window_rows(t_ns, index, window, margin_ns)
        if len(rows) == 0:
            continue
        core_s = (window[0] / 1e9, window[1] / 1e9)
        samples, window_counts = detect_following(
            tracks.iloc[rows], axis, profile, config, core_s=core_s
        )
        counts.add(window_counts)
        frames.append(samples)
    return pd.concat(frames, ignore_index=True), counts
