"""The river axis: linear referencing of positions to river kilometre and lateral offset.

An axis is one line in a metric CRS, with river kilometres given either at its start (and
growing with distance along it) or at kilometre points projected onto it (piecewise-linear
between them, so official kilometres are honoured even where the drawn line is shorter or
longer than the river). Every position is referenced to:

- ``chainage_m``: distance along the line, m;
- ``km``: river kilometre;
- ``offset_m``: signed distance from the axis, m, **positive to starboard when looking
  downstream**;
- ``bearing_deg``: the local downstream direction of the axis, degrees clockwise from grid
  north of the metric CRS.

All of it is vectorised with shapely 2 and numpy.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyproj
import shapely
from scipy.spatial import cKDTree

from ais_follow.errors import InputError

DEFAULT_MAX_OFFSET_M = 600.0


def utm_crs_for(lon_deg: float, lat_deg: float) -> pyproj.CRS:
    """The WGS84 UTM zone CRS that contains a point."""
    zone = int(np.floor((lon_deg + 180.0) / 6.0)) % 60 + 1
    return pyproj.CRS.from_epsg((32600 if lat_deg >= 0 else 32700) + zone)


@dataclass(frozen=True)
class AxisPositions:
    """Positions referenced to the axis (arrays of one length).

    Parameters
    ----------
    chainage_m
        Distance along the axis line, m.
    km
        River kilometre.
    offset_m
        Signed lateral offset, m, positive to starboard looking downstream.
    bearing_deg
        Downstream direction of the axis at the position, degrees from grid north.
    on_axis
        False where the position projects onto an end of the axis (beyond the section).
    """

    chainage_m: np.ndarray
    km: np.ndarray
    offset_m: np.ndarray
    bearing_deg: np.ndarray
    on_axis: np.ndarray


@dataclass(frozen=True)
class RiverAxis:
    """A river axis in a metric CRS with its kilometre calibration.

    Parameters
    ----------
    line
        The axis as a shapely LineString in ``crs`` coordinates (m).
    crs
        The metric CRS of ``line``.
    calibration_chainage_m
        Chainage of the calibration points along ``line``, m, increasing.
    calibration_km
        River kilometre at those points, strictly monotone.
    km_increases_downstream
        True where river kilometres grow downstream (the Rhine); False where they shrink
        (e.g. the Danube).
    source
        Where the axis came from (for reports).
    """

    line: shapely.LineString
    crs: pyproj.CRS
    calibration_chainage_m: np.ndarray
    calibration_km: np.ndarray
    km_increases_downstream: bool = True
    source: str = ""

    def __post_init__(self) -> None:
        c, k = self.calibration_chainage_m, self.calibration_km
        if len(c) < 2 or np.any(np.diff(c) <= 0):
            raise ValueError("calibration chainages must be at least two, strictly increasing")
        steps = np.diff(k)
        if not (np.all(steps > 0) or np.all(steps < 0)):
            raise ValueError("calibration kilometres must be strictly monotone along the line")

    @property
    def vertices(self) -> np.ndarray:
        """Axis vertices, (n, 2) in m."""
        return shapely.get_coordinates(self.line)

    @property
    def downstream_sign(self) -> float:
        """+1 where downstream is the direction of growing chainage, else -1."""
        km_grows_with_chainage = self.calibration_km[-1] > self.calibration_km[0]
        return 1.0 if km_grows_with_chainage == self.km_increases_downstream else -1.0

    @property
    def km_range(self) -> tuple[float, float]:
        """Smallest and largest kilometre of the axis."""
        return float(self.calibration_km.min()), float(self.calibration_km.max())

    def chainage_to_km(self, chainage_m: np.ndarray) -> np.ndarray:
        """River kilometre at chainages (linear beyond the calibrated ends)."""
        c, k = self.calibration_chainage_m, self.calibration_km
        km = np.interp(chainage_m, c, k)
        slope_lo = (k[1] - k[0]) / (c[1] - c[0])
        slope_hi = (k[-1] - k[-2]) / (c[-1] - c[-2])
        km = np.where(chainage_m < c[0], k[0] + (chainage_m - c[0]) * slope_lo, km)
        return np.where(chainage_m > c[-1], k[-1] + (chainage_m - c[-1]) * slope_hi, km)

    def km_to_chainage(self, km: np.ndarray) -> np.ndarray:
        """Chainage at river kilometres (inverse of :meth:`chainage_to_km`)."""
        c, k = self.calibration_chainage_m, self.calibration_km
        if k[-1] < k[0]:
            c, k = c[::-1], k[::-1]
        return np.interp(km, k, c)

    def to_xy(self, lat: np.ndarray, lon: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Project WGS84 degrees to the axis CRS (m)."""
        transformer = pyproj.Transformer.from_crs(4326, self.crs, always_xy=True)
        return transformer.transform(np.asarray(lon, float), np.asarray(lat, float))

    def to_lonlat(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Project axis CRS coordinates (m) back to WGS84 lon, lat (deg)."""
        transformer = pyproj.Transformer.from_crs(self.crs, 4326, always_xy=True)
        return transformer.transform(np.asarray(x, float), np.asarray(y, float))

    def _segments(self, chainage_m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Foot point and unit tangent (direction of growing chainage) at chainages."""
        vertices = self.vertices
        seg = np.diff(vertices, axis=0)
        seg_len = np.hypot(seg[:, 0], seg[:, 1])
        vertex_chainage = np.r_[0.0, np.cumsum(seg_len)]
        index = np.clip(
            np.searchsorted(vertex_chainage, chainage_m, side="right") - 1, 0, len(seg) - 1
        )
        tangent = seg[index] / seg_len[index, None]
        along = (chainage_m - vertex_chainage[index])[:, None]
        foot = vertices[index] + tangent * along
        return foot, tangent, index

    def project(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Chainage (m) of the nearest point of the axis to each point (x, y in m).

        The result of ``shapely.line_locate_point``, found faster: a KD-tree of points every
        :data:`SEARCH_SPACING_M` along the axis names a few candidate segments per point
        (those of its nearest axis points and their neighbours), and the point is projected
        onto each candidate in numpy; the nearest projection wins.
        """
        x, y = np.asarray(x, float), np.asarray(y, float)
        index = _SearchIndex.of(self.line)
        _, nearest = index.tree.query(np.column_stack([x, y]), k=index.k, workers=-1)
        candidates = index.segment_of[nearest]  # (n, k)
        candidates = np.concatenate([candidates - 1, candidates, candidates + 1], axis=1)
        candidates = np.clip(candidates, 0, len(index.lengths) - 1)
        start = index.start[candidates]  # (n, c, 2)
        seg = index.vector[candidates]
        rel = np.stack([x, y], axis=-1)[:, None, :] - start
        len2 = index.lengths[candidates] ** 2
        along = np.clip(np.einsum("ncj,ncj->nc", rel, seg) / np.maximum(len2, 1e-12), 0.0, 1.0)
        foot = start + along[..., None] * seg
        miss = foot - start - rel
        dist2 = np.einsum("ncj,ncj->nc", miss, miss)
        best = np.argmin(dist2, axis=1)
        rows = np.arange(len(x))
        chosen = candidates[rows, best]
        return index.vertex_chainage[chosen] + along[rows, best] * index.lengths[chosen]

    def locate_xy(self, x: np.ndarray, y: np.ndarray) -> AxisPositions:
        """Reference metric coordinates (m) to the axis.

        Parameters
        ----------
        x, y
            Coordinates in the axis CRS, m.

        Returns
        -------
        AxisPositions
            Chainage, kilometre, offset, bearing and the on-axis mask.
        """
        x, y = np.asarray(x, float), np.asarray(y, float)
        chainage = self.project(x, y)
        foot, tangent, _ = self._segments(chainage)
        sign = self.downstream_sign
        tx, ty = tangent[:, 0] * sign, tangent[:, 1] * sign
        dx, dy = x - foot[:, 0], y - foot[:, 1]
        offset = ty * dx - tx * dy  # starboard of the downstream direction is positive
        bearing = np.degrees(np.arctan2(tx, ty)) % 360.0
        length = self.line.length
        on_axis = (chainage > 0.0) & (chainage < length)
        return AxisPositions(chainage, self.chainage_to_km(chainage), offset, bearing, on_axis)

    def locate(self, lat: np.ndarray, lon: np.ndarray) -> AxisPositions:
        """Reference WGS84 positions (deg) to the axis (see :meth:`locate_xy`)."""
        x, y = self.to_xy(lat, lon)
        return self.locate_xy(x, y)

    def xy_at(self, km: np.ndarray, offset_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Metric coordinates (m) of points at river kilometres and lateral offsets (m)."""
        chainage = np.clip(self.km_to_chainage(np.asarray(km, float)), 0.0, self.line.length)
        foot, tangent, _ = self._segments(np.atleast_1d(chainage))
        sign = self.downstream_sign
        tx, ty = tangent[:, 0] * sign, tangent[:, 1] * sign
        offset = np.broadcast_to(np.asarray(offset_m, float), chainage.shape)
        # starboard unit vector of the downstream direction is (ty, -tx)
        return foot[:, 0] + ty * offset, foot[:, 1] - tx * offset

    def bearing_at(self, km: np.ndarray) -> np.ndarray:
        """Downstream bearing of the axis at river kilometres, degrees from grid north."""
        chainage = np.clip(self.km_to_chainage(np.asarray(km, float)), 0.0, self.line.length)
        _, tangent, _ = self._segments(np.atleast_1d(chainage))
        sign = self.downstream_sign
        return np.degrees(np.arctan2(tangent[:, 0] * sign, tangent[:, 1] * sign)) % 360.0


SEARCH_SPACING_M = 10.0
"""Spacing of the axis points that the projection search starts from, m."""


@dataclass(frozen=True)
class _SearchIndex:
    """Segments of an axis line and a KD-tree of points along it, for fast projection."""

    start: np.ndarray
    vector: np.ndarray
    lengths: np.ndarray
    vertex_chainage: np.ndarray
    tree: cKDTree
    segment_of: np.ndarray
    k: int

    @staticmethod
    @functools.lru_cache(maxsize=8)
    def of(line: shapely.LineString) -> _SearchIndex:
        vertices = shapely.get_coordinates(line)
        vector = np.diff(vertices, axis=0)
        lengths = np.hypot(vector[:, 0], vector[:, 1])
        vertex_chainage = np.r_[0.0, np.cumsum(lengths)]
        samples = np.arange(0.0, line.length + SEARCH_SPACING_M, SEARCH_SPACING_M)
        samples = np.minimum(samples, line.length)
        points = shapely.get_coordinates(shapely.line_interpolate_point(line, samples))
        segment_of = np.clip(
            np.searchsorted(vertex_chainage, samples, side="right") - 1, 0, len(lengths) - 1
        )
        k = min(2, len(samples))
        return _SearchIndex(
            vertices[:-1], vector, lengths, vertex_chainage, cKDTree(points), segment_of, k
        )


def _read_features(path: Path):
    import geopandas as gpd

    if not path.exists():
        raise InputError(path, "no such file")
    try:
        frame = gpd.read_file(path)
    except Exception as exc:  # pyogrio raises its own error types per driver
        raise InputError(path, f"cannot read as a vector file: {exc}") from exc
    if frame.empty:
        raise InputError(path, "holds no features")
    if frame.crs is None:
        raise InputError(path, "has no CRS; give the axis a CRS (e.g. EPSG:4326 or EPSG:25832)")
    return frame


def load_axis(
    path: str | Path,
    *,
    metric_crs: str | None = None,
    km_start: float | None = None,
    km_increases_downstream: bool | None = None,
) -> RiverAxis:
    """Load a river axis from GeoJSON, GeoPackage or Shapefile.

    Parameters
    ----------
    path
        Vector file with one LineString (or a MultiLineString that merges into one) and,
        optionally, Point features with a ``km`` property (kilometre points).
    metric_crs
        CRS to work in; default: the line's ``metric_crs`` property if set, else the UTM zone
        of the axis centroid.
    km_start
        River kilometre at the start of the line, used when there are no kilometre points;
        default: the line's ``km_start`` property.
    km_increases_downstream
        Default: the line's ``km_increases_downstream`` property, else True.

    Returns
    -------
    RiverAxis
        The axis in the metric CRS.

    Raises
    ------
    InputError
        Missing file, no CRS, no line, a line that is not connected, no kilometre
        information, or kilometres not monotone along the line.
    """
    path = Path(path)
    frame = _read_features(path)
    kinds = frame.geometry.geom_type
    lines = frame[kinds.isin(["LineString", "MultiLineString"])]
    points = frame[kinds == "Point"]
    other = sorted(set(kinds) - {"LineString", "MultiLineString", "Point"})
    if other:
        raise InputError(path, f"unexpected geometry type(s) {other}; expected a line and points")
    if lines.empty:
        raise InputError(path, f"no LineString feature (found {sorted(set(kinds))})")
    if not np.isfinite(shapely.get_coordinates(lines.geometry.to_numpy())).all():
        raise InputError(path, "the axis line has a non-finite (NaN or inf) vertex")
    props = lines.iloc[0].drop(labels="geometry").to_dict()
    crs = _metric_crs(path, metric_crs or props.get("metric_crs"), lines)
    if not crs.is_projected:
        raise InputError(path, f"metric CRS {crs.to_string()} is not projected (not in metres)")
    merged = shapely.line_merge(shapely.union_all(lines.to_crs(crs).geometry.to_numpy()))
    if merged.geom_type != "LineString":
        raise InputError(path, "the axis lines do not join into one connected line")
    if km_increases_downstream is None:
        km_increases_downstream = _downstream_property(path, props)
    if not points.empty:
        chainage, km = _km_points(path, points.to_crs(crs), merged)
    else:
        start = _km_start(path, km_start if km_start is not None else props.get("km_start"))
        chainage = np.array([0.0, merged.length])
        km = start + chainage / 1000.0
    return RiverAxis(merged, crs, chainage, km, km_increases_downstream, str(path))


def _missing(value: object) -> bool:
    """A property absent on this feature (None, or NaN where another feature has it)."""
    return value is None or (isinstance(value, float) and np.isnan(value))


def _downstream_property(path: Path, props: dict) -> bool:
    """The line's ``km_increases_downstream``: a boolean, True where absent.

    A table of features stores a boolean beside missing values as 1.0/0.0, a GeoPackage as
    1/0: those are taken; text such as ``"false"`` is refused (it would read as true).
    """
    value = props.get("km_increases_downstream")
    if _missing(value):
        return True
    number = isinstance(value, int | float | np.integer | np.floating)
    if number and not isinstance(value, bool | np.bool_) and value in (0, 1):
        return bool(value)
    if not isinstance(value, bool | np.bool_):
        raise InputError(
            path,
            f"km_increases_downstream must be true or false (a JSON boolean), got {value!r}",
            field="km_increases_downstream",
        )
    return bool(value)


def _km_start(path: Path, value: object) -> float:
    """The line's ``km_start`` as a finite number."""
    if _missing(value):
        raise InputError(path, "no kilometre points and no 'km_start' property", field="km_start")
    try:
        start = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise InputError(
            path, f"km_start must be a number, got {value!r}", field="km_start"
        ) from None
    if not np.isfinite(start):
        raise InputError(path, f"km_start must be finite, got {start}", field="km_start")
    return start


def _metric_crs(path: Path, given: object, lines) -> pyproj.CRS:
    """The metric CRS asked for (or the axis's UTM zone), as an error naming the file if bad."""
    if given is None or (isinstance(given, float) and np.isnan(given)):
        return _utm_of(lines)
    try:
        return pyproj.CRS.from_user_input(given)
    except pyproj.exceptions.CRSError as exc:
        raise InputError(path, f"unknown CRS {given!r}: {exc}", field="metric_crs") from exc


def _utm_of(lines) -> pyproj.CRS:
    centre = lines.to_crs(4326).geometry.union_all().centroid
    return utm_crs_for(centre.x, centre.y)


def _km_points(path: Path, points, line: shapely.LineString) -> tuple[np.ndarray, np.ndarray]:
    if "km" not in points.columns:
        raise InputError(path, "Point features need a 'km' property", field="km")
    km = points["km"].to_numpy(dtype=float)
    if np.isnan(km).any():
        raise InputError(path, "a kilometre point has no 'km' value", field="km")
    chainage = shapely.line_locate_point(line, points.geometry.to_numpy())
    order = np.argsort(chainage)
    chainage, km = chainage[order], km[order]
    if len(km) < 2:
        raise InputError(path, "need at least two kilometre points", field="km")
    steps = np.diff(km)
    if np.any(np.diff(chainage) <= 0) or not (np.all(steps > 0) or np.all(steps < 0)):
        raise InputError(path, "kilometre points are not monotone along the line", field="km")
    return chainage, km
