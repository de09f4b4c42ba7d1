"""Altered values, flagged per row and counted once, on the rows that are written.

Readers and row rules set one bit per kind of alteration in the report frame's ``altered``
column; the track rules count the bits of the rows that survive every rule
(:func:`count_alterations`). So a row dropped by any rule is counted under its drop reason
only, never also as altered, and ``altered`` counts values changed in the output.
"""

from __future__ import annotations

from collections import Counter

import numpy as np

from ais_follow.ingest.schema import STATIC_FIELDS

DIMENSION_FIELDS: tuple[str, ...] = tuple(
    name for name in STATIC_FIELDS if name not in ("ship_type", "eri_ship_type")
)
"""Static fields in m that the dimension rules check."""

ALTERATIONS: tuple[str, ...] = (
    "time_from_previous_line",
    "time_assumed",
    "null_token",
    "sog_not_available",
    "sog_out_of_range",
    "cog_not_available",
    "cog_out_of_range",
    "heading_not_available",
    "heading_out_of_range",
    *(f"{name}_not_available" for name in DIMENSION_FIELDS),
    *(f"{name}_out_of_range" for name in DIMENSION_FIELDS),
    "cut_by_short_payload",
)
"""Every kind of altered value, in bit order (at most 32; new kinds go last, so the bits of
files written before keep their meaning)."""

ALTERED_DTYPE = np.uint32
assert len(ALTERATIONS) <= 32


def bit(name: str) -> np.uint32:
    """The flag of one kind of alteration.

    Parameters
    ----------
    name
        One of :data:`ALTERATIONS`.

    Returns
    -------
    numpy.uint32
        Its bit.
    """
    return ALTERED_DTYPE(1 << ALTERATIONS.index(name))


def count_alterations(flags: np.ndarray) -> Counter[str]:
    """Count each kind of alteration among rows.

    Parameters
    ----------
    flags
        The ``altered`` column of the rows to count.

    Returns
    -------
    collections.Counter
        Altered values by kind (kinds with no value left out).
    """
    flags = np.asarray(flags, dtype=ALTERED_DTYPE)
    counts: Counter[str] = Counter()
    if not flags.any():
        return counts
    for index, name in enumerate(ALTERATIONS):
        count = int(np.count_nonzero(flags & ALTERED_DTYPE(1 << index)))
        if count:
            counts[name] = count
    return counts
