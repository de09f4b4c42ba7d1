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
    time = "iso"           # "iso" (default), "epoch_s", "epoch_ms", "epoch_us", "epoch_ns"
                           # or a strptime format

Times without a zone offset are taken as UTC. A time column of bare numbers is read in its
declared unit (``epoch_s``, ``epoch_ms``, ``epoch_us`` or ``epoch_ns``; ``unix_*`` are the
same); without one, in the one of those units in which every value is a time of 2000 to 2100
(:data:`EPOCH_WINDOW_S`; the four ranges do not meet), and refused otherwise: seconds read as
nanoseconds would silently land in 1970. Integer counts are read exactly.

A *static* table (``--static``) maps ``vessel_id`` and any static fields; ``time``, if
mapped, is when the row's values became valid (joined to positions as of time), otherwise
they hold for the whole run. Without a map, its columns are recognised by the names in
:data:`STATIC_ALIASES`.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

from ais_follow.configs import read_toml
from ais_follow.errors import ConfigError, InputError
from ais_follow.ingest.schema import (
    STATIC_FIELDS,
    STATION_ATON,
    STATION_BASE,
    STATION_MOBILE,
    STATION_SAR_AIRCRAFT,
)

REQUIRED = ("vessel_id", "time", "lat", "lon")
STATIC_REQUIRED = ("vessel_id",)
KINDS = ("positions", "static")
UNIT_NS: dict[str, int] = {"s": 1_000_000_000, "ms": 1_000_000, "us": 1_000, "ns": 1}
"""Nanoseconds per time unit (as numpy and Arrow name them)."""
EPOCH_UNIT_NS: dict[str, int] = {
    f"{base}_{unit}": ns for unit, ns in UNIT_NS.items() for base in ("epoch", "unix")
}
"""Declared units of numeric time columns: nanoseconds per unit (``unix_*`` as ``epoch_*``)."""
EPOCH_UNITS: dict[str, float] = {unit: ns / 1e9 for unit, ns in EPOCH_UNIT_NS.items()}
"""Declared units of numeric time columns: seconds per unit."""
EPOCH_WINDOW_S = (946_684_800.0, 4_102_444_800.0)
"""Unix times of 2000-01-01 and 2100-01-01 UTC, s: a numeric time column without a declared
unit is read as epoch seconds where all its values lie in this window, as epoch milliseconds,
microseconds or nanoseconds where all lie in it times 1e3, 1e6 or 1e9 (the windows do not
overlap), and refused otherwise."""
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
    kind
        ``"positions"`` (``vessel_id``, ``time``, ``lat`` and ``lon`` required) or
        ``"static"`` (only ``vessel_id`` required; ``time`` is when the values became valid).
    numeric_ids
        The id column holds MMSIs: an id that is not all digits is a bad line (the provider
        presets); otherwise ids are opaque text (anonymised ids).
    decimal_comma
        Numbers are written with a decimal comma (set by the CSV reader from the file,
        :class:`~ais_follow.ingest.readers.detect.CsvHeader`).
    """

    columns: dict[str, str]
    sog_unit: str = "kn"
    time_format: str = "iso"
    station_values: dict[str, str] = field(default_factory=dict)
    ship_type_names: dict[str, int] = field(default_factory=dict)
    name: str = "csv"
    kind: str = "positions"
    numeric_ids: bool = False
    decimal_comma: bool = False

    @property
    def required(self) -> tuple[str, ...]:
        """Canonical names that must be mapped and present."""
        return REQUIRED if self.kind == "positions" else STATIC_REQUIRED

    @property
    def epoch_unit_s(self) -> float | None:
        """Seconds per unit of a numeric time column, or ``None`` for text times."""
        return EPOCH_UNITS.get(self.time_format)

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ConfigError(f"column map {self.name!r}: kind {self.kind!r} not in {KINDS}")
        unknown = sorted(set(self.columns) - set(MAPPABLE))
        if unknown:
            raise ConfigError(
                f"column map {self.name!r}: unknown canonical name(s) {unknown}; "
                f"known: {list(MAPPABLE)}"
            )
        missing = [name for name in self.required if name not in self.columns]
        if missing:
            raise ConfigError(f"column map {self.name!r}: required column(s) {missing} not mapped")
        if self.sog_unit not in SOG_UNITS:
            raise ConfigError(
                f"column map {self.name!r}: [units] sog = {self.sog_unit!r}; "
                f"expected one of {SOG_UNITS}"
            )
        check_time_format(self.time_format, f"column map {self.name!r}: [units] time")


def check_time_format(time_format: str, where: str) -> str:
    """Check a time format: ``"iso"``, an epoch unit, or a strptime format.

    Parameters
    ----------
    time_format
        The format, as a column map's ``[units] time`` or ``--time-format`` give it.
    where
        What gave it, for the error.

    Returns
    -------
    str
        ``time_format``, unchanged.

    Raises
    ------
    ConfigError
        Where it is none of those (a strptime format has at least one ``%`` directive).
    """
    if time_format == "iso" or time_format in EPOCH_UNITS or "%" in time_format:
        return time_format
    raise ConfigError(
        f"{where} = {time_format!r}; expected 'iso', one of {sorted(EPOCH_UNITS)}, or a"
        " strptime format such as '%d/%m/%Y %H:%M:%S' or '%m/%d/%Y %I:%M:%S %p'"
    )


def with_time_format(cmap: ColumnMap, time_format: str | None) -> ColumnMap:
    """``cmap`` with its times read in ``time_format`` (``None``: as ``cmap`` says)."""
    return cmap if time_format is None else replace(cmap, time_format=time_format)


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
    numeric_ids=True,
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
    numeric_ids=True,
)

MARINECADASTRE_2024 = ColumnMap(
    name="marinecadastre_2024",
    columns={
        "vessel_id": "mmsi",
        "time": "base_date_time",
        "lat": "latitude",
        "lon": "longitude",
        "sog": "sog",
        "cog_deg": "cog",
        "heading_deg": "heading",
        "length_m": "length",
        "beam_m": "width",
        "draught_m": "draft",
        "ship_type": "vessel_type",
    },
    sog_unit="kn",
    time_format="iso",
    numeric_ids=True,
)
"""MarineCadastre's newer layout (lower-case ``snake_case`` columns, from 2024 on)."""


def marinecadastre_layout(header: list[str]) -> ColumnMap:
    """The MarineCadastre preset that fits a header: the newer layout or the classic one."""
    names = {name.strip() for name in header}
    return MARINECADASTRE_2024 if "base_date_time" in names else MARINECADASTRE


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


STATIC_ALIASES: dict[str, tuple[str, ...]] = {
    "vessel_id": ("vessel_id", "mmsi", "ship_id", "shipid"),
    "time": ("valid_from", "time", "timestamp", "basedatetime", "base_date_time"),
    "length_m": ("length_m", "length", "loa"),
    "beam_m": ("beam_m", "beam", "width", "breadth"),
    "draught_m": ("draught_m", "draught", "draft"),
    "ship_type": ("ship_type", "shiptype", "vessel_type", "vesseltype", "ship_and_cargo_type"),
    "eri_ship_type": ("eri_ship_type", "eri_type"),
    "to_bow_m": ("to_bow_m", "to_bow", "dim_a", "a"),
    "to_stern_m": ("to_stern_m", "to_stern", "dim_b", "b"),
    "to_port_m": ("to_port_m", "to_port", "dim_c", "c"),
    "to_starboard_m": ("to_starboard_m", "to_starboard", "dim_d", "d"),
}
"""Column names (compared lower-cased) recognised in a static table given without a map."""


def columns_by_name(header: list[str], aliases: dict[str, tuple[str, ...]]) -> dict[str, str]:
    """Canonical name -> the first column of ``header`` named as one of its aliases.

    Names are compared stripped and lower-cased; canonical names with no such column are
    left out.

    Parameters
    ----------
    header
        The table's column names.
    aliases
        Canonical name -> accepted column names (lower case), in order of preference.
    """
    by_lower = {column.strip().lower(): column for column in header}
    found = {}
    for canon, names in aliases.items():
        column = next((by_lower[a] for a in names if a in by_lower), None)
        if column is not None:
            found[canon] = column
    return found


POSITION_ALIASES: dict[str, tuple[str, ...]] = {
    "vessel_id": (
        "vessel_id",
        "mmsi",
        "ship_id",
        "shipid",
        "userid",
        "user_id",
        "sourcemmsi",
        "ssvid",
    ),
    "time": (
        "time",
        "timestamp",
        "datetime",
        "date_time",
        "date_time_utc",
        "time_utc",
        "timestamp_utc",
        "basedatetime",
        "base_date_time",
        "t",
        "ts",
        "unix_time",
    ),
    "lat": ("lat", "latitude"),
    "lon": ("lon", "lng", "long", "longitude"),
    "cog_deg": ("cog_deg", "cog", "course", "course_over_ground", "courseoverground"),
    "heading_deg": ("heading_deg", "heading", "true_heading", "trueheading", "hdg"),
    **{k: v for k, v in STATIC_ALIASES.items() if k not in ("vessel_id", "time")},
}
"""Column names (compared lower-cased) recognised in a position table given without a map.

The first name of each is the canonical one, so a canonical file maps as it is. The speed
over ground is ``sog_ms`` in m/s, else one of :data:`SOG_KNOT_ALIASES` in knots (AIS's unit).
"""
SOG_KNOT_ALIASES = (
    "sog",
    "speed",
    "speed_over_ground",
    "speedoverground",
    "sog_kn",
    "sog_knots",
    "speed_knots",
)
"""Speed-over-ground columns (compared lower-cased) read in knots."""


def positions_map_for(header: list[str], name: str, layout: str = "csv") -> ColumnMap:
    """A position-table column map from a header, by :data:`POSITION_ALIASES`.

    For a CSV or Parquet file given without ``--columns``: the canonical schema, AISHub's
    export (``MMSI``, ``TIME``, ``LATITUDE``, ``LONGITUDE``, ``SOG``, ``A`` to ``D``), and
    most plain exports (``mmsi``, ``timestamp``, ``lat``, ``lon``, ``sog``, ``cog``) map by
    name. Ids are read as opaque text (anonymised ids are welcome).

    Parameters
    ----------
    header
        The table's column names.
    name
        Name of the table, for reports and errors.
    layout
        Name of the map, for reports and errors (``csv`` or ``parquet``).

    Returns
    -------
    ColumnMap
        The recognised columns. ``lat`` and ``lon`` fall back to their canonical names
        (a GeoParquet file gives them from its geometry; elsewhere the reader names them as
        missing).

    Raises
    ------
    InputError
        Where no vessel id or no time column is recognised: the error lists the names
        accepted and the columns found, and points to ``--columns``.
    """
    columns = columns_by_name(header, POSITION_ALIASES)
    for canon in ("vessel_id", "time"):
        if canon not in columns:
            raise InputError(
                name,
                f"missing required column(s) {canon} (one of {list(POSITION_ALIASES[canon])}, "
                f"any case); columns found: {header[:30]}; give a column map with --columns",
            )
    columns.setdefault("lat", "lat")
    columns.setdefault("lon", "lon")
    speeds = columns_by_name(header, {"sog_ms": ("sog_ms",), "sog": SOG_KNOT_ALIASES})
    if "sog_ms" in speeds:
        columns["sog"] = speeds["sog_ms"]
    elif "sog" in speeds:
        columns["sog"] = speeds["sog"]
    sog_unit = "m/s" if "sog_ms" in speeds else "kn"
    return ColumnMap(columns=columns, sog_unit=sog_unit, name=layout)


def static_map_for(header: list[str], name: str) -> ColumnMap:
    """A static-table column map from a header, by :data:`STATIC_ALIASES`.

    Parameters
    ----------
    header
        The table's column names.
    name
        Name of the table, for reports and errors.

    Returns
    -------
    ColumnMap
        A ``kind="static"`` map of the recognised columns (the time as ISO text).
    """
    columns = columns_by_name(header, STATIC_ALIASES)
    if "vessel_id" not in columns:
        raise InputError(
            name,
            f"no vessel id column (one of {list(STATIC_ALIASES['vessel_id'])}) in the "
            f"static table; columns found: {header[:30]}; give a map with --static-columns",
        )
    if len(columns) == 1 + ("time" in columns):
        raise InputError(
            name,
            f"no static field recognised in the static table; columns found: "
            f"{header[:30]}; give a map with --static-columns",
        )
    return ColumnMap(columns=columns, name=name, kind="static")


def load_column_map(path: str | Path, kind: str = "positions") -> ColumnMap:
    """Load a column map from TOML (see the module docstring for the layout).

    Parameters
    ----------
    path
        The TOML file.
    kind
        ``"positions"`` or ``"static"`` (see :class:`ColumnMap`).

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
            kind=kind,
        )
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from exc
