"""The river profile: depth, width, cross-section and stream along (and across) the river.

A profile table (CSV or Parquet) has one row per river kilometre, or per kilometre and lateral
offset when the river varies across the channel:

============  ======  ==========================================================
column        unit    meaning
============  ======  ==========================================================
``km``        km      river kilometre (required)
``offset_m``  m       lateral offset, positive to starboard looking downstream (optional)
``depth_m``   m       water depth
``width_m``   m       width of the (rectangular) river profile
``area_m2``   m^2     wetted cross-section (default ``width_m * depth_m``)
``stream_ms`` m/s     stream speed, positive downstream (required)
============  ======  ==========================================================

With ``offset_m`` the rows must form a full grid (the same offsets at every kilometre); values
are interpolated bilinearly. Outside the table, values are held at the edge.

A table does not say which way its kilometres run: :func:`load_profile` takes it
(``km_increases_downstream``, True as on the Rhine; False on the Danube), and the river
models that travel along a profile (validation's) read it from the profile.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pandas as pd

from ais_follow.errors import InputError

PROFILE_FIELDS = ("depth_m", "width_m", "area_m2", "stream_ms")
REQUIRED = ("km", "stream_ms")


@dataclass(frozen=True)
class RiverState:
    """River quantities at a set of positions (arrays of one length).

    Parameters
    ----------
    depth_m
        Water depth, m.
    width_m
        Profile width, m.
    area_m2
        Cross-section, m^2.
    stream_ms
        Stream speed, m/s, positive downstream.
    """

    depth_m: np.ndarray
    width_m: np.ndarray
    area_m2: np.ndarray
    stream_ms: np.ndarray


@dataclass(frozen=True)
class RiverProfile:
    """A river profile table, ready to interpolate.

    Parameters
    ----------
    km
        Kilometre grid, strictly increasing.
    offset_m
        Offset grid, strictly increasing, or ``None`` for a profile uniform across the river.
    values
        Field name -> array of shape ``(len(km),)`` or ``(len(km), len(offset_m))``.
    source
        Where the profile came from.
    km_increases_downstream
        Whether the kilometres grow downstream (the Rhine) or fall (the Danube).
    """

    km: np.ndarray
    offset_m: np.ndarray | None
    values: dict[str, np.ndarray]
    source: str = ""
    km_increases_downstream: bool = True

    @property
    def km_per_downstream_km(self) -> float:
        """+1 where the kilometres grow downstream, -1 where they fall."""
        return 1.0 if self.km_increases_downstream else -1.0

    @property
    def upstream_end_km(self) -> float:
        """The table's upstream end, km: where a travel downstream along it starts."""
        return float(self.km[0] if self.km_increases_downstream else self.km[-1])

    def sample(self, km: np.ndarray, offset_m: np.ndarray | float = 0.0) -> RiverState:
        """Interpolate the profile at kilometres and lateral offsets.

        Parameters
        ----------
        km
            River kilometres.
        offset_m
            Lateral offsets, m (ignored by a profile without offsets).

        Returns
        -------
        RiverState
            Depth (m), width (m), cross-section (m^2) and stream (m/s) at each position.
        """
        km = np.clip(np.asarray(km, float), self.km[0], self.km[-1])
        out: dict[str, np.ndarray] = {}
        if self.offset_m is None:
            for name in PROFILE_FIELDS:
                out[name] = np.interp(km, self.km, self.values[name])
        else:
            offset = np.broadcast_to(np.asarray(offset_m, float), km.shape)
            offset = np.clip(offset, self.offset_m[0], self.offset_m[-1])
            i, i1, t = _cell(self.km, km)
            j, j1, u = _cell(self.offset_m, offset)
            for name in PROFILE_FIELDS:
                v = self.values[name]
                out[name] = (1 - t) * ((1 - u) * v[i, j] + u * v[i, j1]) + t * (
                    (1 - u) * v[i1, j] + u * v[i1, j1]
                )
        return RiverState(**out)


def _cell(grid: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The grid cell of each ``x`` (inside the grid): its two ends and the share across it.

    Bilinear interpolation from these is what ``scipy``'s ``RegularGridInterpolator`` does
    (method ``linear``), without building one per field and call.
    """
    if len(grid) == 1:
        zero = np.zeros(np.shape(x), int)
        return zero, zero, np.zeros(np.shape(x))
    i = np.clip(np.searchsorted(grid, x, side="right") - 1, 0, len(grid) - 2)
    return i, i + 1, (x - grid[i]) / (grid[i + 1] - grid[i])


def load_profile(path: str | Path, km_increases_downstream: bool = True) -> RiverProfile:
    """Load a river profile from CSV or Parquet (see the module docstring for columns).

    Parameters
    ----------
    path
        The table.
    km_increases_downstream
        Whether its kilometres grow downstream (True, the Rhine) or fall (False, the Danube).

    Returns
    -------
    RiverProfile
        The validated profile.

    Raises
    ------
    InputError
        Missing file, missing columns, missing or non-finite values, duplicate or non-grid
        rows, or negative depth, width or area.
    """
    path = Path(path)
    if not path.exists():
        raise InputError(path, "no such file")
    try:
        table = pd.read_parquet(path) if path.suffix == ".parquet" else pd.read_csv(path)
    except Exception as exc:
        raise InputError(path, f"cannot read the profile table: {exc}") from exc
    profile = profile_from_table(table, str(path))
    return replace(profile, km_increases_downstream=bool(km_increases_downstream))


def profile_from_table(table: pd.DataFrame, source: str = "<table>") -> RiverProfile:
    """Validate a profile table and build a :class:`RiverProfile` (see :func:`load_profile`)."""
    missing = [c for c in REQUIRED if c not in table.columns]
    if missing:
        raise InputError(source, f"missing column(s) {missing}; found {list(table.columns)}")
    if "area_m2" not in table.columns:
        if not {"width_m", "depth_m"} <= set(table.columns):
            raise InputError(source, "need 'area_m2', or both 'width_m' and 'depth_m'")
        table = table.assign(area_m2=table["width_m"] * table["depth_m"])
    for name in ("depth_m", "width_m"):
        if name not in table.columns:
            raise InputError(source, f"missing column {name!r}", field=name)
    columns = ["km", *(["offset_m"] if "offset_m" in table.columns else []), *PROFILE_FIELDS]
    values = table[columns].apply(pd.to_numeric, errors="coerce")
    bad = values.isna().any(axis=1) | ~np.isfinite(values.to_numpy(float)).all(axis=1)
    if bad.any():
        row = int(np.flatnonzero(bad.to_numpy())[0])
        raise InputError(source, "missing or non-numeric value", line=row + 2)
    for name in ("depth_m", "width_m", "area_m2"):
        negative = values[name] <= 0
        if negative.any():
            row = int(np.flatnonzero(negative.to_numpy())[0])
            raise InputError(source, f"{name} must be positive", line=row + 2, field=name)
    if "offset_m" not in values.columns:
        values = values.sort_values("km")
        if values["km"].duplicated().any():
            raise InputError(source, "duplicate km rows", field="km")
        return RiverProfile(
            values["km"].to_numpy(),
            None,
            {n: values[n].to_numpy() for n in PROFILE_FIELDS},
            source,
        )
    return _grid_profile(values, source)


def _grid_profile(values: pd.DataFrame, source: str) -> RiverProfile:
    kms = np.unique(values["km"].to_numpy())
    offsets = np.unique(values["offset_m"].to_numpy())
    if len(values) != len(kms) * len(offsets) or values.duplicated(["km", "offset_m"]).any():
        raise InputError(
            source,
            f"rows with offset_m must form a full grid: {len(kms)} km x {len(offsets)} offsets "
            f"needs {len(kms) * len(offsets)} rows, found {len(values)}",
        )
    if len(kms) < 2 or len(offsets) < 2:
        raise InputError(source, "a profile grid needs at least two km and two offsets")
    ordered = values.sort_values(["km", "offset_m"])
    shape = (len(kms), len(offsets))
    grids = {n: ordered[n].to_numpy().reshape(shape) for n in PROFILE_FIELDS}
    return RiverProfile(kms, offsets, grids, source)
