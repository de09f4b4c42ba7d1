"""CSV and Parquet AIS readers (DMA, MarineCadastre, the canonical schema, any column map).

The fast path streams a CSV through pyarrow with every mapped column read as text and then
converted column-wise, so that a value that does not parse is found with its row number and
reported instead of failing the whole file. A CSV row with the wrong number of fields makes
the fast path give up on that file (pyarrow's streaming reader cannot say where the row was);
the file is then read again with Python's csv module, which knows every line number.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.csv as pa_csv
import pyarrow.parquet as pq

from ais_follow.errors import InputError
from ais_follow.ingest.readers.base import ReadStats, make_report_frame
from ais_follow.ingest.readers.formats import OPTIONAL_NUMERIC, REQUIRED, ColumnMap
from ais_follow.ingest.schema import KNOT_MS, STATION_MOBILE

CSV_BLOCK_BYTES = 16 << 20
WHOLE_FILE_BYTES = 256 << 20
"""CSV files up to this size are parsed in one multi-threaded read; larger ones are streamed."""
FAST_CHUNK_ROWS = 1_000_000
TOLERANT_CHUNK_ROWS = 200_000


class RestartTolerant(Exception):  # noqa: N818 - a control-flow signal, not an error
    """The fast CSV path met a row it cannot place; read the file again line by line."""


def _present_columns(path: Path, header: list[str], cmap: ColumnMap) -> dict[str, str]:
    """Mapped columns present in ``header``; raise naming the required ones that are missing."""
    missing = [f"{cmap.columns[c]!r} ({c})" for c in REQUIRED if cmap.columns[c] not in header]
    if missing:
        raise InputError(
            path,
            f"missing required column(s) {', '.join(missing)} for format {cmap.name!r}; "
            f"columns found: {header[:30]}",
        )
    return {canon: col for canon, col in cmap.columns.items() if col in header}


def _parse_failures(original: pa.ChunkedArray | pa.Array, parsed: Any) -> np.ndarray:
    """Rows where a non-null input became null when parsed."""
    had_value = np.asarray(pc.is_valid(original))
    got_value = ~np.asarray(pd.isna(parsed))
    return had_value & ~got_value


def _to_float(values: pa.ChunkedArray) -> tuple[np.ndarray, np.ndarray]:
    """Convert a column to float64; return (values with NaN for missing, parse-failure mask)."""
    if pa.types.is_integer(values.type) or pa.types.is_floating(values.type):
        floats = np.asarray(values.cast(pa.float64()).to_numpy(zero_copy_only=False), dtype=float)
        return floats, np.zeros(len(floats), dtype=bool)
    try:
        floats = values.cast(pa.float64()).to_numpy(zero_copy_only=False)
        return np.asarray(floats, dtype=float), np.zeros(len(floats), dtype=bool)
    except (pa.ArrowInvalid, pa.ArrowNotImplementedError):
        text = pd.Series(values.to_numpy(zero_copy_only=False), dtype=object)
        floats = pd.to_numeric(text.str.strip(), errors="coerce").to_numpy(dtype=float)
        return floats, _parse_failures(values, floats)


def _to_time_ns(values: pa.ChunkedArray, time_format: str) -> tuple[np.ndarray, np.ndarray]:
    """Convert a time column to int64 ns UTC (NaT as int64 min); return it and failures."""
    n_rows = len(values)
    if pa.types.is_timestamp(values.type):
        unit_values = values.cast(pa.timestamp("ns", tz=values.type.tz))
        ns = pc.fill_null(unit_values.cast(pa.int64()), np.iinfo(np.int64).min)
        return np.asarray(ns.to_numpy()), np.zeros(n_rows, dtype=bool)
    if time_format in ("unix_s", "unix_ms"):
        seconds, failed = _to_float(values)
        scale = 1e9 if time_format == "unix_s" else 1e6
        ns = pd.to_datetime(seconds * scale, unit="ns", utc=True)
    elif time_format == "iso":
        try:
            naive = values.cast(pa.timestamp("ns"))
            ns = pd.to_datetime(pc.fill_null(naive.cast(pa.int64()), np.iinfo(np.int64).min))
            ns = ns.tz_localize("UTC")
            failed = np.zeros(n_rows, dtype=bool)
        except (pa.ArrowInvalid, pa.ArrowNotImplementedError):
            text = pd.Series(values.to_numpy(zero_copy_only=False), dtype=object)
            ns = pd.to_datetime(text, utc=True, format="ISO8601", errors="coerce")
            failed = _parse_failures(values, ns)
    else:
        parsed = pc.strptime(values, format=time_format, unit="ns", error_is_null=True)
        ns = pd.to_datetime(pc.fill_null(parsed.cast(pa.int64()), np.iinfo(np.int64).min))
        ns = ns.tz_localize("UTC")
        failed = np.asarray(pc.is_valid(values)) & ~np.asarray(pc.is_valid(parsed))
    as_int = np.asarray(pd.DatetimeIndex(ns).as_unit("ns").asi8)
    return as_int, failed


def _to_vessel_id(values: pa.ChunkedArray) -> np.ndarray:
    """Vessel ids as text; integral numbers (MMSIs read as floats) lose their '.0'."""
    if pa.types.is_floating(values.type):
        values = values.cast(pa.int64(), safe=False)
    return np.asarray(values.cast(pa.string()).to_numpy(zero_copy_only=False), dtype=object)


def _lookup(values: pa.ChunkedArray, table: dict[str, Any], default: Any) -> np.ndarray:
    """Map lower-cased text through ``table``; unknown and missing values get ``default``."""
    text = pd.Series(values.cast(pa.string()).to_numpy(zero_copy_only=False), dtype=object)
    return text.str.strip().str.lower().map(table).fillna(default).to_numpy(dtype=object)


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
        The column map (units, time format, lookup tables).
    row_numbers
        Line (CSV) or row (Parquet) number of each row, 1-based.
    file_index
        Index of the file in this run.
    stats
        Statistics of the file; rows with a value that does not parse are counted and listed
        there as bad lines and left out of the frame.

    Returns
    -------
    pandas.DataFrame
        The report frame of the rows that parsed.
    """
    n_rows = table.num_rows
    failed = np.zeros(n_rows, dtype=bool)
    failed_column = np.full(n_rows, "", dtype=object)
    out: dict[str, Any] = {"vessel_id": _to_vessel_id(table[present["vessel_id"]])}

    def note(mask: np.ndarray, column: str) -> None:
        failed_column[mask & ~failed] = column
        failed[:] |= mask

    out["time"], bad = _to_time_ns(table[present["time"]], cmap.time_format)
    note(bad, present["time"])
    for canon in ("lat", "lon", *OPTIONAL_NUMERIC):
        if canon not in present:
            continue
        values, bad = _to_float(table[present[canon]])
        note(bad, present[canon])
        out["sog_ms" if canon == "sog" else canon] = values
    if "sog_ms" in out and cmap.sog_unit == "kn":
        out["sog_ms"] = out["sog_ms"] * KNOT_MS
    if "station" in present:
        out["station"] = _lookup(table[present["station"]], cmap.station_values, STATION_MOBILE)
    if "ship_type_name" in present and "ship_type" not in present:
        codes = _lookup(table[present["ship_type_name"]], cmap.ship_type_names, np.nan)
        out["ship_type"] = codes.astype(float)
    out["time"] = out["time"].view("datetime64[ns]")
    out["file_index"] = np.full(n_rows, file_index)
    out["line"] = row_numbers
    frame = make_report_frame(out, n_rows)
    if failed.any():
        for index in np.flatnonzero(failed):
            column = failed_column[index]
            value = table[column][int(index)].as_py()
            stats.bad(int(row_numbers[index]), f"unparseable value in column {column!r}", value)
        frame = frame.loc[~failed].reset_index(drop=True)
    stats.records += len(frame)
    return frame


def _read_header(path: Path) -> list[str]:
    try:
        with pa.input_stream(str(path), compression="detect") as stream:
            head = stream.read(1 << 16)
    except (OSError, pa.ArrowException) as exc:
        raise InputError(path, f"cannot open: {exc}") from exc
    first = head.split(b"\n", 1)[0].decode("utf-8-sig", errors="replace").rstrip("\r")
    if not first.strip():
        raise InputError(path, "empty file or empty header line", line=1)
    return next(csv.reader([first]))


def iter_csv(
    path: Path,
    cmap: ColumnMap,
    file_index: int,
    stats: ReadStats,
    *,
    tolerant: bool = False,
) -> Iterator[pd.DataFrame]:
    """Read a CSV file in chunks into report frames.

    Parameters
    ----------
    path
        The CSV file (``.gz``, ``.bz2`` and ``.zst`` are decompressed on the fly).
    cmap
        The column map.
    file_index
        Index of the file in this run.
    stats
        Statistics of the file, filled while reading.
    tolerant
        Read line by line with Python's csv module (knows the line of a broken row); the
        default streams with pyarrow and raises :class:`RestartTolerant` at a broken row.

    Yields
    ------
    pandas.DataFrame
        Report-frame chunks.
    """
    header = _read_header(path)
    present = _present_columns(path, header, cmap)
    if tolerant:
        yield from _iter_csv_tolerant(path, header, present, cmap, file_index, stats)
        return
    yield from _iter_csv_fast(path, present, cmap, file_index, stats)


def _fast_column_types(present: dict[str, str], cmap: ColumnMap) -> dict[str, pa.DataType]:
    """Arrow types to parse each mapped column as, straight from the CSV text."""
    types: dict[str, pa.DataType] = {}
    for canon, column in present.items():
        if canon == "time":
            if cmap.time_format in ("unix_s", "unix_ms"):
                types[column] = pa.float64()
            else:
                types[column] = pa.timestamp("ns")
        elif canon in ("lat", "lon", *OPTIONAL_NUMERIC):
            types[column] = pa.float64()
        else:
            types[column] = pa.string()
    return types


def _iter_csv_fast(
    path: Path, present: dict[str, str], cmap: ColumnMap, file_index: int, stats: ReadStats
) -> Iterator[pd.DataFrame]:
    """Parse with pyarrow straight into typed columns; any surprise restarts tolerant."""
    wanted = sorted(set(present.values()))
    convert = pa_csv.ConvertOptions(
        include_columns=wanted,
        column_types=_fast_column_types(present, cmap),
        strings_can_be_null=True,
        timestamp_parsers=None if cmap.time_format == "iso" else [cmap.time_format],
    )
    parse = pa_csv.ParseOptions(invalid_row_handler=lambda row: "error")
    read = pa_csv.ReadOptions(block_size=CSV_BLOCK_BYTES, encoding="utf8")
    next_line = 2  # line 1 is the header; rows hold no embedded line breaks in these layouts
    try:
        stream = pa.input_stream(str(path), compression="detect")
        if path.stat().st_size <= WHOLE_FILE_BYTES:  # one multi-threaded read
            batches = pa_csv.read_csv(
                stream, read_options=read, parse_options=parse, convert_options=convert
            ).to_batches(max_chunksize=FAST_CHUNK_ROWS)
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
    except pa.ArrowInvalid as exc:
        # a row with the wrong number of fields, or a value that does not parse as its type
        raise RestartTolerant(str(exc)) from exc
    except UnicodeDecodeError as exc:
        raise InputError(path, f"not UTF-8 text: {exc}") from exc


def _iter_csv_tolerant(
    path: Path,
    header: list[str],
    present: dict[str, str],
    cmap: ColumnMap,
    file_index: int,
    stats: ReadStats,
) -> Iterator[pd.DataFrame]:
    wanted = sorted(set(present.values()))
    positions = [header.index(name) for name in wanted]
    n_fields = len(header)
    with pa.input_stream(str(path), compression="detect") as stream:
        text = io.TextIOWrapper(stream, encoding="utf-8-sig", errors="replace", newline="")
        reader = csv.reader(text)
        next(reader)
        buffer: list[list[str]] = []
        lines: list[int] = []
        for row in reader:
            stats.lines += 1
            if not row:
                stats.skipped["blank"] += 1
                continue
            if len(row) != n_fields:
                problem = f"expected {n_fields} fields, found {len(row)}"
                stats.bad(reader.line_num, problem, ",".join(row))
                continue
            buffer.append([row[i] for i in positions])
            lines.append(reader.line_num)
            if len(buffer) >= TOLERANT_CHUNK_ROWS:
                yield _tolerant_chunk(buffer, lines, wanted, present, cmap, file_index, stats)
                buffer, lines = [], []
        if buffer:
            yield _tolerant_chunk(buffer, lines, wanted, present, cmap, file_index, stats)


def _tolerant_chunk(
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


def iter_parquet(
    path: Path, cmap: ColumnMap, file_index: int, stats: ReadStats, batch_rows: int = 500_000
) -> Iterator[pd.DataFrame]:
    """Read a Parquet file in row batches into report frames (rows numbered from 1).

    Parameters
    ----------
    path
        The Parquet file.
    cmap
        The column map.
    file_index
        Index of the file in this run.
    stats
        Statistics of the file, filled while reading.
    batch_rows
        Rows per batch.

    Yields
    ------
    pandas.DataFrame
        Report-frame chunks.
    """
    try:
        parquet = pq.ParquetFile(str(path))
    except (OSError, pa.ArrowException) as exc:
        raise InputError(path, f"cannot read as Parquet: {exc}") from exc
    present = _present_columns(path, parquet.schema_arrow.names, cmap)
    next_row = 1
    for batch in parquet.iter_batches(batch_size=batch_rows, columns=sorted(set(present.values()))):
        table = pa.Table.from_batches([batch])
        rows = np.arange(next_row, next_row + table.num_rows, dtype=np.int64)
        next_row += table.num_rows
        stats.lines += table.num_rows
        yield convert_table(table, present, cmap, rows, file_index, stats)
