"""The test bed's own leader logic, independent of the detector it tests.

The traffic model and the truth table find each vessel's leader here, on exact simulated
states, never with :func:`ais_follow.events.core.find_leaders`: a bug shared by the
simulator and the detector would otherwise pass every round-trip test. The method is also
different on purpose: a plain pairwise comparison of the vessels of one time step (every
vessel ahead, no look-ahead limit, no sort), where the detector sorts by progress and looks a
fixed number of places ahead.
"""

from __future__ import annotations

import numpy as np

PAIRWISE_CELLS = 4_000_000
"""Largest number of vessel pairs compared in one block of time steps."""


def leaders_at_once(
    direction: np.ndarray,
    centre_m: np.ndarray,
    length_m: np.ndarray,
    left_m: np.ndarray,
    right_m: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Leader and bow-to-stern gap of each vessel at one instant.

    The leader is the vessel ahead (in the vessel's own direction of travel) in the same
    direction, whose hull overlaps laterally, with the nearest hull centre.

    Parameters
    ----------
    direction
        +1 downstream, -1 upstream.
    centre_m
        Downstream progress of the hull centre, m.
    length_m
        Hull length, m.
    left_m, right_m
        Lateral extent of the hull, m.

    Returns
    -------
    leader : numpy.ndarray
        Index of the leader, or -1.
    gap_m : numpy.ndarray
        Bow-to-stern gap to it, m (``inf`` without a leader).
    """
    # one time step: every row is present, so the pairs are one matrix (the same arithmetic
    # as _pairwise's, without its padding and block axis)
    d = np.asarray(direction, dtype=float)
    if len(d) == 0:
        return np.full(0, -1, dtype=np.int64), np.full(0, np.inf)
    ahead = d[:, None] * (centre_m[None, :] - centre_m[:, None])  # [i, j]: j's centre ahead of i's
    overlap = np.minimum(right_m[:, None], right_m[None, :]) - np.maximum(
        left_m[:, None], left_m[None, :]
    )
    candidate = (d[:, None] == d[None, :]) & (d != 0)[:, None] & (ahead > 0) & (overlap > 0)
    distance = np.where(candidate, ahead, np.inf)
    nearest = np.argmin(distance, axis=1)
    vessel = np.arange(len(d))
    found = candidate[vessel, nearest]
    gap = np.where(found, distance[vessel, nearest] - (length_m + length_m[nearest]) / 2, np.inf)
    return np.where(found, nearest, -1), gap


def leaders_by_time(
    time_key: np.ndarray,
    direction: np.ndarray,
    centre_m: np.ndarray,
    length_m: np.ndarray,
    left_m: np.ndarray,
    right_m: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`leaders_at_once` for every time step of a table (rows grouped by ``time_key``).

    Time steps are padded to the busiest one and compared pairwise in blocks of at most
    :data:`PAIRWISE_CELLS` pairs.
    """
    n = len(time_key)
    leader = np.full(n, -1, dtype=np.int64)
    gap = np.full(n, np.inf)
    if n == 0:
        return leader, gap
    order = np.argsort(time_key, kind="stable")
    keys, starts, counts = np.unique(time_key[order], return_index=True, return_counts=True)
    width = int(counts.max())
    slot = np.arange(n) - np.repeat(starts, counts)
    step_of = np.repeat(np.arange(len(keys)), counts)
    table = np.full((len(keys), width), -1, dtype=np.int64)
    table[step_of, slot] = order
    block = max(PAIRWISE_CELLS // (width * width), 1)
    for first in range(0, len(keys), block):
        rows = table[first : first + block]
        found, found_gap = _pairwise(rows, direction, centre_m, length_m, left_m, right_m)
        present = rows >= 0
        leader[rows[present]] = found[present]
        gap[rows[present]] = found_gap[present]
    return leader, gap


def _pairwise(
    rows: np.ndarray,
    direction: np.ndarray,
    centre_m: np.ndarray,
    length_m: np.ndarray,
    left_m: np.ndarray,
    right_m: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Leaders of a block of time steps: ``rows`` (steps, width) of vessel rows, -1 padding."""
    present = rows >= 0
    index = np.maximum(rows, 0)
    d = np.where(present, direction[index], 0).astype(float)
    c, length = centre_m[index], length_m[index]
    lo, hi = left_m[index], right_m[index]
    ahead = d[:, :, None] * (c[:, None, :] - c[:, :, None])  # [i, j]: j's centre ahead of i's
    overlap = np.minimum(hi[:, :, None], hi[:, None, :]) - np.maximum(
        lo[:, :, None], lo[:, None, :]
    )
    candidate = (
        present[:, :, None]
        & present[:, None, :]
        & (d[:, :, None] == d[:, None, :])
        & (d[:, :, None] != 0)
        & (ahead > 0)
        & (overlap > 0)
    )
    distance = np.where(candidate, ahead, np.inf)
    nearest = np.argmin(distance, axis=2)
    step, vessel = np.indices(nearest.shape, sparse=True)
    found = candidate[step, vessel, nearest]
    centre_gap = distance[step, vessel, nearest]
    lead = rows[step, nearest]
    lead_length = length[step, nearest]
    gap = np.where(found, centre_gap - (length + lead_length) / 2, np.inf)
    return np.where(found, lead, -1), gap
