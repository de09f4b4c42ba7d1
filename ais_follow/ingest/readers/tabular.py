"""CSV and Parquet AIS readers (DMA, MarineCadastre, the canonical schema, any column map).

A CSV is read in the first of three modes (:data:`CSV_MODES`) that can read it: pyarrow with
typed columns (fast); pyarrow with every mapped column as text, converted column-wise, so that
null tokens are counted and a value that does not parse is found with its row number and
reported instead of failing the whole file; and Python's csv module line by line, for rows
with the wrong number of fields (pyarrow's streaming reader cannot say where the row was),
bytes that are not UTF-8 and oversized fields. Comment and blank lines before the header are
skipped and counted.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Iterator
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.csv as pa_csv
import pyarrow.parquet as pq

from ais_follow.errors import InputError
from ais_follow.ingest.alterations import bit
from ais_follow.ingest.readers.base import ReadStats, make_report_frame
from ais_follow.ingest.readers.compression import (
    DECOMPRESSION_ERRORS,
    arrow_stream,
    compression_of,
    decompression_failed,
    line_count_and_trailing_blanks,
    open_binary,
    text_encoding_of,
)
from ais_follow.ingest.readers.detect import CsvHeader, locate_header
from ais_follow.ingest.readers.formats import (
    EPOCH_UNIT_NS,
    EPOCH_UNITS,
    EPOCH_WINDOW_S,
    OPTIONAL_NUMERIC,
    TEXT_FIELDS,
    UNIT_NS,
    ColumnMap,
    positions_map_for,
    with_time_format,
)
from ais_follow.ingest.schema import KNOT_MS, RECORD_STATIC, STATION_MOBILE
from ais_follow.interop.geoparquet import geo_metadata, points_lon_lat, primary_column

CSV_BLOCK_BYTES = 16 << 20
WHOLE_FILE_BYTES = 256 << 20
"""CSV files up to this size are parsed in one multi-threaded read; larger ones are streamed."""
FAST_CHUNK_ROWS = 1_000_000
TOLERANT_CHUNK_ROWS = 200_000


CSV_MODES = ("typed", "text", "lines")
"""How a CSV is read, fastest first: pyarrow with typed columns; pyarrow with every mapped
column as text (null tokens, values to count); Python's csv module line by line (rows with
the wrong number of fields, undecodable bytes, huge fields)."""

NULL_TOKENS: tuple[str, ...] = ("none", "null", "nan", "n/a", "na", "#n/a")
"""Text read as a missing value (compared lower-cased, without surrounding blanks)."""

NS_RANGE_S = (-9_223_372_036.0, 9_223_372_036.0)
"""Times representable as int64 nanoseconds (1677-09-21 to 2262-04-11), s since the epoch."""

_NUMERIC_TEXT = r"^\s*[-+]?\d+(\.\d*)?([eE][-+]?\d+)?\s*$"


class RestartTolerant(Exception):  # noqa: N818 - a control-flow signal, not an error
    """A CSV mode met what it cannot read; read the file again in ``mode``.

    Parameters
    ----------
    mode
        The next mode of :data:`CSV_MODES`.
    reason
        What the previous mode met.
    """

    def __init__(self, mode: str, reason: str = "") -> None:
        super().__init__(reason)
        self.mode = mode


def next_mode(mode: str) -> str:
    """The CSV mode after ``mode``."""
    return CSV_MODES[min(CSV_MODES.index(mode) + 1, len(CSV_MODES) - 1)]


def _present_columns(path: Path, header: list[str], cmap: ColumnMap) -> dict[str, str]:
    """Mapped columns present in ``header``; raise naming the required ones that are missing."""
    missing = [f"{cmap.columns[c]!r} ({c})" for c in cmap.required if cmap.columns[c] not in header]
    if missing:
        raise InputError(
            path,
            f"missing required column(s) {', '.join(missing)} for format {cmap.name!r}; "
            f"columns found: {header[:30]}",
        )
    return {canon: col for canon, col in cmap.columns.items() if col in header}


def _is_text(values: pa.ChunkedArray) -> bool:
    return pa.types.is_string(values.type) or pa.types.is_large_string(values.type)


def strip_null_tokens(values: pa.ChunkedArray) -> tuple[pa.ChunkedArray, np.ndarray]:
    """Trim text values and make :data:`NULL_TOKENS` and empty text missing.

    Parameters
    ----------
    values
        A column; anything but text is returned as it is.

    Returns
    -------
    values : pyarrow.ChunkedArray
        The column with null tokens as nulls.
    tokens : numpy.ndarray
        Mask of the values that were a null token (not those that were empty).
    """
    n_rows = len(values)
    if not _is_text(values):
        return values, np.zeros(n_rows, dtype=bool)
    trimmed = pc.utf8_trim_whitespace(values)
    is_token = pc.fill_null(pc.is_in(pc.utf8_lower(trimmed), pa.array(NULL_TOKENS)), False)
    is_empty = pc.fill_null(pc.equal(trimmed, ""), False)
    cleaned = pc.if_else(pc.or_(is_token, is_empty), pa.scalar(None, trimmed.type), trimmed)
    return cleaned, np.asarray(is_token, dtype=bool)


def _parse_failures(original: pa.ChunkedArray | pa.Array, parsed: Any) -> np.ndarray:
    """Rows where a non-null input became null when parsed."""
    had_value = np.asarray(pc.is_valid(original))
    got_value = ~np.asarray(pd.isna(parsed))
    return had_value & ~got_value


def _to_float(
    values: pa.ChunkedArray, decimal_comma: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """Convert a column to float64; return (values with NaN for missing, parse-failure mask).

    With ``decimal_comma`` a text column's commas are read as decimal points.
    """
    if pa.types.is_integer(values.type) or pa.types.is_floating(values.type):
        # beyond 2**53 an integer is the nearest float (an unsafe cast), not an error
        floats = values.cast(pa.float64(), safe=False).to_numpy(zero_copy_only=False)
        return np.asarray(floats, dtype=float), np.zeros(len(floats), dtype=bool)
    if decimal_comma:
        values = pc.replace_substring(values, ",", ".")
    try:
        floats = values.cast(pa.float64()).to_numpy(zero_copy_only=False)
        return np.asarray(floats, dtype=float), np.zeros(len(floats), dtype=bool)
    except (pa.ArrowInvalid, pa.ArrowNotImplementedError):
        text = pd.Series(values.to_numpy(zero_copy_only=False), dtype=object)
        floats = pd.to_numeric(text.str.strip(), errors="coerce").to_numpy(dtype=float)
        return floats, _parse_failures(values, floats)


@dataclass
class TimeColumn:
    """A time column converted: int64 ns (``NAT`` where missing) and its failures.

    Parameters
    ----------
    ns
        Nanoseconds since the epoch, UTC; int64 min where missing or failed.
    unparseable
        Rows whose value is not a time in the declared format.
    out_of_range
        Rows whose time lies outside 1677 to 2262 (int64 nanoseconds).
    inferred_unit
        ``epoch_s``, ``epoch_ms``, ``epoch_us`` or ``epoch_ns`` where a numeric column without
        a declared unit was read so by its values' magnitude (:func:`epoch_unit_by_magnitude`),
        else ``None``.
    """

    ns: np.ndarray
    unparseable: np.ndarray
    out_of_range: np.ndarray
    inferred_unit: str | None = None


NAT = np.iinfo(np.int64).min


def _scaled_to_ns(counts: np.ndarray, valid: np.ndarray, unit_ns: int) -> TimeColumn:
    """Integer counts of ``unit_ns`` nanoseconds as ns, those beyond int64 ns out of range."""
    limit = np.iinfo(np.int64).max // unit_ns
    in_range = valid & (np.abs(counts) <= limit)
    ns = np.where(in_range, counts * unit_ns, NAT)
    return TimeColumn(ns, np.zeros(len(ns), dtype=bool), valid & ~in_range)


def _seconds_to_ns(seconds: np.ndarray, failed: np.ndarray) -> TimeColumn:
    valid = ~np.isnan(seconds)
    finite = np.isfinite(seconds)
    low, high = NS_RANGE_S
    in_range = finite & (seconds > low) & (seconds < high)
    ns = np.full(len(seconds), NAT, dtype=np.int64)
    ns[in_range] = np.round(seconds[in_range] * 1e9).astype(np.int64)
    return TimeColumn(ns, failed, valid & ~in_range)


MAGNITUDE_UNITS = ("epoch_s", "epoch_ms", "epoch_us", "epoch_ns")
"""The units :func:`epoch_unit_by_magnitude` tells apart."""


_DECLARE_UNIT = (
    "set [units] time = 'epoch_s', 'epoch_ms', 'epoch_us' or 'epoch_ns' in a --columns map"
)
"""What an error about a time column's unit asks for."""


def _by_magnitude(unit: str) -> str:
    """The ``time_sources`` key of the rows whose time was read in ``unit`` by magnitude."""
    return f"{unit}_by_magnitude"


def epoch_unit_by_magnitude(numbers: np.ndarray, path: str, column: str, kind: str) -> str | None:
    """The epoch unit of a numeric time column without a declared one, by its magnitude.

    ``epoch_s`` where every finite value lies in :data:`EPOCH_WINDOW_S` (2000 to 2100 in
    seconds), ``epoch_ms``, ``epoch_us`` or ``epoch_ns`` where every one lies in it times
    1e3, 1e6 or 1e9; the windows do not overlap, so no value could be read two ways. ``None``
    for a column without a finite value (its times are missing whatever the unit).

    Parameters
    ----------
    numbers
        The column's values as floats (NaN where missing).
    path, column
        The file and the column's name in it, for the error.
    kind
        What the column holds (``numbers (int64)``, ``bare numbers``), for the error.

    Raises
    ------
    InputError
        Where the values lie in neither window, or some in one and some in the other: the
        error names the file, the column and the values' range, and asks for a declared unit.
    """
    finite = numbers[np.isfinite(numbers)]
    if finite.size == 0:
        return None
    low_s, high_s = EPOCH_WINDOW_S
    for unit in MAGNITUDE_UNITS:
        per_second = 1.0 / EPOCH_UNITS[unit]
        if bool(((finite >= low_s * per_second) & (finite < high_s * per_second)).all()):
            return unit
    raise InputError(
        path,
        f"time column {column!r} holds {kind} from {finite.min():.15g} to {finite.max():.15g},"
        " not all epoch seconds, milliseconds, microseconds or nanoseconds of 2000 to 2100,"
        f" and the column map declares no unit; {_DECLARE_UNIT} (seconds read as nanoseconds"
        " would land in 1970)",
        field=column,
    )


def _check_one_inferred_unit(stats: ReadStats, unit: str, column: str, first_line: int) -> None:
    """Refuse a chunk whose times' unit, found by magnitude, is not the file's earlier one.

    Each chunk finds its unit by itself (:func:`epoch_unit_by_magnitude`); a file whose
    chunks disagree mixes seconds and milliseconds, which no chunking should let through.
    """
    earlier = {other for other in MAGNITUDE_UNITS if stats.time_sources[_by_magnitude(other)]}
    if earlier and earlier != {unit}:
        raise InputError(
            stats.path,
            f"time column {column!r} holds {unit} by its magnitude from here on, "
            f"{' and '.join(sorted(earlier))} before; {_DECLARE_UNIT}",
            line=first_line,
            field=column,
        )


def _epoch_by_magnitude(
    numbers: np.ndarray,
    failed: np.ndarray,
    path: str,
    column: str,
    kind: str,
    integers: pa.ChunkedArray | None = None,
) -> TimeColumn:
    """Numbers of an undeclared epoch unit as times, the unit found by their magnitude.

    ``integers`` (the column, where it holds integers) is converted exactly in that unit.
    """
    unit = epoch_unit_by_magnitude(numbers, path, column, kind)
    if integers is not None and unit is not None:
        times = _integer_counts_to_ns(integers, EPOCH_UNIT_NS[unit])
    else:
        scale_s = EPOCH_UNITS[unit] if unit is not None else 1.0  # no finite value: any scale
        times = _seconds_to_ns(numbers * scale_s, failed)
    times.inferred_unit = unit
    return times


def _integer_counts_to_ns(values: pa.ChunkedArray, unit_ns: int) -> TimeColumn:
    """An integer (or timestamp) column of counts of ``unit_ns`` ns as times, exactly."""
    counts = pc.fill_null(values.cast(pa.int64()), 0).to_numpy(zero_copy_only=False)
    valid = np.asarray(pc.is_valid(values), dtype=bool)
    return _scaled_to_ns(np.asarray(counts, np.int64), valid, unit_ns)


_ZONE_NAME = r"(?i)\s*(?:UTC|GMT)\s*$"
"""A zone name after an ISO time (``2024-06-03 09:00:00 GMT``, as AISHub writes): UTC."""


DOTTED_DATES = (
    (r"^\s*\d{1,2}\.\d{1,2}\.\d{4}[ T]\d{1,2}:\d{2}:\d{2}\s*$", "%d.%m.%Y %H:%M:%S"),
    (r"^\s*\d{1,2}\.\d{1,2}\.\d{4}[ T]\d{1,2}:\d{2}\s*$", "%d.%m.%Y %H:%M"),
)
"""Day-first dotted times (``03.06.2024 09:00:00``, as German exports write them; a dotted
date is never month-first), read as UTC where ISO 8601 fails."""


def _with_dotted_dates(text: pd.Series, parsed: pd.Series) -> pd.Series:
    """``parsed`` (UTC) with the values ISO 8601 missed read as :data:`DOTTED_DATES`."""
    missed = parsed.isna()
    if not missed.any():
        return parsed
    candidates = text[missed & text.notna()]  # only what ISO 8601 missed is looked at again
    if candidates.empty:
        return parsed
    parsed = parsed.astype("datetime64[ns, UTC]")
    for pattern, time_format in DOTTED_DATES:
        rows = candidates.index[candidates.str.match(pattern, na=False).astype(bool)]
        if len(rows):
            day_first = pd.to_datetime(
                candidates[rows].str.strip().str.replace("T", " "),
                utc=True,
                format=time_format,
                errors="coerce",
            )
            parsed[rows] = day_first.astype("datetime64[ns, UTC]")
    return parsed


def to_time_ns(values: pa.ChunkedArray, cmap: ColumnMap, column: str, path: str) -> TimeColumn:
    """Convert a time column to int64 ns UTC.

    ISO 8601 text (``T`` or a space; ``Z``, an offset, a trailing ``UTC`` or ``GMT``, or no
    zone, taken as UTC) or day-first dotted text (:data:`DOTTED_DATES`, UTC), timestamps, or
    numbers in a declared epoch unit or, without one, in the unit their magnitude tells
    (:func:`epoch_unit_by_magnitude`; ``inferred_unit`` says which).

    Parameters
    ----------
    values
        The column (text, timestamps or numbers), null tokens already removed.
    cmap
        The column map (its time format and unit).
    column
        The column's name in the file, for errors.
    path
        The file, for errors.

    Returns
    -------
    TimeColumn
        The times and their failures.

    Raises
    ------
    InputError
        For numbers (or a text column of nothing but numbers) without a declared epoch unit
        whose magnitude does not tell it (:func:`epoch_unit_by_magnitude`).
    """
    n_rows = len(values)
    unit_s = cmap.epoch_unit_s
    if pa.types.is_timestamp(values.type):
        return _integer_counts_to_ns(values, UNIT_NS[values.type.unit])
    if pa.types.is_integer(values.type) or pa.types.is_floating(values.type):
        integers = values if pa.types.is_integer(values.type) else None
        if integers is not None and unit_s is not None:
            return _integer_counts_to_ns(integers, EPOCH_UNIT_NS[cmap.time_format])
        seconds, failed = _to_float(values)
        if unit_s is None:
            kind = f"numbers ({values.type})"
            return _epoch_by_magnitude(seconds, failed, path, column, kind, integers)
        return _seconds_to_ns(seconds * unit_s, failed)
    if unit_s is not None:
        seconds, failed = _to_float(values, cmap.decimal_comma)
        return _seconds_to_ns(seconds * unit_s, failed)
    if cmap.time_format == "iso":
        try:
            naive = values.cast(pa.timestamp("ns"))
            ns = np.asarray(pc.fill_null(naive.cast(pa.int64()), NAT).to_numpy(), np.int64)
            return TimeColumn(ns, np.zeros(n_rows, bool), np.zeros(n_rows, bool))
        except (pa.ArrowInvalid, pa.ArrowNotImplementedError):
            pass
        text = pd.Series(values.to_numpy(zero_copy_only=False), dtype=object)
        text = text.str.replace(_ZONE_NAME, "Z", regex=True).where(text.notna(), text)
        parsed = pd.to_datetime(text, utc=True, format="ISO8601", errors="coerce")
        parsed = _with_dotted_dates(text, parsed)
        failed = _parse_failures(values, parsed)
        all_failed = failed.any() and failed.sum() == np.asarray(pc.is_valid(values)).sum()
        if all_failed and text[failed].astype(str).str.match(_NUMERIC_TEXT).all():
            numbers, bad = _to_float(values, cmap.decimal_comma)
            return _epoch_by_magnitude(numbers, bad, path, column, "bare numbers")
        index = pd.DatetimeIndex(parsed)
        unit_ns = UNIT_NS[index.unit]
        counts = np.asarray(index.asi8, dtype=np.int64)
        result = _scaled_to_ns(counts, ~np.asarray(pd.isna(parsed)), unit_ns)
        result.unparseable = failed
        return result
    parsed = pc.strptime(values, format=cmap.time_format, unit="s", error_is_null=True)
    failed = np.asarray(pc.is_valid(values)) & ~np.asarray(pc.is_valid(parsed))
    counts = np.asarray(pc.fill_null(parsed.cast(pa.int64()), 0).to_numpy(), np.int64)
    result = _scaled_to_ns(counts, np.asarray(pc.is_valid(parsed), dtype=bool), UNIT_NS["s"])
    result.unparseable = failed
    return result


@dataclass
class VesselIds:
    """Vessel ids as text, with the rows whose id cannot be one.

    Parameters
    ----------
    ids
        An Arrow string array (text and integer ids), or an object array of str (float
        and bytes ids); missing as null or ``None``.
    bad
        Rows with an id that is not an integer (numeric ids) or not UTF-8 (bytes).
    problem
        What ``bad`` means, in words.
    """

    ids: np.ndarray | pa.Array
    bad: np.ndarray
    problem: str = ""


INTEGRAL_TEXT_ID = r"^([0-9]+)\.0*$"
"""A numeric id written as a float (``211234567.0``: a column that went through floats on its
way out, as pandas writes an integer column with a missing value); read as its digits."""

EXPONENT_TEXT_ID = r"^[+-]?[0-9]+(\.[0-9]*)?[eE][+-]?[0-9]+$"
"""A numeric id in scientific notation (``2.11E+08``, as spreadsheets show long numbers): the
digits it rounded away are not in the file, so such a row is bad, not guessed."""


def to_vessel_id(values: pa.ChunkedArray) -> VesselIds:
    """Vessel ids as text.

    Integral numbers (MMSIs read as floats) lose their ``.0``, whether the column holds floats
    or text (:data:`INTEGRAL_TEXT_ID`), so one vessel has one id in every format. A float id
    that is not finite, not integral or beyond 2**53 (where floats stop holding integers
    exactly) is bad, as are a text id in scientific notation (:data:`EXPONENT_TEXT_ID`) and
    bytes that are not UTF-8. Missing (NaN, null, null token) stays missing.

    Parameters
    ----------
    values
        The id column (text, integers, floats or bytes).

    Returns
    -------
    VesselIds
        The ids and the bad rows.
    """
    n_rows = len(values)
    no_bad = np.zeros(n_rows, dtype=bool)
    if pa.types.is_floating(values.type):
        floats = np.asarray(values.to_numpy(zero_copy_only=False), dtype=float)
        missing = np.isnan(floats)
        ok = np.isfinite(floats) & (np.abs(floats) < 2.0**53) & (floats == np.round(floats))
        ids = np.full(n_rows, None, dtype=object)
        ids[ok] = floats[ok].astype(np.int64).astype(str)
        return VesselIds(ids, ~ok & ~missing, "vessel id is not an integer")
    if pa.types.is_binary(values.type) or pa.types.is_large_binary(values.type):
        raw = values.to_numpy(zero_copy_only=False)
        ids = np.full(n_rows, None, dtype=object)
        bad = no_bad.copy()
        for index, item in enumerate(raw):
            if item is None:
                continue
            try:
                ids[index] = item.decode("utf-8").strip() or None
            except UnicodeDecodeError:
                bad[index] = True
        return VesselIds(ids, bad, "vessel id is not UTF-8 text")
    text = values.cast(pa.string())
    text = text.combine_chunks() if isinstance(text, pa.ChunkedArray) else text
    plain = pa.types.is_integer(values.type) or pc.all(pc.ascii_is_decimal(text)).as_py()
    if plain is not False:  # digits only (as MMSIs are), or no id at all: nothing to read
        return VesselIds(text, no_bad)
    if pc.any(pc.match_substring_regex(text, INTEGRAL_TEXT_ID)).as_py():
        text = pc.replace_substring_regex(text, pattern=INTEGRAL_TEXT_ID, replacement=r"\1")
    exponent = pc.fill_null(pc.match_substring_regex(text, EXPONENT_TEXT_ID), False)
    bad = np.asarray(exponent, dtype=bool)
    return VesselIds(text, bad, "vessel id is in scientific notation (its digits are lost)")


def _not_digits(ids: np.ndarray | pa.Array) -> np.ndarray:
    """Rows whose id is present and not all ASCII digits 0-9 (an MMSI is nine of them)."""
    if isinstance(ids, pa.Array):
        digits = pc.fill_null(pc.ascii_is_decimal(ids), True)  # missing is not 'not digits'
        return ~np.asarray(digits, dtype=bool)
    text = pd.Series(ids, dtype=object)
    present = text.notna().to_numpy(dtype=bool)
    digits = np.array([v.isascii() and v.isdigit() for v in text[present].astype(str)], dtype=bool)
    out = np.zeros(len(text), dtype=bool)
    out[present] = ~digits
    return out


def _lookup(values: pa.ChunkedArray, table: dict[str, Any], default: Any) -> np.ndarray:
    """Map lower-cased text through ``table``; unknown and missing values get ``default``."""
    text = pd.Series(values.cast(pa.string()).to_numpy(zero_copy_only=False), dtype=object)
    return text.str.strip().str.lower().map(table).fillna(default).to_numpy(dtype=object)


class _Failures:
    """Rows that failed conversion, each with the first column and problem that failed."""

    def __init__(self, n_rows: int) -> None:
        self.mask = np.zeros(n_rows, dtype=bool)
        self.column = np.full(n_rows, "", dtype=object)
        self.problem = np.full(n_rows, "", dtype=object)

    def note(self, mask: np.ndarray, column: str, problem: str) -> None:
        new = mask & ~self.mask
        self.column[new] = column
        self.problem[new] = problem
        self.mask |= mask

    def report(self, table: pa.Table, row_numbers: np.ndarray, stats: ReadStats) -> None:
        """Count and list every failed row as a bad line with its value."""
        for index in np.flatnonzero(self.mask):
            column = self.column[index]
            value = table[column][int(index)].as_py()
            text = value if isinstance(value, str | bytes) else repr(value)
            problem = f"{self.problem[index]} in column {column!r}"
            stats.bad(int(row_numbers[index]), problem, text)


def _without_null_tokens(
    table: pa.Table, present: dict[str, str], cmap: ColumnMap, stats: ReadStats
) -> tuple[dict[str, pa.ChunkedArray], np.ndarray]:
    """Mapped columns by canonical name with null tokens as nulls, and the rows' flags.

    Null tokens are counted per column in ``stats.null_tokens``; in optional columns they
    flag the row as altered (``null_token``); in required ones the row is dropped later for
    the missing value.
    """
    altered = np.zeros(table.num_rows, dtype=np.uint32)
    columns: dict[str, pa.ChunkedArray] = {}
    for canon, column in present.items():
        cleaned, tokens = strip_null_tokens(table[column])
        columns[canon] = cleaned
        if tokens.any():
            stats.null_tokens[column] += int(tokens.sum())
            if canon not in cmap.required:
                altered[tokens] |= bit("null_token")
    return columns, altered


def _repeated_header(table: pa.Table, present: dict[str, str], cmap: ColumnMap) -> np.ndarray:
    """Rows whose required text columns each hold their own column's name: the header again.

    ``cat day1.csv day2.csv`` repeats the header inside the data. Such a row is skipped and
    counted (``skipped.repeated_header``), not reported as a bad line of unparseable values.
    """
    names = [present[canon] for canon in cmap.required]
    text = all(  # typed columns (or lat, lon from a GeoParquet geometry) hold no header's text
        name in table.column_names
        and (pa.types.is_string(table[name].type) or pa.types.is_large_string(table[name].type))
        for name in names
    )
    repeated = np.full(table.num_rows, text)
    for name in names if text else ():
        same = pc.equal(pc.utf8_trim_whitespace(table[name]), name.strip())
        repeated &= np.asarray(pc.fill_null(same, False), dtype=bool)
    return repeated


def convert_table(
    table: pa.Table,
    present: dict[str, str],
    cmap: ColumnMap,
    row_numbers: np.ndarray,
    file_index: int,
    stats: ReadStats,
) -> pd.DataFrame:
    """Convert one chunk of mapped source columns into a report frame.

    Parameters
    ----------
    table
        Source columns (named as in the file) of one chunk.
    present
        Canonical name -> source column, for the columns the file has.
    cmap
        The column map (units, time format, lookup tables, kind).
    row_numbers
        Line (CSV) or row (Parquet) number of each row, 1-based.
    file_index
        Index of the file in this run.
    stats
        Statistics of the file; rows with a value that does not parse (or a time beyond
        int64 nanoseconds, or an id that cannot be one) are counted and listed there as bad
        lines and left out of the frame; null tokens are counted by column, and the rows whose
        time was read in a unit found by its magnitude in ``time_sources``
        (``epoch_s_by_magnitude``, ``epoch_ms_by_magnitude``).

    Returns
    -------
    pandas.DataFrame
        The report frame of the rows that parsed; ``record`` is ``static`` for a static map.
    """
    repeated = _repeated_header(table, present, cmap)
    if repeated.any():  # files joined with each one's header: a header is no bad line
        stats.skipped["repeated_header"] += int(repeated.sum())
        table, row_numbers = table.filter(pa.array(~repeated)), row_numbers[~repeated]
    n_rows = table.num_rows
    failures = _Failures(n_rows)
    columns, altered = _without_null_tokens(table, present, cmap, stats)
    vessel = to_vessel_id(columns["vessel_id"])
    failures.note(vessel.bad, present["vessel_id"], vessel.problem)
    if cmap.numeric_ids:
        failures.note(_not_digits(vessel.ids), present["vessel_id"], "MMSI is not a number")
    out: dict[str, Any] = {"vessel_id": vessel.ids}
    times = None
    if "time" in columns:
        times = _read_times(columns["time"], present["time"], cmap, stats, row_numbers)
        failures.note(times.unparseable, present["time"], "unparseable time")
        failures.note(times.out_of_range, present["time"], "time outside 1677 to 2262")
        out["time"] = times.ns.view("datetime64[ns]")
    for canon in ("lat", "lon", *OPTIONAL_NUMERIC):
        if canon not in columns:
            continue
        values, bad = _to_float(columns[canon], cmap.decimal_comma)
        failures.note(bad, present[canon], "unparseable number")
        out["sog_ms" if canon == "sog" else canon] = values
    if "sog_ms" in out and cmap.sog_unit == "kn":
        out["sog_ms"] = out["sog_ms"] * KNOT_MS
    if "station" in columns:
        out["station"] = _lookup(columns["station"], cmap.station_values, STATION_MOBILE)
    if "ship_type_name" in columns and "ship_type" not in columns:
        codes = _lookup(columns["ship_type_name"], cmap.ship_type_names, np.nan)
        out["ship_type"] = codes.astype(float)
    if cmap.kind == "static":
        out["record"] = np.full(n_rows, RECORD_STATIC, dtype=object)
    out["altered"] = altered
    out["file_index"] = np.full(n_rows, file_index)
    out["line"] = row_numbers
    frame = make_report_frame(out, n_rows)
    if failures.mask.any():
        failures.report(table, row_numbers, stats)
        frame = frame.loc[~failures.mask].reset_index(drop=True)
    if cmap.kind == "static":
        stats.static_records += len(frame)
    else:
        stats.records += len(frame)
    _count_read_by_magnitude(stats, times, frame)
    return frame


def _count_read_by_magnitude(
    stats: ReadStats, times: TimeColumn | None, frame: pd.DataFrame
) -> None:
    """Count in ``time_sources`` the rows kept whose time was read in a unit by magnitude."""
    if times is None or times.inferred_unit is None:
        return
    read = int(frame["time"].notna().sum())
    if read:  # a chunk whose rows all failed leaves no zero count behind
        stats.time_sources[_by_magnitude(times.inferred_unit)] += read


def _read_times(
    values: pa.ChunkedArray,
    column: str,
    cmap: ColumnMap,
    stats: ReadStats,
    row_numbers: np.ndarray,
) -> TimeColumn:
    """:func:`to_time_ns` of a chunk, its unit (where found by magnitude) the file's so far."""
    times = to_time_ns(values, cmap, column, stats.path)
    if times.inferred_unit is not None:
        _check_one_inferred_unit(stats, times.inferred_unit, column, int(row_numbers[0]))
    return times


def read_header(path: Path) -> CsvHeader:
    """Find a CSV file's header past comment and blank lines (see :func:`locate_header`)."""
    try:
        with open_binary(path) as handle:
            head = handle.read(1 << 16)
    except DECOMPRESSION_ERRORS as exc:
        raise decompression_failed(path, exc) from exc
    found = locate_header(head)
    if found is None:
        raise InputError(path, "empty file or no header line", line=1)
    if any("\x00" in name for name in found.fields):
        raise InputError(
            path,
            "NUL bytes in the header: UTF-16 text without its byte-order mark, or not text;"
            " save it as UTF-8 (or as UTF-16 with its mark, as spreadsheets write it)",
            line=found.line,
        )
    return found


def iter_csv(
    path: Path,
    cmap: ColumnMap | None,
    file_index: int,
    stats: ReadStats,
    *,
    mode: str = "typed",
    time_format: str | None = None,
) -> Iterator[pd.DataFrame]:
    """Read a CSV file in chunks into report frames.

    Parameters
    ----------
    path
        The CSV file (gzip, bzip2, xz and Zstandard recognised by content).
    cmap
        The column map (``None``: columns recognised by name from the header,
        :func:`~ais_follow.ingest.readers.formats.positions_map_for`).
    file_index
        Index of the file in this run.
    stats
        Statistics of the file, filled while reading. Comment and blank lines before the
        header are counted under ``skipped``.
    mode
        One of :data:`CSV_MODES`. The two pyarrow modes raise :class:`RestartTolerant` with
        the next mode when they meet what they cannot read.
    time_format
        Format of the times, in place of the map's (``None``: the map's).

    Yields
    ------
    pandas.DataFrame
        Report-frame chunks.
    """
    header = read_header(path)
    if cmap is None:
        cmap = positions_map_for(header.fields, str(path))
    cmap = with_time_format(cmap, time_format)
    present = _present_columns(path, header.fields, cmap)
    stats.columns = dict(present)
    stats.dialect = {
        "delimiter": header.delimiter,
        "decimal": "," if header.decimal_comma else ".",
        "encoding": text_encoding_of(path) or "utf-8",
    }
    if header.decimal_comma:
        cmap = replace(cmap, decimal_comma=True)
    if header.comments:
        stats.skipped["comment"] += header.comments
    if header.blanks:
        stats.skipped["blank"] += header.blanks
    if mode == "lines":
        yield from _iter_csv_lines(path, header, present, cmap, file_index, stats)
        return
    yield from _iter_csv_arrow(path, header, present, cmap, file_index, stats, mode == "typed")


def _column_types(present: dict[str, str], cmap: ColumnMap, typed: bool) -> dict[str, Any]:
    """Arrow types to parse each mapped column as, straight from the CSV text."""
    types: dict[str, pa.DataType] = {}
    for canon, column in present.items():
        if not typed or canon in ("vessel_id", *TEXT_FIELDS):
            types[column] = pa.string()
        elif canon == "time":
            types[column] = pa.float64() if cmap.epoch_unit_s else pa.timestamp("ns")
        else:
            types[column] = pa.float64()
    return types


def _iter_csv_arrow(
    path: Path,
    header: CsvHeader,
    present: dict[str, str],
    cmap: ColumnMap,
    file_index: int,
    stats: ReadStats,
    typed: bool,
) -> Iterator[pd.DataFrame]:
    """Parse with pyarrow (typed columns, or text); any surprise restarts in the next mode."""
    wanted = sorted(set(present.values()))
    time_parsers = None if cmap.time_format == "iso" or cmap.epoch_unit_s else [cmap.time_format]
    convert = pa_csv.ConvertOptions(
        include_columns=wanted,
        column_types=_column_types(present, cmap, typed),
        null_values=[""],
        strings_can_be_null=True,
        quoted_strings_can_be_null=True,
        timestamp_parsers=time_parsers,
        decimal_point="," if cmap.decimal_comma else ".",
    )
    # a row with the wrong field count raises: next mode
    parse = pa_csv.ParseOptions(delimiter=header.delimiter)
    read = pa_csv.ReadOptions(
        block_size=CSV_BLOCK_BYTES, encoding="utf8", skip_rows=header.line - 1
    )
    next_line = header.line + 1  # one row per line: checked at the end (_one_row_per_line)
    mode = "typed" if typed else "text"
    try:
        with arrow_stream(path) as stream:
            small = compression_of(path) is None and path.stat().st_size <= WHOLE_FILE_BYTES
            if small:  # one multi-threaded read (a compressed file may unpack to anything)
                whole = pa_csv.read_csv(
                    stream, read_options=read, parse_options=parse, convert_options=convert
                )
                _one_row_per_line(path, header, whole.num_rows, stats)  # before any yield
                batches = whole.to_batches(max_chunksize=FAST_CHUNK_ROWS)
            else:  # streamed, bounded memory
                batches = pa_csv.open_csv(
                    stream, read_options=read, parse_options=parse, convert_options=convert
                )
            for batch in batches:
                table = pa.Table.from_batches([batch])
                rows = np.arange(next_line, next_line + table.num_rows, dtype=np.int64)
                next_line += table.num_rows
                stats.lines += table.num_rows
                yield convert_table(table, present, cmap, rows, file_index, stats)
            if not small:
                _one_row_per_line(path, header, next_line - 1 - header.line, stats)
    except (pa.ArrowInvalid, UnicodeDecodeError) as exc:
        # a row with the wrong number of fields, a value that does not parse as its type,
        # bytes that are not UTF-8
        raise RestartTolerant(next_mode(mode), str(exc)) from exc
    except DECOMPRESSION_ERRORS as exc:
        raise decompression_failed(path, exc) from exc


def _one_row_per_line(path: Path, header: CsvHeader, rows: int, stats: ReadStats) -> None:
    """Check that the ``rows`` pyarrow read were one per line after the header.

    pyarrow skips blank lines and joins a quoted field's line breaks into its row, so after
    either its row count is not the line count and the rows' line numbers would be wrong:
    the file is read again line by line (:class:`RestartTolerant` to ``"lines"``), where
    every row keeps the line it starts on and blank lines are counted. Blank lines at the
    very end number no row after them: they are counted here, with no second read.
    """
    lines, trailing_blanks = line_count_and_trailing_blanks(path)
    if header.line + rows + trailing_blanks != lines:
        raise RestartTolerant("lines", "blank lines or quoted line breaks: rows are not lines")
    if trailing_blanks:
        stats.skipped["blank"] += trailing_blanks


def _undecodable(fields: list[str]) -> bool:
    """Whether text decoded with ``surrogateescape`` held bytes that are not UTF-8."""
    try:
        "".join(fields).encode("utf-8")
    except UnicodeEncodeError:
        return True
    return False


def _iter_csv_lines(
    path: Path,
    header: CsvHeader,
    present: dict[str, str],
    cmap: ColumnMap,
    file_index: int,
    stats: ReadStats,
) -> Iterator[pd.DataFrame]:
    """Read line by line with Python's csv module, which knows every line number."""
    positions = [header.fields.index(name) for name in sorted(set(present.values()))]
    try:
        with open_binary(path) as handle:
            yield from _csv_rows(handle, header, present, positions, cmap, file_index, stats)
    except DECOMPRESSION_ERRORS as exc:
        raise decompression_failed(path, exc) from exc


def _csv_rows(
    handle: Any,
    header: CsvHeader,
    present: dict[str, str],
    positions: list[int],
    cmap: ColumnMap,
    file_index: int,
    stats: ReadStats,
) -> Iterator[pd.DataFrame]:
    """The line-by-line loop of :func:`_iter_csv_lines` over an open binary file."""
    wanted = sorted(set(present.values()))
    n_fields = len(header.fields)
    text = io.TextIOWrapper(handle, encoding="utf-8-sig", errors="surrogateescape", newline="")
    for _ in range(header.line):
        text.readline()
    reader = csv.reader(text, delimiter=header.delimiter)
    buffer: list[list[str]] = []
    lines: list[int] = []
    while True:
        line_no = header.line + reader.line_num + 1  # where the row starts (a quoted field
        try:  # may hold line breaks: line_num is then where it ends)
            row = next(reader)
        except StopIteration:
            break
        except csv.Error as exc:  # e.g. a field over Python's csv limit, 131,072 characters
            stats.lines += 1
            stats.bad(line_no, f"unreadable CSV row ({exc})", "")
            continue
        stats.lines += 1
        if not row or not any(field.strip() for field in row):
            stats.skipped["blank"] += 1
            continue
        if len(row) != n_fields:
            if row[0].lstrip().startswith("#"):
                stats.skipped["comment"] += 1
                continue
            problem = f"expected {n_fields} fields, found {len(row)}"
            stats.bad(line_no, problem, header.delimiter.join(row).encode("utf-8", "replace"))
            continue
        picked = [row[i] for i in positions]
        if _undecodable(picked):
            stats.bad(
                line_no,
                "undecodable bytes (not UTF-8)",
                header.delimiter.join(picked).encode("utf-8", "surrogateescape"),
            )
            continue
        buffer.append(picked)
        lines.append(line_no)
        if len(buffer) >= TOLERANT_CHUNK_ROWS:
            yield _lines_chunk(buffer, lines, wanted, present, cmap, file_index, stats)
            buffer, lines = [], []
    if buffer:
        yield _lines_chunk(buffer, lines, wanted, present, cmap, file_index, stats)


def _lines_chunk(
    buffer: list[list[str]],
    lines: list[int],
    wanted: list[str],
    present: dict[str, str],
    cmap: ColumnMap,
    file_index: int,
    stats: ReadStats,
) -> pd.DataFrame:
    columns = list(zip(*buffer, strict=True))
    arrays = {
        name: pa.array([v if v.strip() else None for v in columns[i]], type=pa.string())
        for i, name in enumerate(wanted)
    }
    table = pa.table(arrays)
    rows = np.asarray(lines, dtype=np.int64)
    return convert_table(table, present, cmap, rows, file_index, stats)


def open_parquet(path: Path) -> pq.ParquetFile:
    """Open a Parquet file for reading, or raise an :class:`InputError` naming it.

    A Parquet file inside gzip, ZIP or another compression (:func:`compression_of`) is
    refused: Parquet compresses its own columns and is read by seeking, which a compressed
    stream cannot do.
    """
    codec = compression_of(path)
    if codec is not None:
        raise InputError(
            path,
            f"a Parquet file inside {codec} compression: unpack it first (Parquet compresses"
            " its own columns, and is read by seeking, which a compressed stream cannot do)",
        )
    try:
        return pq.ParquetFile(str(path))
    except (OSError, pa.ArrowException) as exc:
        raise InputError(path, f"cannot read as Parquet: {exc}") from exc


def iter_parquet(
    path: Path,
    cmap: ColumnMap | None,
    file_index: int,
    stats: ReadStats,
    batch_rows: int = 500_000,
    time_format: str | None = None,
) -> Iterator[pd.DataFrame]:
    """Read a Parquet or GeoParquet file in row batches into report frames (rows from 1).

    A GeoParquet file without the mapped latitude and longitude columns gives them from its
    primary geometry column (WKB points in any CRS, transformed to WGS84).

    Parameters
    ----------
    path
        The Parquet file.
    cmap
        The column map (``None``: columns recognised by name,
        :func:`~ais_follow.ingest.readers.formats.positions_map_for`).
    file_index
        Index of the file in this run.
    stats
        Statistics of the file, filled while reading.
    batch_rows
        Rows per batch.
    time_format
        Format of text times, in place of the map's (``None``: the map's).

    Yields
    ------
    pandas.DataFrame
        Report-frame chunks.
    """
    parquet = open_parquet(path)
    names = list(parquet.schema_arrow.names)
    if cmap is None:
        cmap = positions_map_for(names, str(path), layout="parquet")
    cmap = with_time_format(cmap, time_format)
    geometry = _geometry_source(path, parquet.schema_arrow, cmap)
    if geometry is not None:
        names += [cmap.columns["lat"], cmap.columns["lon"]]
    present = _present_columns(path, names, cmap)
    stats.columns = dict(present)
    read_columns = sorted(set(present.values()) & set(parquet.schema_arrow.names))
    if geometry is not None:
        read_columns.append(geometry[0])
        stats.columns |= {"lat": f"{geometry[0]} (geometry)", "lon": f"{geometry[0]} (geometry)"}
    next_row = 1
    try:
        for batch in parquet.iter_batches(batch_size=batch_rows, columns=read_columns):
            table = pa.Table.from_batches([batch])
            if geometry is not None:
                lon, lat = points_lon_lat(table[geometry[0]], geometry[1], path, geometry[0])
                table = table.append_column(cmap.columns["lat"], pa.array(lat))
                table = table.append_column(cmap.columns["lon"], pa.array(lon))
            rows = np.arange(next_row, next_row + table.num_rows, dtype=np.int64)
            next_row += table.num_rows
            stats.lines += table.num_rows
            yield convert_table(table, present, cmap, rows, file_index, stats)
    except (OSError, pa.ArrowException) as exc:
        raise InputError(path, f"cannot read as Parquet: {exc}") from exc


def _geometry_source(
    path: Path, schema: pa.Schema, cmap: ColumnMap
) -> tuple[str, dict[str, Any]] | None:
    """The GeoParquet point column to take positions from, if positions come from one."""
    if cmap.kind != "positions":
        return None
    if cmap.columns["lat"] in schema.names and cmap.columns["lon"] in schema.names:
        return None
    meta = geo_metadata(schema)
    if meta is None:
        return None
    return primary_column(meta, path)
