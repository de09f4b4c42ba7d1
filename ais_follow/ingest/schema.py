"""The canonical track schema: one row per position report, SI units, UTC times.

Every reader produces this schema and every later step consumes it. See ``docs/schema.md``
for the table with units and meanings.
"""

from __future__ import annotations

from dataclasses import dataclass

import pyarrow as pa

KNOT_MS = 1852.0 / 3600.0
"""One knot in m/s."""


@dataclass(frozen=True)
class Column:
    """One column of the canonical schema.

    Parameters
    ----------
    name
        Column name.
    arrow_type
        Storage type in Parquet.
    unit
        Physical unit, or ``""`` for dimensionless and text columns.
    description
        What the column holds.
    """

    name: str
    arrow_type: pa.DataType
    unit: str
    description: str


TRACK_COLUMNS: tuple[Column, ...] = (
    Column("vessel_id", pa.string(), "", "opaque vessel id as given (an MMSI or an anonymised id)"),
    Column("time", pa.timestamp("ns", tz="UTC"), "UTC", "time of the report"),
    Column("lat", pa.float64(), "deg", "WGS84 latitude"),
    Column("lon", pa.float64(), "deg", "WGS84 longitude"),
    Column("sog_ms", pa.float64(), "m/s", "speed over ground; missing if not available"),
    Column("cog_deg", pa.float64(), "deg", "course over ground, [0, 360); missing if n/a"),
    Column("heading_deg", pa.float64(), "deg", "true heading, [0, 360); missing if n/a"),
    Column("to_bow_m", pa.float64(), "m", "antenna to bow (AIS dimension A)"),
    Column("to_stern_m", pa.float64(), "m", "antenna to stern (AIS dimension B)"),
    Column("to_port_m", pa.float64(), "m", "antenna to port side (AIS dimension C)"),
    Column("to_starboard_m", pa.float64(), "m", "antenna to starboard side (AIS dimension D)"),
    Column("length_m", pa.float64(), "m", "length overall (Inland AIS, else A + B)"),
    Column("beam_m", pa.float64(), "m", "beam (Inland AIS, else C + D)"),
    Column("draught_m", pa.float64(), "m", "static draught as of the report's time"),
    Column("ship_type", pa.int16(), "", "AIS ship and cargo type code (0-99); missing if n/a"),
    Column("eri_ship_type", pa.int16(), "", "Inland AIS ERI ship type (e.g. 8010); if known"),
    Column("source", pa.string(), "", "origin of the row: file name and line or row number"),
)

TRACK_SCHEMA = pa.schema([pa.field(c.name, c.arrow_type) for c in TRACK_COLUMNS])
TRACK_COLUMN_NAMES: tuple[str, ...] = tuple(c.name for c in TRACK_COLUMNS)

POSITION_FIELDS: tuple[str, ...] = ("lat", "lon", "sog_ms", "cog_deg", "heading_deg")
HULL_FIELDS: tuple[str, ...] = (
    "to_bow_m",
    "to_stern_m",
    "to_port_m",
    "to_starboard_m",
    "length_m",
    "beam_m",
)
"""The AIS dimensions: antenna to bow, stern, port and starboard, length and beam (m)."""
STATIC_FIELDS: tuple[str, ...] = (*HULL_FIELDS, "draught_m", "ship_type", "eri_ship_type")
"""Fields that describe the vessel and are joined to positions as of time."""

FLOAT_FIELDS: tuple[str, ...] = (*POSITION_FIELDS, *STATIC_FIELDS)
"""Numeric fields of the internal report frame (all float64 inside, missing as NaN)."""

# Kinds of station: only mobile stations become track rows.
STATION_MOBILE = "mobile"
STATION_BASE = "base_station"
STATION_ATON = "aid_to_navigation"
STATION_SAR_AIRCRAFT = "sar_aircraft"

# Kinds of record in the internal frame.
RECORD_POSITION = "position"
RECORD_STATIC = "static"
