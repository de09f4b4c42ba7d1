"""AIS input: NMEA, DMA and MarineCadastre CSV, any CSV or (Geo)Parquet with a column map.

Use :func:`read_file` for one file; :mod:`ais_follow.ingest.job` runs the whole ingest.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pandas as pd

from ais_follow.errors import InputError
from ais_follow.ingest.readers.base import REPORT_FRAME_COLUMNS, BadLine, ReadStats
from ais_follow.ingest.readers.compression import compression_of, zip_member
from ais_follow.ingest.readers.detect import FORMATS, detect_format
from ais_follow.ingest.readers.formats import (
    DMA,
    MARINECADASTRE,
    MARINECADASTRE_2024,
    ColumnMap,
    load_column_map,
    marinecadastre_layout,
    static_map_for,
)
from ais_follow.ingest.readers.nmea import NmeaReader
from ais_follow.ingest.readers.tabular import (
    CSV_MODES,
    RestartTolerant,
    iter_csv,
    iter_parquet,
    open_parquet,
    read_header,
)

__all__ = [
    "CSV_MODES",
    "FORMATS",
    "MARINECADASTRE_2024",
    "REPORT_FRAME_COLUMNS",
    "BadLine",
    "ColumnMap",
    "ReadStats",
    "RestartTolerant",
    "detect_format",
    "load_column_map",
    "read_file",
    "read_static_file",
]

PRESETS: dict[str, ColumnMap] = {"dma": DMA, "marinecadastre": MARINECADASTRE}


def _preset(path: Path, fmt: str, column_map: ColumnMap | None) -> ColumnMap | None:
    """The column map a tabular file is read with.

    ``None``: the columns are recognised by name from the header, which :func:`iter_csv`
    reads anyway.
    """
    if fmt == "marinecadastre":
        return marinecadastre_layout(read_header(path).fields)
    return PRESETS.get(fmt) or column_map


def read_file(
    path: str | Path,
    *,
    file_index: int,
    stats: ReadStats,
    column_map: ColumnMap | None = None,
    assume_time_s: float | None = None,
    mode: str = "typed",
    time_format: str | None = None,
) -> Iterator[pd.DataFrame]:
    """Read one AIS file into chunks of the report frame.

    Parameters
    ----------
    path
        The file.
    file_index
        Index of the file in this run (part of every row's source).
    stats
        Statistics of the file, filled while reading; ``stats.format`` says which reader
        (``auto`` is resolved by :func:`detect_format`).
    column_map
        Column map for ``csv`` and ``parquet`` files; default: columns recognised by name
        (:func:`~ais_follow.ingest.readers.formats.positions_map_for`; the canonical schema
        maps as it is).
    assume_time_s
        Unix time in s for NMEA records with no time information.
    mode
        For CSV, the first of :data:`~ais_follow.ingest.readers.tabular.CSV_MODES` to try.
        A mode that fails before yielding anything passes on to the next by itself; after it
        has yielded, it raises :class:`RestartTolerant` and the caller must discard the
        file's chunks and call again with the exception's ``mode``.
    time_format
        For ``csv``, ``dma``, ``marinecadastre`` and ``parquet`` files, the format of text
        times (a strptime format, ``"iso"`` or an epoch unit,
        :func:`~ais_follow.ingest.readers.formats.check_time_format`), in place of the one
        of the column map or preset; ``None``: theirs.

    Yields
    ------
    pandas.DataFrame
        Report-frame chunks (see :mod:`ais_follow.ingest.readers.base`).
    """
    path = Path(path)
    fmt = stats.format
    if fmt == "auto":
        fmt = stats.format = detect_format(path)
    _note_archive_member(path, stats)
    if fmt == "nmea":
        yield from NmeaReader(path, file_index, stats, assume_time_s=assume_time_s)
    elif fmt in ("dma", "marinecadastre", "csv"):
        cmap = _preset(path, fmt, column_map)
        yield from _read_csv(path, cmap, file_index, stats, mode, time_format)
    elif fmt == "parquet":
        yield from iter_parquet(path, column_map, file_index, stats, time_format=time_format)
    else:
        raise ValueError(f"unknown format {fmt!r}; expected one of {FORMATS}")


def _note_archive_member(path: Path, stats: ReadStats) -> None:
    """Name in ``stats`` the file read from a ZIP archive (:func:`zip_member`)."""
    if compression_of(path) == "zip":
        stats.archive_member = zip_member(path).filename


def _read_csv(
    path: Path,
    cmap: ColumnMap | None,
    file_index: int,
    stats: ReadStats,
    mode: str,
    time_format: str | None = None,
) -> Iterator[pd.DataFrame]:
    """Read a CSV in ``mode``, passing on to the next mode while nothing was yielded."""
    while True:
        yielded = False
        try:
            chunks = iter_csv(path, cmap, file_index, stats, mode=mode, time_format=time_format)
            for chunk in chunks:
                yielded = True
                yield chunk
            return
        except RestartTolerant as restart:
            if yielded or restart.mode == mode:
                raise  # the caller discards this file's chunks and asks again
            stats.reset()
            mode = restart.mode


def read_static_file(
    path: str | Path,
    *,
    file_index: int,
    stats: ReadStats,
    column_map: ColumnMap | None = None,
    mode: str = "typed",
) -> Iterator[pd.DataFrame]:
    """Read a static table (CSV or Parquet) into report-frame chunks of static records.

    Parameters
    ----------
    path
        The table: a vessel id and static fields, optionally a time from which they hold.
    file_index
        Index of the file in this run.
    stats
        Statistics of the file (``format`` ``static_csv`` or ``static_parquet``).
    column_map
        A ``kind="static"`` map; default: columns recognised by name
        (:data:`~ais_follow.ingest.readers.formats.STATIC_ALIASES`).
    mode
        For a CSV, the first CSV mode to try, as in :func:`read_file` (a restart after
        chunks were yielded is the caller's to handle).

    Yields
    ------
    pandas.DataFrame
        Report-frame chunks, every row a static record.
    """
    path = Path(path)
    detected = detect_format(path)
    _note_archive_member(path, stats)
    if detected == "nmea":
        raise InputError(path, "a static table must be CSV or Parquet, not NMEA")
    if detected == "parquet":
        stats.format = "static_parquet"
        header = list(open_parquet(path).schema_arrow.names)
        cmap = column_map or static_map_for(header, str(path))
        yield from iter_parquet(path, cmap, file_index, stats)
        return
    stats.format = "static_csv"
    cmap = column_map or static_map_for(read_header(path).fields, str(path))
    yield from _read_csv(path, cmap, file_index, stats, mode)
