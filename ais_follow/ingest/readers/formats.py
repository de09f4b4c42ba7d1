"""Column maps: how a tabular AIS format's columns become the canonical ones.

The Danish Maritime Authority and NOAA MarineCadastre CSV layouts are built-in presets; any
other CSV or Parquet file is read through a column map given as TOML::

    # columns.toml: canonical name = column in the file
    [columns]
    vessel_id = "ship"
    time = "timestamp"
    lat = "y"
    lon = "x"
    sog = "speed"          # optional; see [units]
    cog_deg = "course"     # optional, like every static column

    [units]
    sog = "kn"             # "kn" (default) or "m/s"
    time = "iso"           # "iso" (default), "unix_s", "unix_ms" or a strptime format

Times without a zone offset are taken as UTC.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from ais_follow.configs import read_toml
from ais_follow.errors import ConfigError
from ais_follow.ingest.schema import (
    STATIC_FIELDS,
    STATION_ATON,
    STATION_BASE,
    STATION_MOBILE,
    STATION_SAR_AIRCRAFT,
)

REQUIRED = ("vessel_id", "time", "lat", "lon")
OPTIONAL_NUMERIC = ("sog", "cog_deg", "heading_deg", *STATIC_FIELDS)
TEXT_FIELDS = ("station", "ship_type_name")
MAPPABLE = (*REQUIRED, *OPTIONAL_NUMERIC, *TEXT_FIELDS)
SOG_UNITS = ("kn", "m/s")

# DMA "Ship type" names to representative ITU-R M.1371 type codes.
DMA_SHIP_TYPE_CODES: dict[str, int] = {
    "wig": 20,
    "fishing": 30,
    "towing": 31,
    "towing long/wide": 32,
    "dredging": 33,
    "diving": 34,
    "military": 35,
    "sailing": 36,
    "pleasure": 37,
    "hsc": 40,
    "pilot": 50,
    "sar": 51,
    "tug": 52,
    "port tender": 53,
    "anti-pollution": 54,
    "law enforcement": 55,
    "medical": 58,
    "not party to conflict": 59,
    "passenger": 60,
    "cargo": 70,
    "tanker": 80,
    "other": 90,
}

DMA_STATIONS: dict[str, str] = {
    "class a": STATION_MOBILE,
    "class b": STATION_MOBILE,
    "base station": STATION_BASE,
    "aton": STATION_ATON,
    "sar airborne": STATION_SAR_AIRCRAFT,
}


@dataclass(frozen=True)
class ColumnMap:
    """How one tabular layout maps to the canonical schema.

    Parameters
    ----------
    columns
        Canonical name -> column name in the file. ``sog`` is speed over ground in
        ``sog_unit``; ``station`` is a text column of station kinds (see ``station_values``);
        ``ship_type_name`` is a text ship type (see ``ship_type_names``).
    sog_unit
        Unit of the ``sog`` column: ``"kn"`` or ``"m/s"``.
    time_format
        ``"iso"``, ``"unix_s"``, ``"unix_ms"`` or a strptime format such as
        ``"%d/%m/%Y %H:%M:%S"``.
    station_values
        Lower-cased station text -> station kind; other values count as mobile.
    ship_type_names
        Lower-cased ship type text -> ITU-R M.1371 code.
    name
        Name of the layout, for reports.
    """

    columns: dict[str, str]
    sog_unit: str = "kn"
    time_format: str = "iso"
    station_values: dict[str, str] = field(default_factory=dict)
    ship_type_names: dict[str, int] = field(default_factory=dict)
    name: str = "csv"

    def __post_init__(self) -> None:
        unknown = sorted(set(self.columns) - set(MAPPABLE))
        if unknown:
            raise ConfigError(
                f"column map {self.name!r}: unknown canonical name(s) {unknown}; "
                f"known: {list(MAPPABLE)}"
            )
        missing = [name for name in REQUIRED if name not in self.columns]
        if missing:
            raise ConfigError(f"column map {self.name!r}: required column(s) {missing} not mapped")
        if self.sog_unit not in SOG_UNITS:
            raise ConfigError(
                f"column map {self.name!r}: [units] sog = {self.sog_unit!r}; "
                f"expected one of {SOG_UNITS}"
            )


DMA_COLUMNS: tuple[str, ...] = (
    "# Timestamp",
    "Type of mobile",
    "MMSI",
    "Latitude",
    "Longitude",
    "Navigational status",
    "ROT",
    "SOG",
    "COG",
    "Heading",
    "IMO",
    "Callsign",
    "Name",
    "Ship type",
    "Cargo type",
    "Width",
    "Length",
    "Type of position fixing device",
    "Draught",
    "Destination",
    "ETA",
    "Data source type",
    "A",
    "B",
    "C",
    "D",
)
"""Column order of the Danish Maritime Authority CSV."""

DMA = ColumnMap(
    name="dma",
    columns={
        "vessel_id": "MMSI",
        "time": "# Timestamp",
        "lat": "Latitude",
        "lon": "Longitude",
        "sog": "SOG",
        "cog_deg": "COG",
        "heading_deg": "Heading",
        "length_m": "Length",
        "beam_m": "Width",
        "draught_m": "Draught",
        "to_bow_m": "A",
        "to_stern_m": "B",
        "to_port_m": "C",
        "to_starboard_m": "D",
        "station": "Type of mobile",
        "ship_type_name": "Ship type",
    },
    sog_unit="kn",
    time_format="%d/%m/%Y %H:%M:%S",
    station_values=DMA_STATIONS,
    ship_type_names=DMA_SHIP_TYPE_CODES,
)

MARINECADASTRE = ColumnMap(
    name="marinecadastre",
    columns={
        "vessel_id": "MMSI",
        "time": "BaseDateTime",
        "lat": "LAT",
        "lon": "LON",
        "sog": "SOG",
        "cog_deg": "COG",
        "heading_deg": "Heading",
        "length_m": "Length",
        "beam_m": "Width",
        "draught_m": "Draft",
        "ship_type": "VesselType",
    },
    sog_unit="kn",
    time_format="iso",
)

CANONICAL = ColumnMap(
    name="canonical",
    columns={
        **{name: name for name in REQUIRED},
        "sog": "sog_ms",
        **{name: name for name in OPTIONAL_NUMERIC if name != "sog"},
    },
    sog_unit="m/s",
    time_format="iso",
)
"""The project's own canonical schema (e.g. a ``tracks.parquet`` read again)."""


def load_column_map(path: str | Path) -> ColumnMap:
    """Load a column map from TOML (see the module docstring for the layout).

    Parameters
    ----------
    path
        The TOML file.

    Returns
    -------
    ColumnMap
        The validated map.
    """
    path = Path(path)
    data = read_toml(path)
    unknown_tables = sorted(set(data) - {"columns", "units"})
    if unknown_tables:
        raise ConfigError(f"{path}: unknown table(s) {unknown_tables}; expected [columns], [units]")
    columns = data.get("columns")
    if not isinstance(columns, dict) or not all(isinstance(v, str) for v in columns.values()):
        raise ConfigError(f"{path}: [columns] must map canonical names to column names (text)")
    units = data.get("units", {})
    unknown_units = sorted(set(units) - {"sog", "time"})
    if unknown_units:
        raise ConfigError(f"{path}: [units] has unknown key(s) {unknown_units}")
    try:
        return ColumnMap(
            columns=dict(columns),
            sog_unit=str(units.get("sog", "kn")),
            time_format=str(units.get("time", "iso")),
            name=str(path),
        )
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from exc
