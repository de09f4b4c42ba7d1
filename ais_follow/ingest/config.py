"""Settings of ingest: cleaning rules and reading options."""

from __future__ import annotations

from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import TYPE_CHECKING

from ais_follow.errors import ConfigError

if TYPE_CHECKING:
    from ais_follow.ingest.readers.formats import ColumnMap

BUCKET_REPORTS = 1_000_000
"""Position reports per vessel bucket of a large ingest (memory bound)."""


@dataclass(frozen=True)
class CleaningConfig:
    """Settings of the cleaning rules.

    Parameters
    ----------
    max_speed_ms
        Implied speed between consecutive reports above which a report is an implausible
        jump, in m/s (15 m/s is about 29 kn, beyond any inland vessel).
    start, end
        Time window, UTC; reports outside ``[start, end)`` are dropped. ``None``: open.
    bbox
        ``(west, south, east, north)`` in degrees; reports outside are dropped. ``None``: off.
    check_jumps
        Apply the jump rule (off automatically when times were assumed).
    """

    max_speed_ms: float = 15.0
    start: datetime | None = None
    end: datetime | None = None
    bbox: tuple[float, float, float, float] | None = None
    check_jumps: bool = True

    def __post_init__(self) -> None:
        if not self.max_speed_ms > 0:
            raise ConfigError(f"max_speed_ms must be positive, got {self.max_speed_ms}")
        if self.start is not None and self.end is not None and self.start >= self.end:
            raise ConfigError(f"time window is empty: start {self.start} >= end {self.end}")
        if self.bbox is not None:
            west, south, east, north = self.bbox
            if not (-180 <= west < east <= 180 and -90 <= south < north <= 90):
                raise ConfigError(
                    f"bbox must be W,S,E,N with W < E in [-180, 180] and S < N in [-90, 90], "
                    f"got {self.bbox}"
                )


@dataclass
class IngestOptions:
    """Settings of an ingest run.

    Parameters
    ----------
    format
        ``auto`` (detect per file) or a format name for every file.
    column_map
        Column map for CSV and Parquet files whose columns are not recognised by name
        (``None``: :func:`~ais_follow.ingest.readers.formats.positions_map_for`).
    assume_time
        Time given to NMEA records without any time information (UTC).
    cleaning
        Cleaning rule settings.
    max_bad_fraction
        A file where more than this share of its lines are bad is an error, not a dirty file.
    bucket_reports
        Estimated input reports per vessel bucket (memory bound); inputs smaller than this
        stay in memory.
    static_files
        Static tables (CSV or Parquet: vessel id, dimensions, draught, type, optionally a
        time from which a row holds) joined to the positions by vessel id, as of time.
    static_column_map
        Column map (``kind="static"``) for the static tables; default: recognised by name.
    geo
        Write the tracks as GeoParquet (a WKB point ``geometry`` column in WGS84 beside the
        plain columns); plain Parquet by default, which is faster to write and read.
    bucket_threads
        Vessel buckets cleaned at the same time, in threads (the track rules are numpy and
        pandas work that mostly releases the GIL); memory then holds this many buckets.
    split_reports
        Inputs of at least this many estimated reports that fit in one bucket are still
        split into ``bucket_threads`` vessel buckets, held in memory, so that the track rules
        run in that many threads; smaller inputs stay one bucket (splitting costs a hash of
        every vessel id).
    time_format
        Format of the text times of every CSV and Parquet position file of the run (not of
        the static tables): a strptime format (``"%m/%d/%Y %I:%M:%S %p"``), ``"iso"`` or an
        epoch unit (``"epoch_s"``, ...), in place of its column map's or preset's. ``None``:
        theirs (ISO 8601 and day-first dotted dates where columns are recognised by name).
    """

    format: str = "auto"
    column_map: ColumnMap | None = None
    assume_time: datetime | None = None
    cleaning: CleaningConfig = field(default_factory=CleaningConfig)
    max_bad_fraction: float = 0.5
    bucket_reports: int = BUCKET_REPORTS
    static_files: tuple[Path, ...] = ()
    static_column_map: ColumnMap | None = None
    geo: bool = False
    bucket_threads: int = 2
    split_reports: int = 200_000
    time_format: str | None = None

    def __post_init__(self) -> None:
        if not 0 <= self.max_bad_fraction <= 1:  # NaN fails too
            raise ConfigError(f"max_bad_fraction must be in [0, 1], got {self.max_bad_fraction}")
        if self.bucket_reports < 1:
            raise ConfigError(f"bucket_reports must be at least 1, got {self.bucket_reports}")
        if self.bucket_threads < 1:
            raise ConfigError(f"bucket_threads must be at least 1, got {self.bucket_threads}")
        if self.split_reports < 1:
            raise ConfigError(f"split_reports must be at least 1, got {self.split_reports}")
        if self.time_format is not None:
            from ais_follow.ingest.readers.formats import check_time_format  # pandas: lazily

            check_time_format(self.time_format, "time_format")
