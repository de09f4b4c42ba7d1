"""GeoParquet (version 1.0 metadata) without geopandas in the way: read points, write points.

Reading: the ``geo`` metadata of a Parquet file names its primary geometry column, the
encoding (WKB) and the CRS (PROJJSON; absent means OGC:CRS84, longitude then latitude); point
geometries in any CRS become WGS84 longitude and latitude. Writing: a point column (WKB) from
longitude/latitude columns, with the metadata, so that ``geopandas.read_parquet`` and GIS tools
open the file; every plain column is kept as it is.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import shapely

from ais_follow.errors import InputError

GEO_KEY = b"geo"
GEOMETRY_COLUMN = "geometry"
GEOPARQUET_VERSION = "1.0.0"


def geo_metadata(schema: pa.Schema) -> dict[str, Any] | None:
    """The decoded ``geo`` metadata of a Parquet schema, or ``None`` for plain Parquet."""
    raw = (schema.metadata or {}).get(GEO_KEY)
    if raw is None:
        return None
    try:
        meta = json.loads(raw)
    except ValueError:
        return None
    return meta if isinstance(meta, dict) else None


def primary_column(meta: dict[str, Any], path: str | Path) -> tuple[str, dict[str, Any]]:
    """The primary geometry column's name and its metadata; check that it is WKB points."""
    name = meta.get("primary_column")
    columns = meta.get("columns") or {}
    if not isinstance(name, str) or name not in columns:
        raise InputError(path, "GeoParquet metadata names no primary geometry column")
    column = columns[name]
    encoding = str(column.get("encoding", "WKB")).upper()
    if encoding != "WKB":
        raise InputError(
            path, f"GeoParquet geometry encoding {encoding!r} is not read; WKB is", field=name
        )
    types = column.get("geometry_types") or []
    if types and not set(types) <= {"Point", "Point Z"}:
        raise InputError(path, f"GeoParquet geometries are {types}, not points", field=name)
    return name, column


def _transformer(column: dict[str, Any], path: str | Path, name: str):
    """A pyproj transformer from the column's CRS to WGS84 lon/lat, or ``None`` for CRS84."""
    import pyproj

    if "crs" not in column:
        return None  # the default: OGC:CRS84
    if column["crs"] is None:
        raise InputError(path, "GeoParquet CRS is undefined (crs: null)", field=name)
    try:
        crs = pyproj.CRS.from_json_dict(column["crs"])
    except pyproj.exceptions.CRSError as exc:
        raise InputError(path, f"GeoParquet CRS cannot be read: {exc}", field=name) from exc
    wgs84 = pyproj.CRS.from_epsg(4326)
    if crs.equals(wgs84, ignore_axis_order=True):
        return None
    return pyproj.Transformer.from_crs(crs, wgs84, always_xy=True)


def points_lon_lat(
    wkb: pa.ChunkedArray | pa.Array, column: dict[str, Any], path: str | Path, name: str
) -> tuple[np.ndarray, np.ndarray]:
    """WGS84 longitude and latitude in degrees of WKB point geometries.

    Parameters
    ----------
    wkb
        The geometry column (WKB bytes; null for missing).
    column
        Its GeoParquet column metadata (the CRS).
    path, name
        The file and column, for errors.

    Returns
    -------
    lon, lat : numpy.ndarray
        Degrees; NaN for missing, empty or non-point geometries.
    """
    raw = wkb.to_numpy(zero_copy_only=False) if hasattr(wkb, "to_numpy") else np.asarray(wkb)
    try:
        geometries = shapely.from_wkb(raw, on_invalid="ignore")
    except shapely.errors.GEOSException as exc:
        raise InputError(path, f"unreadable WKB geometry: {exc}", field=name) from exc
    is_point = shapely.get_type_id(geometries) == 0
    x = np.where(is_point, shapely.get_x(geometries), np.nan)
    y = np.where(is_point, shapely.get_y(geometries), np.nan)
    transformer = _transformer(column, path, name)
    if transformer is not None:
        x, y = transformer.transform(x, y)
    return np.asarray(x, dtype=float), np.asarray(y, dtype=float)


def point_metadata(lon: np.ndarray | None = None, lat: np.ndarray | None = None) -> bytes:
    """GeoParquet 1.0 metadata for a WGS84 WKB point column named :data:`GEOMETRY_COLUMN`.

    With ``lon`` and ``lat`` (degrees) the column's bounding box is included.
    """
    lon = np.zeros(0) if lon is None else np.asarray(lon, dtype=float)
    lat = np.zeros(0) if lat is None else np.asarray(lat, dtype=float)
    finite = np.isfinite(lon) & np.isfinite(lat)
    bbox = None
    if finite.any():
        west, east = float(lon[finite].min()), float(lon[finite].max())
        bbox = [west, float(lat[finite].min()), east, float(lat[finite].max())]
    column: dict[str, Any] = {
        "encoding": "WKB",
        "geometry_types": ["Point"],
        "crs": _crs84_projjson(),
        "edges": "planar",
    }
    if bbox is not None:
        column["bbox"] = bbox
    meta = {
        "version": GEOPARQUET_VERSION,
        "primary_column": GEOMETRY_COLUMN,
        "columns": {GEOMETRY_COLUMN: column},
    }
    return json.dumps(meta).encode()


def _crs84_projjson() -> dict[str, Any]:
    """OGC:CRS84 (WGS84, longitude then latitude, as the points are stored) as PROJJSON."""
    import pyproj

    return pyproj.CRS("OGC:CRS84").to_json_dict()


def point_wkb(lon: np.ndarray, lat: np.ndarray) -> pa.Array:
    """WKB points of longitude/latitude in degrees; null where either is missing."""
    lon, lat = np.asarray(lon, dtype=float), np.asarray(lat, dtype=float)
    valid = np.isfinite(lon) & np.isfinite(lat)
    wkb = np.full(len(lon), None, dtype=object)
    if valid.any():
        wkb[valid] = shapely.to_wkb(shapely.points(lon[valid], lat[valid]))
    return pa.array(wkb, type=pa.binary())


def point_schema(schema: pa.Schema) -> pa.Schema:
    """``schema`` with a WKB ``geometry`` column and GeoParquet metadata (no bounding box)."""
    out = schema.append(pa.field(GEOMETRY_COLUMN, pa.binary()))
    return out.with_metadata({**(schema.metadata or {}), GEO_KEY: point_metadata()})


def with_points(table: pa.Table, lon: np.ndarray, lat: np.ndarray) -> pa.Table:
    """``table`` with a WKB point ``geometry`` column and GeoParquet metadata added.

    Parameters
    ----------
    table
        The plain table (kept column for column).
    lon, lat
        Degrees (WGS84), one per row.

    Returns
    -------
    pyarrow.Table
        The table as GeoParquet.
    """
    out = table.append_column(GEOMETRY_COLUMN, point_wkb(lon, lat))
    metadata = dict(out.schema.metadata or {})
    metadata[GEO_KEY] = point_metadata(np.asarray(lon, float), np.asarray(lat, float))
    return out.replace_schema_metadata(metadata)


def write_points(table: pa.Table, path: str | Path, lon_column: str, lat_column: str) -> None:
    """Write ``table`` as GeoParquet, its points from two of its columns (not atomic itself)."""
    lon = np.asarray(table[lon_column].to_numpy(zero_copy_only=False), dtype=float)
    lat = np.asarray(table[lat_column].to_numpy(zero_copy_only=False), dtype=float)
    pq.write_table(with_points(table, lon, lat), str(path))
