"""The extract job: AIS or tracks in, following samples and event summary out.

Raw AIS files are ingested first (see :mod:`ais_follow.ingest.job`); a canonical
``tracks.parquet`` is read as it is. Results are written atomically.
"""

from __future__ import annotations

import json
import os
import tempfile
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from ais_follow import __version__
from ais_follow.atomic import TEMP_MARK, output_set, write_json
from ais_follow.errors import AisFollowWarning, ConfigError, InputError
from ais_follow.events.config import WINDOW_HOURS, ExtractConfig
from ais_follow.events.core import EXTRACT_COLUMNS, ExtractCounts, finish_events
from ais_follow.events.gaps import median_interval_s, sparse_settings
from ais_follow.events.windows import detect_in_windows
from ais_follow.ingest.config import IngestOptions
from ais_follow.ingest.job import expand_inputs, ingest
from ais_follow.ingest.schema import TRACK_COLUMN_NAMES
from ais_follow.interop.geoparquet import write_points
from ais_follow.paths import check_outputs
from ais_follow.resources import SAMPLE_AXIS, SAMPLE_PROFILE, bundled
from ais_follow.river.axis import RiverAxis, load_axis
from ais_follow.river.profile import RiverProfile, load_profile

DEFAULT_AXIS = bundled(SAMPLE_AXIS)
"""The bundled illustrative Middle Rhine axis (in the source tree or the installed wheel)."""
DEFAULT_PROFILE = bundled(SAMPLE_PROFILE)
"""The bundled profile that belongs to :data:`DEFAULT_AXIS`."""


@dataclass
class ExtractResult:
    """What an extract run produced."""

    samples: pd.DataFrame
    summary: pd.DataFrame
    counts: ExtractCounts
    report: dict[str, Any]


def is_tracks_file(path: Path) -> bool:
    """True for a Parquet file with every canonical track column."""
    try:
        names = set(pq.read_schema(path).names)
    except Exception:  # not Parquet at all
        return False
    return set(TRACK_COLUMN_NAMES) <= names


def load_tracks(
    inputs: Sequence[str | Path], ingest_options: IngestOptions | None = None
) -> tuple[pd.DataFrame, dict[str, Any] | None]:
    """Read the columns of canonical tracks that extraction uses, ingesting raw AIS first.

    Parameters
    ----------
    inputs
        One or more ``tracks.parquet`` files, or raw AIS files in any format ingest reads.
    ingest_options
        Settings for ingesting raw inputs.

    Returns
    -------
    tracks : pandas.DataFrame
        The :data:`~ais_follow.events.core.EXTRACT_COLUMNS` of the canonical tracks.
    ingest_report : dict or None
        The cleaning report when raw inputs were ingested.
    """
    files = expand_inputs(inputs)
    if all(is_tracks_file(p) for p in files):
        frames = [pd.read_parquet(p, columns=list(EXTRACT_COLUMNS)) for p in files]
        return pd.concat(frames, ignore_index=True), None
    prefix = f".aisfollow-extract{TEMP_MARK}{os.getpid()}."  # recover() removes it if killed
    with tempfile.TemporaryDirectory(prefix=prefix) as scratch:
        tracks_path = Path(scratch) / "tracks.parquet"
        report = ingest(files, tracks_path, options=ingest_options)
        return pd.read_parquet(tracks_path, columns=list(EXTRACT_COLUMNS)), report.as_dict()


def _write_table(
    frame: pd.DataFrame, path: Path, tmp: Path, points: tuple[str, str] | None = None
) -> None:
    """Write a table to ``tmp`` in the format ``path`` asks for.

    CSV by suffix, else Parquet; GeoParquet with ``points`` (the longitude and latitude
    columns of the point geometry).
    """
    if path.suffix.lower() == ".csv":
        frame.to_csv(tmp, index=False)
    elif points is not None:
        table = pa.Table.from_pandas(frame, preserve_index=False)
        write_points(table, tmp, *points)
    else:
        frame.to_parquet(tmp, index=False)


FLAT_PROFILE = "flat"
"""``--profile flat``: no stream anywhere (speed through the water = speed over ground)."""


def flat_profile(axis: RiverAxis) -> RiverProfile:
    """A profile without stream over the axis's km range (depth, width and area unknown)."""
    low, high = axis.km_range
    unknown = np.full(2, np.nan)
    values = {"depth_m": unknown, "width_m": unknown, "area_m2": unknown, "stream_ms": np.zeros(2)}
    return RiverProfile(np.array([low, max(high, low + 1e-3)]), None, values, FLAT_PROFILE)


def resolve_river(
    axis_path: str | Path | None, profile_path: str | Path | None
) -> tuple[RiverAxis, RiverProfile, str, str]:
    """Load the axis and the profile that belongs to it.

    Parameters
    ----------
    axis_path
        The axis; ``None``: the bundled Middle Rhine sample.
    profile_path
        The profile; ``"flat"`` for no stream; ``None``: the bundled Middle Rhine profile,
        allowed only with the bundled axis (its stream belongs to that river).

    Returns
    -------
    axis, profile, axis_source, profile_source
        The loaded pair and what to report as their sources.

    Raises
    ------
    ConfigError
        For an own axis without a profile.
    """
    axis_source = str(axis_path or DEFAULT_AXIS)
    axis = load_axis(axis_source)  # a missing or bad axis is the first thing to hear about
    if profile_path is None:
        own_axis = Path(axis_source).resolve() != Path(DEFAULT_AXIS).resolve()
        if own_axis:
            raise ConfigError(
                f"{axis_source}: an own river axis needs its own profile (the bundled one is the "
                "Middle Rhine's stream): give --profile FILE, or --profile flat for no stream"
            )
        profile_path = DEFAULT_PROFILE
    if str(profile_path) == FLAT_PROFILE:
        return axis, flat_profile(axis), axis_source, FLAT_PROFILE
    profile = load_profile(profile_path, km_increases_downstream=axis.km_increases_downstream)
    return axis, profile, axis_source, str(profile_path)


def river_inputs(axis_path: str | Path | None, profile_path: str | Path | None) -> list[Path]:
    """The river files a run reads (for the output checks)."""
    paths = [Path(axis_path or DEFAULT_AXIS)]
    if profile_path is not None and str(profile_path) != FLAT_PROFILE:
        paths.append(Path(profile_path))
    return paths


def check_km_window(config: ExtractConfig, axis: RiverAxis) -> None:
    """Refuse a ``--from-km``/``--to-km`` window that misses the axis."""
    if config.from_km is None and config.to_km is None:
        return
    low, high = axis.km_range
    start = config.from_km if config.from_km is not None else -np.inf
    end = config.to_km if config.to_km is not None else np.inf
    if end < low or start > high:
        raise ConfigError(
            f"--from-km/--to-km [{config.from_km}, {config.to_km}] lies outside the axis "
            f"({axis.source}: km {low:g} to {high:g})"
        )


def check_on_axis(counts: ExtractCounts, config: ExtractConfig, inputs: Sequence) -> None:
    """Warn when many grid positions are off the axis; stop when nearly all are.

    Raises
    ------
    InputError
        When the share off the axis exceeds ``config.off_axis_error_share``.
    """
    if counts.grid_samples == 0:
        return
    off = counts.dropped["beyond_axis_ends"] + counts.dropped["far_from_axis"]
    share = off / counts.grid_samples
    where = ", ".join(map(str, inputs))
    hint = "lat/lon swapped, a wrong CRS, or another river's axis (give --axis)?"
    if share > config.off_axis_error_share:
        raise InputError(where, f"{share:.1%} of the grid positions lie off the axis: {hint}")
    if share > config.off_axis_warn_share:
        warnings.warn(
            AisFollowWarning(f"{where}: {share:.1%} of the grid positions lie off the axis"),
            stacklevel=3,
        )


def check_reporting(counts: ExtractCounts, config: ExtractConfig, inputs: Sequence) -> None:
    """Warn, with settings that work, when the tracks report more sparsely than measured gaps.

    When the median interval between a vessel's consecutive reports exceeds
    ``max_interp_gap_s``, most of the time lies in long report gaps: no vessel is measured
    there, and extraction finds little. The warning names the median and the settings of
    :func:`ais_follow.events.gaps.sparse_settings` for it.
    """
    median = median_interval_s(counts.report_intervals)
    if median is None or median <= config.max_interp_gap_s:
        return
    settings = sparse_settings(median)
    flags = " ".join(
        f"--{k.removesuffix('_s').replace('_', '-')} {v:g}" for k, v in settings.items()
    )
    where = ", ".join(map(str, inputs))
    warnings.warn(
        AisFollowWarning(
            f"{where}: the median report interval is {median:g} s, above max_interp_gap_s "
            f"({config.max_interp_gap_s:g} s), so most positions lie in long report gaps and "
            f"are not measured; for tracks this sparse use {flags} (docs/extract.md, "
            "'Sparse input')"
        ),
        stacklevel=3,
    )


def extract_report(
    counts: ExtractCounts,
    axis_path: str | Path,
    profile_path: str | Path,
    config: ExtractConfig,
    ingest_report: dict[str, Any] | None,
    engine: dict[str, Any],
) -> dict[str, Any]:
    """The run's report: counts by reason, inputs, settings, the ingest report and engine.

    The ingest report's ``output`` is ``None``: raw inputs are ingested into a scratch
    folder that is removed after extraction, so no tracks file is left to name.
    """
    if ingest_report is not None:
        ingest_report = {**ingest_report, "output": None}
    return {
        **counts.as_dict(),
        "axis": str(axis_path),
        "profile": str(profile_path),
        "settings": {k: (str(v) if v is not None else None) for k, v in vars(config).items()},
        "ingest": ingest_report,
        "engine": engine,
        "aisfollow_version": __version__,
    }


def write_results(
    samples: pd.DataFrame,
    summary: pd.DataFrame,
    report: dict[str, Any],
    counts: ExtractCounts,
    out: str | Path,
    summary_path: str | Path | None,
    report_path: str | Path | None,
) -> ExtractResult:
    """Write the samples, the event summary and the report (where paths are given) as one set.

    ``.csv`` paths are written as CSV, any other table as Parquet; the report as JSON. The
    files are committed together (:func:`ais_follow.atomic.output_set`): all new or all old.
    """
    with output_set() as outputs:
        points = ("follower_lon", "follower_lat")
        _write_table(samples, Path(out), outputs.stage(out), points=points)
        if summary_path is not None:
            _write_table(summary, Path(summary_path), outputs.stage(summary_path))
        if report_path is not None:
            payload = json.loads(json.dumps(report, default=str))
            write_json(outputs.stage(report_path), payload)
    return ExtractResult(samples, summary, counts, report)


def run_extract(
    inputs: Sequence[str | Path],
    out: str | Path,
    *,
    axis_path: str | Path | None = None,
    profile_path: str | Path | None = None,
    summary_path: str | Path | None = None,
    report_path: str | Path | None = None,
    config: ExtractConfig | None = None,
    ingest_options: IngestOptions | None = None,
    window_hours: float = WINDOW_HOURS,
) -> ExtractResult:
    """Extract following samples and events, and write them.

    Parameters
    ----------
    inputs
        Tracks or raw AIS files.
    out
        Per-sample output; ``.csv`` for CSV, anything else Parquet.
    axis_path, profile_path
        River axis and profile (default: the illustrative Middle Rhine in ``sample_data``; an
        own axis needs its own profile or ``"flat"``, see :func:`resolve_river`).
    summary_path
        Per-event summary (``.csv`` or Parquet); ``None``: not written.
    report_path
        JSON report of counts; ``None``: not written.
    config
        Extraction settings.
    ingest_options
        Settings for ingesting raw inputs.
    window_hours
        Extraction works in time windows of this length, h (only one window's grid in
        memory; the results are those of one piece, see :mod:`ais_follow.events.windows`).

    Returns
    -------
    ExtractResult
        Samples, summary, counts and the report.
    """
    config = config or ExtractConfig()
    check_outputs(
        [*expand_inputs(inputs), *river_inputs(axis_path, profile_path)],
        {"--out": out, "--summary": summary_path, "--report": report_path},
    )
    axis, profile, axis_source, profile_source = resolve_river(axis_path, profile_path)
    check_km_window(config, axis)
    tracks, ingest_report = load_tracks(inputs, ingest_options)
    if tracks.empty:
        warnings.warn(
            AisFollowWarning(f"{', '.join(map(str, inputs))}: no position reports to extract from"),
            stacklevel=2,
        )
    samples, counts = detect_in_windows(tracks, axis, profile, config, window_hours)
    samples, summary, counts = finish_events(samples, counts, config)
    check_on_axis(counts, config, inputs)
    check_reporting(counts, config, inputs)
    engine = {"name": "pandas", "window_hours": window_hours}
    report = extract_report(counts, axis_source, profile_source, config, ingest_report, engine)
    return write_results(samples, summary, report, counts, out, summary_path, report_path)
