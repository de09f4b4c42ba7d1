"""The ingest job: read AIS files, clean them, and write canonical tracks plus a report.

Memory stays bounded on large inputs: chunks are cleaned row by row as they are read, then
spread over vessel buckets (by a hash of the vessel id) spilled as Arrow IPC in a scratch
folder next to the output; each bucket holds every report of its vessels, so the track rules
(order, duplicates, static join, jumps) run one bucket at a time, ``bucket_threads`` of them
in threads. Inputs that fit in one bucket are held in memory, split into ``bucket_threads``
buckets from ``split_reports`` reports on. The output is written under a temporary name and
renamed when complete.
"""

from __future__ import annotations

import dataclasses
import math
import shutil
from collections import Counter, deque
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from ais_follow import __version__
from ais_follow.atomic import output_set, scratch_folder, write_json
from ais_follow.errors import InputError
from ais_follow.ingest.cleaning import clean_rows, clean_tracks
from ais_follow.ingest.config import IngestOptions
from ais_follow.ingest.readers import (
    CSV_MODES,
    ReadStats,
    RestartTolerant,
    read_file,
    read_static_file,
)
from ais_follow.ingest.readers.base import BadLine, empty_report_frame
from ais_follow.ingest.readers.compression import compression_of, count_lines
from ais_follow.ingest.schema import TRACK_COLUMNS, TRACK_SCHEMA
from ais_follow.interop.geoparquet import point_schema, with_points
from ais_follow.paths import check_outputs
from ais_follow.spill import SPILL_SUFFIX, read_spill, write_spill

"""Reports per vessel bucket (estimated from the inputs): a few hundred MB in memory."""

ProgressCallback = Callable[[int, float], None]
"""Called with (file index, fraction of that file read)."""


@dataclass
class FileOutcome:
    """Counts for one input file."""

    stats: ReadStats
    rows_in: int = 0
    dropped: Counter[str] = field(default_factory=Counter)
    altered: Counter[str] = field(default_factory=Counter)


@dataclass
class IngestReport:
    """What an ingest run read, dropped, altered and wrote.

    ``rows_in`` counts position reports read; ``rows_in == rows_out + sum(dropped.values())``.
    Lines that never became a report (junk, broken sentences, malformed rows) are counted in
    ``bad_lines``; comments, blank lines and unused message types under each file's
    ``skipped``.
    """

    inputs: list[dict[str, Any]]
    rows_in: int
    rows_out: int
    vessels_out: int
    dropped: dict[str, int]
    altered: dict[str, int]
    bad_lines: dict[str, Any]
    settings: dict[str, Any]
    output: str
    version: str = __version__

    def as_dict(self) -> dict[str, Any]:
        """Return the report as a JSON-ready dict (the layout of ``cleaning.json``)."""
        return {
            "rows_in": self.rows_in,
            "rows_out": self.rows_out,
            "vessels_out": self.vessels_out,
            "dropped": self.dropped,
            "altered": self.altered,
            "bad_lines": self.bad_lines,
            "inputs": self.inputs,
            "settings": self.settings,
            "output": self.output,
            "aisfollow_version": self.version,
        }


class BucketSink:
    """Collect cleaned chunks by vessel bucket, in memory or spilled (:mod:`ais_follow.spill`).

    With ``scratch`` ``None`` the buckets are held in memory (one, or several to clean in
    threads); else every bucket's parts are spilled there.
    """

    def __init__(self, n_buckets: int, scratch: Path | None, prefix: str = "") -> None:
        self.n_buckets = n_buckets
        self.scratch = scratch
        self.prefix = prefix
        self.parts: list[list[tuple[int, str, Any]]] = [[] for _ in range(n_buckets)]
        self.counter = 0

    def add(self, file_index: int, kind: str, frame: pd.DataFrame) -> None:
        """Add cleaned rows of one file (``kind``: ``position`` or ``static``)."""
        if frame.empty:
            return
        if self.n_buckets == 1:
            self._keep(0, file_index, kind, frame)
            return
        hashes = pd.util.hash_array(frame["vessel_id"].to_numpy(dtype=object))
        bucket_of_row = (hashes % np.uint64(self.n_buckets)).astype(np.int64)
        for bucket in np.unique(bucket_of_row):
            self._keep(int(bucket), file_index, kind, frame.loc[bucket_of_row == bucket])

    def _keep(self, bucket: int, file_index: int, kind: str, part: pd.DataFrame) -> None:
        """Hold one bucket's part in memory or spill it."""
        if self.scratch is None:
            self.parts[bucket].append((file_index, kind, part))
        else:
            name = f"{self.prefix}b{bucket:04d}_{kind}_{self.counter:06d}{SPILL_SUFFIX}"
            self.counter += 1
            write_spill(part, self.scratch / name)
            self.parts[bucket].append((file_index, kind, self.scratch / name))

    def discard_file(self, file_index: int) -> None:
        """Forget (and delete) everything added for one file."""
        for bucket, parts in enumerate(self.parts):
            for _, _, item in (p for p in parts if p[0] == file_index):
                if isinstance(item, Path):
                    item.unlink(missing_ok=True)
            self.parts[bucket] = [p for p in parts if p[0] != file_index]

    def load(self, bucket: int, kind: str) -> pd.DataFrame:
        """All rows of one bucket and kind, in the order added."""
        return load_parts([item for _, k, item in self.parts[bucket] if k == kind])


def load_parts(items: Sequence[pd.DataFrame | Path]) -> pd.DataFrame:
    """Concatenate cleaned chunks (frames, or parts spilled by a bucket sink), in order."""
    frames = [read_spill(i) if isinstance(i, Path) else i for i in items]
    frames = [f for f in frames if not f.empty]
    if not frames:
        return empty_report_frame()
    return pd.concat(frames, ignore_index=True) if len(frames) > 1 else frames[0]


def clean_bucket(
    positions: pd.DataFrame,
    statics: pd.DataFrame,
    options: IngestOptions,
    file_names: Sequence[str],
    dropped: Counter[str],
    altered: Counter[str],
) -> pa.Table:
    """Apply the track rules to one vessel bucket and convert it to the track schema.

    Parameters
    ----------
    positions, statics
        Every cleaned position and static row of the bucket's vessels, in input order.
    options
        Run settings (cleaning rules).
    file_names
        Input file names by file index (the ``source`` column).
    dropped, altered
        Counters updated by reason.
    """
    tracks = clean_tracks(positions, statics, options.cleaning, dropped, altered)
    table = to_track_table(tracks, file_names)
    if options.geo:
        lon, lat = tracks["lon"].to_numpy(float), tracks["lat"].to_numpy(float)
        table = with_points(table, lon, lat)
    return table


IGNORED_PREFIXES = (".", "_")
"""Names of files and folders a folder input skips: hidden ones, and what Spark, Hive and
Parquet writers put beside the data (``_SUCCESS``, ``_metadata``, ``_temporary/``), as
``pyarrow.dataset`` does."""


def expand_inputs(inputs: Sequence[str | Path]) -> list[Path]:
    """Expand folders to the files in them and in their subfolders.

    A partitioned dataset (``archive/date=2024-05-01/part-0.parquet``, as Spark, Dask and
    pyarrow write them) is read whole. Names starting with :data:`IGNORED_PREFIXES` are
    skipped, at any depth.

    Parameters
    ----------
    inputs
        Files and folders as given.

    Returns
    -------
    list of Path
        The files, in the order given (each folder's files sorted by their path in it).
    """
    files: list[Path] = []
    for item in map(Path, inputs):
        if item.is_dir():
            found = sorted(
                p
                for p in item.rglob("*")
                if p.is_file()
                and not any(part.startswith(IGNORED_PREFIXES) for part in p.relative_to(item).parts)
            )
            if not found:
                raise InputError(item, "folder holds no files")
            files.extend(found)
        else:
            files.append(item)
    if not files:
        raise InputError("<inputs>", "no input files given")
    return files


def _bytes_per_line(path: Path) -> float:
    try:
        with path.open("rb") as handle:
            head = handle.read(1 << 16)
    except OSError:
        return 80.0
    return max(len(head) / max(head.count(b"\n"), 1), 1.0)


def estimate_reports(path: Path) -> int:
    """Rows of a file, for sizing the buckets.

    Parquet from its metadata; compressed text by counting its lines while streaming (what it
    unpacks to, not its compressed size); plain text from its size and line length.
    """
    try:
        return pq.ParquetFile(path).metadata.num_rows
    except Exception:  # not Parquet: a text format
        pass
    try:
        if compression_of(path) is not None:
            return count_lines(path)
    except InputError:
        return 0  # unreadable: reading it will say so, naming the file
    try:
        size = path.stat().st_size
    except OSError:
        return 0
    return math.ceil(size / _bytes_per_line(path))


def bucket_count(files: Sequence[Path], options: IngestOptions, at_least: int = 1) -> int:
    """Number of vessel buckets for these inputs (memory bound; results do not depend on it)."""
    reports = sum(estimate_reports(p) for p in files)
    return max(at_least, math.ceil(reports / options.bucket_reports))


def bucket_plan(files: Sequence[Path], options: IngestOptions) -> tuple[int, bool]:
    """Number of vessel buckets for an in-process run, and whether they are spilled.

    Inputs above ``bucket_reports`` are spilled in buckets of about that size; smaller ones
    of at least ``split_reports`` are held in memory as ``bucket_threads`` buckets, to clean
    in threads; the rest as one bucket. Results do not depend on the plan (only the order of
    vessels in the output does).
    """
    reports = sum(estimate_reports(p) for p in files)
    if reports > options.bucket_reports:
        return math.ceil(reports / options.bucket_reports), True
    if reports >= options.split_reports and options.bucket_threads > 1:
        return options.bucket_threads, False
    return 1, False


UNPARSEABLE_TIME_HINT = (
    "; times other than ISO 8601 and day-first dotted dates are read with --time-format, a"
    " strptime format such as '%d/%m/%Y %H:%M:%S' (day first) or '%m/%d/%Y %I:%M:%S %p'"
)
"""Appended to the error of a file whose first bad line is an unparseable time."""


def _check_bad_fraction(stats: ReadStats, max_bad_fraction: float) -> None:
    total = stats.records + stats.static_records + stats.bad_line_count
    if stats.bad_line_count == 0:
        return
    if stats.records + stats.static_records == 0 or stats.bad_line_count > max_bad_fraction * total:
        first: BadLine = stats.bad_lines[0]
        raise InputError(
            stats.path,
            f"{stats.bad_line_count} of {total} lines are bad (more than "
            f"{max_bad_fraction:.0%}); first: {first.problem}: {first.text!r}"
            + (UNPARSEABLE_TIME_HINT if first.problem.startswith("unparseable time") else ""),
            line=first.line,
        )


def read_to_buckets(
    path: Path,
    file_index: int,
    options: IngestOptions,
    sink: BucketSink,
    progress: ProgressCallback | None = None,
) -> FileOutcome:
    """Read and row-clean one file into ``sink``.

    A CSV mode that fails after it has yielded rows makes the file be read again in the next.

    Raises
    ------
    InputError
        For an unreadable file or one that is mostly bad.
    """
    assume_s = options.assume_time.timestamp() if options.assume_time is not None else None
    bytes_per_line = _bytes_per_line(path)
    size = max(path.stat().st_size, 1) if path.exists() else 1

    def attempt(mode: str) -> FileOutcome:
        outcome = FileOutcome(ReadStats(str(path), options.format))
        chunks = read_file(
            path,
            file_index=file_index,
            stats=outcome.stats,
            column_map=options.column_map,
            assume_time_s=assume_s,
            mode=mode,
            time_format=options.time_format,
        )
        for chunk in chunks:
            positions, statics, rows_in = clean_rows(
                chunk, options.cleaning, outcome.dropped, outcome.altered
            )
            outcome.rows_in += rows_in
            sink.add(file_index, "position", positions)
            sink.add(file_index, "static", statics)
            if progress is not None:
                progress(file_index, min(outcome.stats.lines * bytes_per_line / size, 1.0))
        return outcome

    outcome = _with_restarts(attempt, sink, file_index)
    _check_bad_fraction(outcome.stats, options.max_bad_fraction)
    return outcome


def read_static_to_sink(
    path: Path, file_index: int, options: IngestOptions, sink: BucketSink
) -> FileOutcome:
    """Read a static table (``--static``) into ``sink`` as static records of its vessels.

    Raises
    ------
    InputError
        For an unreadable table, one without a vessel id or static field, or a mostly bad one.
    """

    def attempt(mode: str) -> FileOutcome:
        outcome = FileOutcome(ReadStats(str(path), "static"))
        chunks = read_static_file(
            path,
            file_index=file_index,
            stats=outcome.stats,
            column_map=options.static_column_map,
            mode=mode,
        )
        for chunk in chunks:
            _, statics, _ = clean_rows(chunk, options.cleaning, outcome.dropped, outcome.altered)
            sink.add(file_index, "static", statics)
        return outcome

    outcome = _with_restarts(attempt, sink, file_index)
    _check_bad_fraction(outcome.stats, options.max_bad_fraction)
    return outcome


def _with_restarts(
    attempt: Callable[[str], FileOutcome], sink: BucketSink, file_index: int
) -> FileOutcome:
    """Run ``attempt(mode)`` from the first CSV mode; on a restart, discard the file's rows.

    A CSV mode that fails after it has yielded rows raises
    :class:`~ais_follow.ingest.readers.tabular.RestartTolerant`: what the file added to
    ``sink`` is discarded and it is read again in the mode the restart names.
    """
    mode = CSV_MODES[0]
    while True:
        try:
            return attempt(mode)
        except RestartTolerant as restart:
            sink.discard_file(file_index)
            mode = restart.mode


def to_track_table(frame: pd.DataFrame, file_names: Sequence[str]) -> pa.Table:
    """Convert cleaned report rows to an Arrow table of the canonical track schema.

    Parameters
    ----------
    frame
        Cleaned rows (report frame columns).
    file_names
        Input file names by file index, for the ``source`` column (``name:line``).

    Returns
    -------
    pyarrow.Table
        A table with exactly :data:`ais_follow.ingest.schema.TRACK_SCHEMA`.
    """
    names = pa.array(list(file_names), type=pa.string())
    files = pa.DictionaryArray.from_arrays(
        pa.array(frame["file_index"].to_numpy(np.int32)), names
    ).cast(pa.string())
    lines = pa.array(frame["line"].to_numpy(np.int64)).cast(pa.string())
    source = pa.compute.binary_join_element_wise(files, lines, ":")
    arrays = []
    for column in TRACK_COLUMNS:
        if column.name == "source":
            arrays.append(source)
        elif column.name == "vessel_id":
            arrays.append(pa.array(frame["vessel_id"], type=pa.string()))
        elif column.name == "time":
            arrays.append(pa.array(frame["time"].dt.as_unit("ns"), type=column.arrow_type))
        else:
            values = frame[column.name].to_numpy(np.float64)
            if pa.types.is_integer(column.arrow_type):
                arrays.append(pa.array(values, mask=np.isnan(values)).cast(column.arrow_type))
            else:
                arrays.append(pa.array(values, type=column.arrow_type))
    return pa.Table.from_arrays(arrays, schema=TRACK_SCHEMA)


def _settings(options: IngestOptions) -> dict[str, Any]:
    cleaning = options.cleaning
    return {
        "format": options.format,
        "column_map": options.column_map.name if options.column_map else None,
        "time_format": options.time_format,
        "assume_time": options.assume_time.isoformat() if options.assume_time else None,
        "max_speed_ms": cleaning.max_speed_ms,
        "start": cleaning.start.isoformat() if cleaning.start is not None else None,
        "end": cleaning.end.isoformat() if cleaning.end is not None else None,
        "bbox": list(cleaning.bbox) if cleaning.bbox else None,
        "jump_check": "on" if cleaning.check_jumps else "off",
        "max_bad_fraction": options.max_bad_fraction,
        "static_files": [str(p) for p in options.static_files],
        "geo": options.geo,
        "static_column_map": options.static_column_map.name if options.static_column_map else None,
    }


def effective_options(options: IngestOptions) -> IngestOptions:
    """The settings as run: with assumed times there is no jump rule.

    Assumed times carry no spacing, so speeds implied between reports mean nothing.
    """
    if options.assume_time is None:
        return options
    return dataclasses.replace(
        options, cleaning=dataclasses.replace(options.cleaning, check_jumps=False)
    )


def ingest(
    inputs: Sequence[str | Path],
    out: str | Path,
    *,
    report_path: str | Path | None = None,
    options: IngestOptions | None = None,
    progress: ProgressCallback | None = None,
) -> IngestReport:
    """Read, clean and write AIS reports as canonical tracks (Parquet) with a cleaning report.

    Parameters
    ----------
    inputs
        AIS files (or folders of files) in any supported format.
    out
        Output Parquet file of the canonical track schema, sorted by vessel and time.
    report_path
        Where to write the cleaning report (JSON); ``None``: not written.
    options
        Run settings; default :class:`IngestOptions`.
    progress
        Optional callback for progress display.

    Returns
    -------
    IngestReport
        The counts; the same as the JSON report.

    Raises
    ------
    InputError
        For an unreadable file, an unknown format, missing required columns or a file that is
        mostly bad; nothing is written then.
    """
    options = effective_options(options or IngestOptions())
    files = expand_inputs(inputs)
    out = Path(out)
    check_outputs([*files, *options.static_files], {"--out": out, "--report": report_path})
    n_buckets, spilled = bucket_plan(files, options)
    out.parent.mkdir(parents=True, exist_ok=True)
    scratch = scratch_folder(out.parent, "ingest") if spilled else None
    try:
        sink = BucketSink(n_buckets, scratch)
        outcomes = [read_to_buckets(p, i, options, sink, progress) for i, p in enumerate(files)]
        outcomes += read_statics(files, options, sink)
        dropped: Counter[str] = Counter()
        altered: Counter[str] = Counter()
        for outcome in outcomes:
            dropped.update(outcome.dropped)
            altered.update(outcome.altered)
        with output_set() as outputs:  # tracks and report: all new or all old
            tracks = outputs.stage(out)
            rows_out, vessels = _write_buckets(sink, tracks, options, files, dropped, altered)
            report = make_report(files, outcomes, rows_out, vessels, dropped, altered, options, out)
            if report_path is not None:
                write_json(outputs.stage(report_path), report.as_dict())
    finally:
        if scratch is not None:
            shutil.rmtree(scratch, ignore_errors=True)
    return report


def read_statics(
    files: Sequence[Path], options: IngestOptions, sink: BucketSink
) -> list[FileOutcome]:
    """Read every ``--static`` table into ``sink`` (file indices after the position files)."""
    return [
        read_static_to_sink(Path(p), len(files) + k, options, sink)
        for k, p in enumerate(options.static_files)
    ]


def _write_buckets(
    sink: BucketSink,
    out: Path,
    options: IngestOptions,
    files: Sequence[Path],
    dropped: Counter[str],
    altered: Counter[str],
) -> tuple[int, int]:
    """Clean every bucket (``options.bucket_threads`` at a time) and write them in order."""
    rows_out = 0
    vessels = 0
    names = [str(p) for p in files]
    schema = point_schema(TRACK_SCHEMA) if options.geo else TRACK_SCHEMA

    def cleaned(bucket: int) -> tuple[pa.Table, Counter[str], Counter[str]]:
        own_dropped: Counter[str] = Counter()  # per bucket: threads share no counter
        own_altered: Counter[str] = Counter()
        positions = sink.load(bucket, "position")
        statics = sink.load(bucket, "static")
        table = clean_bucket(positions, statics, options, names, own_dropped, own_altered)
        return table, own_dropped, own_altered

    threads = min(options.bucket_threads, sink.n_buckets)
    with pq.ParquetWriter(out, schema) as writer, ThreadPoolExecutor(threads) as pool:
        pending = deque(pool.submit(cleaned, b) for b in range(threads))
        following = len(pending)
        while pending:
            table, bucket_dropped, bucket_altered = pending.popleft().result()
            if following < sink.n_buckets:  # about bucket_threads buckets in memory at once
                pending.append(pool.submit(cleaned, following))
                following += 1
            dropped.update(bucket_dropped)
            altered.update(bucket_altered)
            rows_out += table.num_rows
            vessels += len(pa.compute.unique(table["vessel_id"]))
            writer.write_table(table)
    return rows_out, vessels


def make_report(
    files: Sequence[Path],
    outcomes: Sequence[FileOutcome],
    rows_out: int,
    vessels: int,
    dropped: Counter[str],
    altered: Counter[str],
    options: IngestOptions,
    out: Path,
) -> IngestReport:
    """Assemble the run's report from the per-file outcomes and the track-rule counts."""
    listed = [b.as_dict() for o in outcomes for b in o.stats.bad_lines][:20]
    problems: Counter[str] = Counter()
    for outcome in outcomes:
        problems.update(outcome.stats.bad_line_problems)
    inputs = []
    for outcome in outcomes:
        entry = outcome.stats.as_dict()
        entry["rows_in"] = outcome.rows_in
        entry["dropped_by_row_rules"] = dict(outcome.dropped)
        inputs.append(entry)
    return IngestReport(
        inputs=inputs,
        rows_in=sum(o.rows_in for o in outcomes),
        rows_out=rows_out,
        vessels_out=vessels,
        dropped=dict(sorted(dropped.items())),
        altered=dict(sorted(altered.items())),
        bad_lines={
            "count": sum(o.stats.bad_line_count for o in outcomes),
            "by_problem": dict(sorted(problems.items())),
            "first": listed,
        },
        settings=_settings(options),
        output=str(out),
    )
