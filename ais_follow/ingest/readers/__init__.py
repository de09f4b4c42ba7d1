"""AIS input: read NMEA, DMA and MarineCadastre CSV, and any CSV or Parquet with a column map.

Use :func:`read_file` for one file; :mod:`ais_follow.ingest.job` runs the whole ingest.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pandas as pd

from ais_follow.ingest.readers.base import REPORT_FRAME_COLUMNS, BadLine, ReadStats
from ais_follow.ingest.readers.detect import FORMATS, detect_format
from ais_follow.ingest.readers.formats import (
    CANONICAL,
    DMA,
    MARINECADASTRE,
    ColumnMap,
    load_column_map,
)
from ais_follow.ingest.readers.nmea import NmeaReader
from ais_follow.ingest.readers.tabular import RestartTolerant, iter_csv, iter_parquet

__all__ = [
    "FORMATS",
    "REPORT_FRAME_COLUMNS",
    "BadLine",
    "ColumnMap",
    "ReadStats",
    "RestartTolerant",
    "detect_format",
    "load_column_map",
    "read_file",
]

PRESETS: dict[str, ColumnMap] = {"dma": DMA, "marinecadastre": MARINECADASTRE}


def read_file(
    path: str | Path,
    *,
    file_index: int,
    stats: ReadStats,
    column_map: ColumnMap | None = None,
    assume_time_s: float | None = None,
    tolerant: bool = False,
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
        Column map for ``csv`` and ``parquet`` files; default: the canonical schema.
    assume_time_s
        Unix time in s for NMEA records with no time information.
    tolerant
        For CSV: read line by line. Otherwise the fast path is tried first and, when it meets
        a row it cannot place before yielding anything, this falls back to line by line by
        itself; after it has yielded, it raises :class:`RestartTolerant` and the caller must
        discard the file's chunks and call again with ``tolerant=True``.

    Yields
    ------
    pandas.DataFrame
        Report-frame chunks (see :mod:`ais_follow.ingest.readers.base`).
    """
    path = Path(path)
    fmt = stats.format
    if fmt == "auto":
        fmt = stats.format = detect_format(path)
    if fmt == "nmea":
        yield from NmeaReader(path, file_index, stats, assume_time_s=assume_time_s)
    elif fmt in ("dma", "marinecadastre", "csv"):
        cmap = PRESETS.get(fmt) or column_map or CANONICAL
        yielded = False
        try:
            for chunk in iter_csv(path, cmap, file_index, stats, tolerant=tolerant):
                yielded = True
                yield chunk
        except RestartTolerant:
            if yielded:
                raise  # the caller must discard this file's chunks and ask again, tolerant
            stats.reset()
            yield from iter_csv(path, cmap, file_index, stats, tolerant=True)
    elif fmt == "parquet":
        yield from iter_parquet(path, column_map or CANONICAL, file_index, stats)
    else:
        raise ValueError(f"unknown format {fmt!r}; expected one of {FORMATS}")
