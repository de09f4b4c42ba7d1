"""What every AIS reader shares: the internal report frame and per-file read statistics.

A reader turns one file into chunks of the *report frame*: one row per decoded record, in SI
units, with the source file index and line (or row) number. Position records become track
rows; static records (NMEA types 5, 24, 19 and Inland type 8) carry only vessel data and are
joined to positions as of time by :mod:`ais_follow.ingest.cleaning`.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa

from ais_follow.ingest.alterations import ALTERED_DTYPE
from ais_follow.ingest.schema import (
    FLOAT_FIELDS,
    RECORD_POSITION,
    RECORD_STATIC,
    STATION_ATON,
    STATION_BASE,
    STATION_MOBILE,
    STATION_SAR_AIRCRAFT,
)

MAX_LISTED_BAD_LINES = 10
"""How many bad lines per file the report lists with their text (all are counted)."""

STATIONS = (STATION_MOBILE, STATION_BASE, STATION_ATON, STATION_SAR_AIRCRAFT)
RECORDS = (RECORD_POSITION, RECORD_STATIC)

REPORT_FRAME_COLUMNS: tuple[str, ...] = (
    "vessel_id",
    "time",
    *FLOAT_FIELDS,
    "station",
    "record",
    "altered",
    "file_index",
    "line",
)


@dataclass
class BadLine:
    """A line or row that could not be read.

    Parameters
    ----------
    file
        Path of the file.
    line
        1-based line (text) or row (table) number, if known.
    problem
        What is wrong with it.
    text
        The start of the offending text.
    """

    file: str
    line: int | None
    problem: str
    text: str

    def as_dict(self) -> dict[str, Any]:
        """Return the bad line as a JSON-ready dict."""
        return {"file": self.file, "line": self.line, "problem": self.problem, "text": self.text}


@dataclass
class ReadStats:
    """What reading one file found, beyond the rows it produced.

    Parameters
    ----------
    path
        The file read.
    format
        The format it was read as.

    ``columns`` is, for a table, the file's column read as each canonical field (empty for
    NMEA), so a report shows what a map or the recognised names made of the file;
    ``dialect``, for a CSV, its field separator, decimal mark and text encoding as read from it;
    ``archive_member``, for a ZIP archive, the file in it that was read (``None`` otherwise).
    """

    path: str
    format: str
    archive_member: str | None = None
    columns: dict[str, str] = field(default_factory=dict)
    dialect: dict[str, str] = field(default_factory=dict)
    lines: int = 0
    records: int = 0
    static_records: int = 0
    skipped: Counter[str] = field(default_factory=Counter)
    messages: Counter[str] = field(default_factory=Counter)
    time_sources: Counter[str] = field(default_factory=Counter)
    null_tokens: Counter[str] = field(default_factory=Counter)
    bad_line_count: int = 0
    bad_line_problems: Counter[str] = field(default_factory=Counter)
    bad_lines: list[BadLine] = field(default_factory=list)

    def reset(self) -> None:
        """Forget every count (the file is about to be read again from its start)."""
        fresh = ReadStats(self.path, self.format, self.archive_member)
        self.__dict__.update(fresh.__dict__)

    def bad(self, line: int | None, problem: str, text: str | bytes) -> None:
        """Count a bad line and keep the first few with their text."""
        self.bad_line_count += 1
        self.bad_line_problems[problem] += 1
        if len(self.bad_lines) < MAX_LISTED_BAD_LINES:
            if isinstance(text, bytes):
                text = text.decode("ascii", errors="replace")
            self.bad_lines.append(BadLine(self.path, line, problem, text[:200]))

    def as_dict(self) -> dict[str, Any]:
        """Return the statistics as a JSON-ready dict."""
        return {
            "path": self.path,
            "format": self.format,
            "archive_member": self.archive_member,
            "columns": dict(self.columns),
            "dialect": dict(self.dialect),
            "lines": self.lines,
            "records": self.records,
            "static_records": self.static_records,
            "skipped": dict(self.skipped),
            "messages": dict(sorted(self.messages.items())),
            "time_sources": dict(sorted(self.time_sources.items())),
            "null_tokens": dict(sorted(self.null_tokens.items())),
            "bad_lines": self.bad_line_count,
            "bad_line_problems": dict(self.bad_line_problems),
        }


def empty_report_frame() -> pd.DataFrame:
    """Return a report frame with no rows and the right dtypes."""
    return make_report_frame({}, 0)


def make_report_frame(columns: dict[str, Any], n_rows: int) -> pd.DataFrame:
    """Build a report frame from column arrays, filling absent columns with missing values.

    Parameters
    ----------
    columns
        Arrays by column name, each of length ``n_rows``. ``time`` is int64 nanoseconds since
        the Unix epoch (UTC) or datetime-like; ``NaT`` or ``numpy.iinfo(int64).min`` is missing.
        ``altered`` holds the flags of :mod:`ais_follow.ingest.alterations` (default: none).
    n_rows
        Number of rows.

    Returns
    -------
    pandas.DataFrame
        A frame with exactly :data:`REPORT_FRAME_COLUMNS`.
    """
    out: dict[str, Any] = {"vessel_id": _vessel_series(columns.get("vessel_id"), n_rows)}
    if "time" in columns:
        out["time"] = pd.to_datetime(columns["time"], utc=True)
    else:
        out["time"] = pd.to_datetime(np.full(n_rows, np.datetime64("NaT", "ns")), utc=True)
    for name in FLOAT_FIELDS:
        values = columns.get(name)
        out[name] = (
            np.asarray(values, dtype=np.float64) if values is not None else np.full(n_rows, np.nan)
        )
    out["station"] = _categories(columns.get("station"), STATIONS, n_rows)
    out["record"] = _categories(columns.get("record"), RECORDS, n_rows)
    altered = columns.get("altered")
    out["altered"] = (
        np.zeros(n_rows, dtype=ALTERED_DTYPE)
        if altered is None
        else np.asarray(altered, dtype=ALTERED_DTYPE)
    )
    out["file_index"] = np.asarray(columns.get("file_index", np.zeros(n_rows)), dtype=np.int32)
    out["line"] = np.asarray(columns.get("line", np.arange(1, n_rows + 1)), dtype=np.int64)
    return pd.DataFrame(out)


def _categories(values: Any, categories: tuple[str, ...], n_rows: int) -> pd.Categorical:
    """A categorical column; ``None`` gives the first category for every row."""
    if values is None:
        return pd.Categorical.from_codes(np.zeros(n_rows, dtype=np.int8), categories=categories)
    return pd.Categorical(values, categories=categories)


def _vessel_series(values: Any, n_rows: int) -> pd.Series:
    """Vessel ids as an Arrow-backed text column (cheap to sort, hash and write)."""
    if values is None:
        values = pa.nulls(n_rows, type=pa.string())
    elif isinstance(values, pa.ChunkedArray):
        values = values.combine_chunks() if values.num_chunks != 1 else values.chunk(0)
    elif not isinstance(values, pa.Array):
        values = pa.array(list(values), type=pa.string(), from_pandas=True)
    return pd.Series(pd.arrays.ArrowStringArray(values.cast(pa.string())))
