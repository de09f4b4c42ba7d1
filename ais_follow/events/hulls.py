"""Hulls assumed for vessels that send no dimensions, so they stay in the leader search.

A vessel without length or beam cannot be measured as a follower (where is its bow?), but
it is still there: removing it from the leader search would pair the vessel behind it with
the one beyond (the hidden-leader error). It is kept as an obstacle with a hull assumed
from its AIS ship type where that says something about size, else the fleet default of
:class:`~ais_follow.events.config.ExtractConfig` (``assumed_length_m``,
``assumed_beam_m``), centred on the antenna, and flagged ``hull_assumed``.
"""

from __future__ import annotations

import numpy as np

SHIP_TYPE_HULLS_M: dict[tuple[int, int], tuple[float, float]] = {
    (30, 30): (20.0, 5.0),  # fishing
    (31, 32): (30.0, 9.0),  # towing
    (36, 37): (12.0, 4.0),  # sailing, pleasure craft
    (50, 59): (25.0, 7.0),  # pilot, search and rescue, tug, port tender, law enforcement
}
"""Assumed (length, beam), m, by inclusive range of AIS ship and cargo type codes.

Types not listed (cargo, tanker, passenger, unknown) take the fleet default: on inland
waterways they are mostly 80 to 135 m long.
"""


def assumed_hull(
    ship_type: np.ndarray, default_length_m: float, default_beam_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """Assumed length and beam, m, per sample from its AIS ship type.

    Parameters
    ----------
    ship_type
        AIS ship and cargo type code (NaN where unknown).
    default_length_m, default_beam_m
        Hull of types without an entry in :data:`SHIP_TYPE_HULLS_M`, m.

    Returns
    -------
    length_m, beam_m : numpy.ndarray
        Assumed hull dimensions, m.
    """
    ship_type = np.asarray(ship_type, float)
    length = np.full(len(ship_type), default_length_m)
    beam = np.full(len(ship_type), default_beam_m)
    for (low, high), (type_length, type_beam) in SHIP_TYPE_HULLS_M.items():
        hit = (ship_type >= low) & (ship_type <= high)
        length[hit], beam[hit] = type_length, type_beam
    return length, beam
