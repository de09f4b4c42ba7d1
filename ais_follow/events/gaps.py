"""The one definition of a long report gap.

It is shared by gridding, the leader search and the memory bound of the grid.

Between two consecutive reports of a vessel, the interval ``dt`` (s) is

- **measured** when ``dt <= max_interp_gap_s``: the grid samples in it are interpolated and
  the vessel is a follower and a leader there like anywhere;
- **bridged** when ``max_interp_gap_s < dt <= max_obstacle_gap_s``: a *long report gap*. The
  grid samples strictly inside are interpolated as well, but only as an obstacle: the vessel
  is not a follower there, and a sample that would follow it is counted as
  ``leader_in_report_gap`` instead of being paired with the vessel beyond;
- **absent** when ``dt > max_obstacle_gap_s``: a long report gap across which the vessel is
  not placed at all; the grid steps inside are counted as skipped.

The same classes decide the segments :func:`ais_follow.events.core.resample` grids, which
grid samples are flagged ``in_report_gap``, and how many grid samples a run can make
(:func:`grid_bytes`, checked against the memory budget before any grid is built).
"""

from __future__ import annotations

import numpy as np

MEASURED = 0
"""Interval class: at most ``max_interp_gap_s``."""
BRIDGED = 1
"""Interval class: a long report gap, bridged for the leader search."""
ABSENT = 2
"""Interval class: a long report gap beyond ``max_obstacle_gap_s``; the vessel is absent."""

GRID_SAMPLE_BYTES = 1200
"""Bytes a grid sample costs through extraction (about 40 float columns and their copies)."""

_TOLERANCE_S = 1e-9


def classify_gaps(
    dt_s: np.ndarray, max_interp_gap_s: float, max_obstacle_gap_s: float
) -> np.ndarray:
    """Class of each report interval: :data:`MEASURED`, :data:`BRIDGED` or :data:`ABSENT`.

    Parameters
    ----------
    dt_s
        Intervals between consecutive reports of one vessel, s.
    max_interp_gap_s
        Longest measured interval, s.
    max_obstacle_gap_s
        Longest bridged interval, s (at most ``max_interp_gap_s``: nothing is bridged).

    Returns
    -------
    numpy.ndarray
        ``int8`` class per interval.
    """
    dt_s = np.asarray(dt_s, float)
    long = dt_s > max_interp_gap_s + _TOLERANCE_S
    absent = long & (dt_s > max(max_obstacle_gap_s, max_interp_gap_s) + _TOLERANCE_S)
    return np.where(absent, ABSENT, np.where(long, BRIDGED, MEASURED)).astype(np.int8)


def is_long(dt_s: np.ndarray, max_interp_gap_s: float) -> np.ndarray:
    """Mask of long report gaps (bridged or absent): intervals over ``max_interp_gap_s`` (s)."""
    return np.asarray(dt_s, float) > max_interp_gap_s + _TOLERANCE_S


def grid_bytes(n_grid_samples: int) -> float:
    """Memory (bytes) that extracting ``n_grid_samples`` grid samples plans for."""
    return float(n_grid_samples) * GRID_SAMPLE_BYTES


def median_interval_s(histogram: np.ndarray) -> float | None:
    """Median report interval, s, from a histogram of whole seconds (``None`` if empty).

    Parameters
    ----------
    histogram
        Count of intervals per whole second ``0, 1, ..., len - 1`` (the last bin holds all
        longer ones); additive over partitions, so every engine gives the same median.
    """
    total = int(histogram.sum())
    if total == 0:
        return None
    return float(np.searchsorted(np.cumsum(histogram), (total + 1) / 2))


INTERVAL_HISTOGRAM_S = 7200
"""Report intervals are counted per whole second up to this, s; longer ones in one bin."""


def interval_histogram(dt_s: np.ndarray) -> np.ndarray:
    """Counts of report intervals (s) per whole second, the last bin for 2 h and longer."""
    seconds = np.clip(np.floor(np.asarray(dt_s, float)), 0, INTERVAL_HISTOGRAM_S).astype(np.int64)
    return np.bincount(seconds, minlength=INTERVAL_HISTOGRAM_S + 1)


def sparse_settings(median_interval_s: float) -> dict[str, float]:
    """Gap settings for tracks reported every ``median_interval_s`` (s), 1 to 15 minutes.

    Measured on the bundled synthetic day thinned to one report per 5, 10 and 15 minutes
    (``docs/extract.md``, "Sparse input"): the longest measured gap 2.5 intervals (whole
    minutes, at least the default), obstacles bridged over twice that (at least 900 s), and
    events bridging dropouts of twice the measured gap (at least 300 s).

    Returns
    -------
    dict
        ``max_interp_gap_s``, ``max_obstacle_gap_s`` and ``event_bridge_s``, s.
    """
    measured = max(60.0, float(np.ceil(2.5 * median_interval_s / 60.0)) * 60.0)
    return {
        "max_interp_gap_s": measured,
        "max_obstacle_gap_s": max(900.0, 2 * measured),
        "event_bridge_s": max(300.0, 2 * measured),
    }
