"""The Dask engine: ingest and extract of large archives on a local or remote Dask cluster.

Results are the same as the in-memory (pandas) engine's, because the work is split only
where the pandas code is itself local:

- **ingest** reads every input file as its own task (row rules, then the rows spread over
  vessel buckets and spilled to Parquet), and then applies the track rules to one vessel
  bucket per task, each written as one part of the output dataset (a folder of Parquet
  files). A vessel's reports all sit in one bucket, as in the pandas engine.
- **extract** reads the tracks with ``dask.dataframe``, splits them into time partitions
  (``partition_hours``) whose tracks reach :func:`~ais_follow.events.core.partition_margin_s`
  beyond both ends, detects the following samples of each partition's own window in its
  own task, and numbers the events over all partitions at the end, so that no event is cut
  at a partition edge or counted twice. Every count is taken in the window that owns it.

Partitions are by time only, not by river section: a sample's leader is the nearest
overlapping vessel ahead among the next ``lookahead`` vessels, whatever their distance, so a
cut across the river would change which reason a far-apart pair is dropped for.

Scratch files live next to the output; with a remote cluster (``scheduler``) the inputs,
the output and that folder must be on storage every worker can read and write.
"""

from __future__ import annotations

import contextlib
import math
import os
import shutil
from collections import Counter
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow.parquet as pq

from ais_follow.atomic import scratch_folder, write_json_atomic
from ais_follow.events.core import (
    EXTRACT_COLUMNS,
    ExtractConfig,
    ExtractCounts,
    detect_following,
    finish_events,
    partition_margin_s,
)
from ais_follow.events.job import (
    ExtractResult,
    check_km_window,
    check_on_axis,
    check_reporting,
    extract_report,
    is_tracks_file,
    resolve_river,
    river_inputs,
    write_results,
)
from ais_follow.events.windows import by_vessel, data_windows, window_rows
from ais_follow.ingest.job import (
    BucketSink,
    FileOutcome,
    IngestOptions,
    IngestReport,
    bucket_count,
    clean_bucket,
    effective_options,
    expand_inputs,
    load_parts,
    make_report,
    read_static_to_sink,
    read_to_buckets,
)
from ais_follow.paths import check_outputs
from ais_follow.river.axis import RiverAxis
from ais_follow.river.profile import RiverProfile
from ais_follow.scale.config import DaskOptions
from ais_follow.spill import SPILL_SUFFIX, read_spill, write_spill

StepCallback = Callable[[str, int, int], None]
"""Called with (stage name, tasks done, tasks in the stage)."""


@contextlib.contextmanager
def dask_client(options: DaskOptions) -> Iterator[Any]:
    """A ``distributed.Client``: to ``options.scheduler``, or of a new local cluster.

    The local cluster runs ``options.workers`` processes of one thread (numpy work holds
    the GIL often enough that threads would not scale) and is shut down on exit.
    """
    from distributed import Client, LocalCluster

    if options.scheduler is not None:
        client = Client(options.scheduler)
        try:
            yield client
        finally:
            client.close()
        return
    workers = options.workers or os.cpu_count() or 1
    with (
        LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            memory_limit=options.memory_limit,
            dashboard_address=None,
        ) as cluster,
        Client(cluster) as client,
    ):
        yield client


def _gather(
    client: Any, futures: Sequence[Any], stage: str, step: StepCallback | None
) -> list[Any]:
    """Results of ``futures`` in their order, reporting progress as they complete."""
    from distributed import as_completed

    if step is not None:
        step(stage, 0, len(futures))
        for done, _ in enumerate(as_completed(futures), start=1):
            step(stage, done, len(futures))
    return client.gather(list(futures))


# ---------------------------------------------------------------- ingest


def _read_file_task(
    path: Path, file_index: int, options: IngestOptions, n_buckets: int, scratch: Path
) -> tuple[FileOutcome, list[list[Path]], list[list[Path]]]:
    """Read one file into bucket parts; return its outcome and its parts by bucket."""
    sink = BucketSink(n_buckets, scratch, prefix=f"f{file_index:06d}_")
    outcome = read_to_buckets(path, file_index, options, sink)
    return outcome, _parts(sink, "position"), _parts(sink, "static")


def _read_static_task(
    path: Path, file_index: int, options: IngestOptions, n_buckets: int, scratch: Path
) -> tuple[FileOutcome, list[list[Path]], list[list[Path]]]:
    """Read one static table into bucket parts (static records only)."""
    sink = BucketSink(n_buckets, scratch, prefix=f"s{file_index:06d}_")
    outcome = read_static_to_sink(path, file_index, options, sink)
    return outcome, _parts(sink, "position"), _parts(sink, "static")


def _parts(sink: BucketSink, kind: str) -> list[list[Path]]:
    """The spilled parts of one kind (``position`` or ``static``), by bucket."""
    return [[item for _, k, item in parts if k == kind] for parts in sink.parts]


def _bucket_task(
    bucket: int,
    positions: list[Path],
    statics: list[Path],
    options: IngestOptions,
    file_names: list[str],
    folder: Path,
) -> tuple[int, int, Counter[str], Counter[str]]:
    """Apply the track rules to one bucket and write it as one part of the output."""
    dropped: Counter[str] = Counter()
    altered: Counter[str] = Counter()
    table = clean_bucket(
        load_parts(positions), load_parts(statics), options, file_names, dropped, altered
    )
    pq.write_table(table, folder / f"part-{bucket:05d}.parquet")
    vessels = len(table["vessel_id"].unique())
    return table.num_rows, vessels, dropped, altered


def ingest_dask(
    inputs: Sequence[str | Path],
    out: str | Path,
    client: Any,
    *,
    report_path: str | Path | None = None,
    options: IngestOptions | None = None,
    step: StepCallback | None = None,
) -> IngestReport:
    """Ingest on a Dask cluster; write the tracks as a folder of Parquet parts.

    Parameters
    ----------
    inputs
        AIS files or folders of them.
    out
        Output folder (a Parquet dataset: ``part-NNNNN.parquet``, one per vessel bucket, each
        sorted by vessel and time). It replaces any earlier folder of that name only when
        complete.
    client
        A ``distributed.Client`` (see :func:`dask_client`).
    report_path
        Cleaning report (JSON); the same counts as the pandas engine.
    options
        Run settings.
    step
        Progress callback.

    Returns
    -------
    IngestReport
        The counts, as :func:`ais_follow.ingest.job.ingest` gives them.
    """
    options = effective_options(options or IngestOptions())
    files = expand_inputs(inputs)
    out = Path(out)
    check_outputs(
        [*files, *options.static_files], {"--out": out, "--report": report_path}, ["--out"]
    )
    workers = max(len(client.scheduler_info().get("workers", {})), 1)
    n_buckets = bucket_count(files, options, at_least=workers)
    out.parent.mkdir(parents=True, exist_ok=True)
    scratch = scratch_folder(out.parent, f"{out.name}.scratch")
    try:
        read = [
            client.submit(_read_file_task, p, i, options, n_buckets, scratch, pure=False)
            for i, p in enumerate(files)
        ]
        read += [
            client.submit(
                _read_static_task, Path(p), len(files) + k, options, n_buckets, scratch, pure=False
            )
            for k, p in enumerate(options.static_files)
        ]
        results = _gather(client, read, "reading", step)
        outcomes = [r[0] for r in results]
        staging = scratch / "parts"
        staging.mkdir()
        names = [str(p) for p in files]
        buckets = [
            client.submit(
                _bucket_task,
                b,
                [p for r in results for p in r[1][b]],
                [p for r in results for p in r[2][b]],
                options,
                names,
                staging,
                pure=False,
            )
            for b in range(n_buckets)
        ]
        done = _gather(client, buckets, "track rules", step)
        _replace_folder(staging, out)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    dropped: Counter[str] = Counter()
    altered: Counter[str] = Counter()
    for outcome in outcomes:
        dropped.update(outcome.dropped)
        altered.update(outcome.altered)
    for _, _, d, a in done:
        dropped.update(d)
        altered.update(a)
    rows_out = sum(r[0] for r in done)
    vessels = sum(r[1] for r in done)
    report = make_report(files, outcomes, rows_out, vessels, dropped, altered, options, out)
    report.settings["engine"] = "dask"
    if report_path is not None:
        write_json_atomic(report_path, report.as_dict())
    return report


def _replace_folder(staging: Path, out: Path) -> None:
    """Move a complete ``staging`` folder to ``out``, replacing an earlier result whole."""
    if out.exists():
        old = out.with_name(f".{out.name}.old-{os.getpid()}")
        os.replace(out, old)
        os.replace(staging, out)
        if old.is_dir():
            shutil.rmtree(old, ignore_errors=True)
        else:
            old.unlink(missing_ok=True)
    else:
        os.replace(staging, out)


# ---------------------------------------------------------------- extract


def _spill_task(
    frame: pd.DataFrame,
    index: int,
    windows: list[tuple[int, int]],
    margin_ns: int,
    folder: Path,
) -> set[str]:
    """Write the rows of one input partition that each time window needs.

    A window needs its rows from ``margin_ns`` before to ``margin_ns`` after it, and, as
    anchors, each vessel's nearest positioned report below and above that range: a report
    gap that spans the range edge (an outage) then still shows as a gap, and its skipped
    grid steps are counted in the window that owns them. Returns the partition's vessel ids.
    """
    t_ns = frame["time"].dt.as_unit("ns").array.asi8
    vessels = by_vessel(frame, t_ns)
    for k, window in enumerate(windows):
        needed = window_rows(t_ns, vessels, window, margin_ns)
        if len(needed):
            (folder / f"w{k:05d}").mkdir(exist_ok=True)
            write_spill(frame.iloc[needed], folder / f"w{k:05d}" / f"p{index:06d}{SPILL_SUFFIX}")
    return set(frame["vessel_id"].unique())


def _window_task(
    folder: Path,
    window_ns: tuple[int, int],
    margin_ns: int,
    axis: RiverAxis,
    profile: RiverProfile,
    config: ExtractConfig,
) -> tuple[pd.DataFrame, ExtractCounts]:
    """Following samples and counts of one time window."""
    tracks = read_spill(sorted(folder.glob(f"p*{SPILL_SUFFIX}")))
    tracks = _nearest_anchors(tracks, window_ns[0] - margin_ns, window_ns[1] + margin_ns)
    core_s = (window_ns[0] / 1e9, window_ns[1] / 1e9)
    return detect_following(tracks, axis, profile, config, core_s=core_s)


def _nearest_anchors(tracks: pd.DataFrame, low: int, high: int) -> pd.DataFrame:
    """The rows in ``[low, high)`` (ns), plus each vessel's nearest anchor on either side.

    Every partition sent its own anchors; only the nearest on each side is the true
    neighbour of the vessel's reports in the range.
    """
    t_ns = tracks["time"].dt.as_unit("ns").array.asi8
    inside = (t_ns >= low) & (t_ns < high)
    positioned = tracks[["lat", "lon"]].notna().all(axis=1).to_numpy()
    outside = tracks.loc[~inside & positioned].sort_values("time", kind="stable")
    before = outside[outside["time"].dt.as_unit("ns").array.asi8 < low]
    after = outside.drop(before.index)
    nearest = [before.drop_duplicates("vessel_id", keep="last"), after.drop_duplicates("vessel_id")]
    return pd.concat([tracks.loc[inside], *nearest], ignore_index=True)


def _window_keys(time: pd.Series, partition_ns: int) -> pd.Series:
    """The occupied windows (``t_ns // partition_ns``) of one partition's timed reports."""
    t_ns = time.dropna().dt.as_unit("ns").array.asi8
    return pd.Series(np.unique(t_ns // partition_ns), dtype="int64")


def _read_tracks(files: Sequence[Path]) -> Any:
    import dask.dataframe as dd

    return dd.read_parquet([str(p) for p in files], columns=list(EXTRACT_COLUMNS))


def extract_dask(
    inputs: Sequence[str | Path],
    out: str | Path,
    client: Any,
    *,
    axis_path: str | Path | None = None,
    profile_path: str | Path | None = None,
    summary_path: str | Path | None = None,
    report_path: str | Path | None = None,
    config: ExtractConfig | None = None,
    ingest_options: IngestOptions | None = None,
    dask_options: DaskOptions | None = None,
    step: StepCallback | None = None,
) -> ExtractResult:
    """Extract following samples and events on a Dask cluster.

    Parameters are those of :func:`ais_follow.events.job.run_extract`, plus the ``client``
    (see :func:`dask_client`), ``dask_options`` (``partition_hours``) and a progress
    ``step`` callback. Raw AIS inputs are ingested first with :func:`ingest_dask`. The
    samples, summary and report are the same as the pandas engine's.
    """
    config = config or ExtractConfig()
    dask_options = dask_options or DaskOptions()
    files = expand_inputs(inputs)
    check_outputs(
        [*files, *river_inputs(axis_path, profile_path)],
        {"--out": out, "--summary": summary_path, "--report": report_path},
    )
    axis, profile, axis_source, profile_source = resolve_river(axis_path, profile_path)
    check_km_window(config, axis)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    scratch = scratch_folder(out.parent, f"{out.name}.scratch")
    ingest_report = None
    try:
        if not all(is_tracks_file(p) for p in files):
            tracks_dir = scratch / "tracks"
            report = ingest_dask(files, tracks_dir, client, options=ingest_options, step=step)
            ingest_report = report.as_dict()
            files = sorted(tracks_dir.glob("*.parquet"))
        samples, counts = _extract_partitions(
            files, scratch, client, axis, profile, config, dask_options, step
        )
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    samples, summary, counts = finish_events(samples, counts, config)
    check_on_axis(counts, config, inputs)
    check_reporting(counts, config, inputs)
    engine = {"name": "dask", "partition_hours": dask_options.partition_hours}
    report = extract_report(counts, axis_source, profile_source, config, ingest_report, engine)
    return write_results(samples, summary, report, counts, out, summary_path, report_path)


def _extract_partitions(
    files: Sequence[Path],
    scratch: Path,
    client: Any,
    axis: RiverAxis,
    profile: RiverProfile,
    config: ExtractConfig,
    options: DaskOptions,
    step: StepCallback | None,
) -> tuple[pd.DataFrame, ExtractCounts]:
    """Split tracks into time windows with margins, and detect each window's samples."""
    import dask

    tracks = _read_tracks(files)
    partition_ns = int(options.partition_hours * 3.6e12)
    keys = client.compute(tracks["time"].map_partitions(_window_keys, partition_ns), sync=True)
    if len(keys) == 0:
        return detect_following(
            pd.read_parquet(files[0], columns=list(EXTRACT_COLUMNS)).iloc[:0], axis, profile, config
        )
    windows = data_windows(keys.to_numpy(), partition_ns)
    margin_ns = int(math.ceil(partition_margin_s(config)) * 1e9)
    spill = scratch / "windows"
    spill.mkdir()
    parts = tracks.to_delayed()
    spill_one = dask.delayed(_spill_task)
    spilled = [spill_one(part, i, windows, margin_ns, spill) for i, part in enumerate(parts)]
    vessels = set().union(*_gather(client, client.compute(spilled), "partitioning", step))
    axis_f, profile_f = client.scatter([axis, profile], broadcast=True)
    used = sorted(int(p.name[1:]) for p in spill.iterdir() if p.is_dir())
    futures = [
        client.submit(
            _window_task,
            spill / f"w{k:05d}",
            windows[k],
            margin_ns,
            axis_f,
            profile_f,
            config,
            pure=False,
        )
        for k in used
    ]
    results = _gather(client, futures, "detecting", step)
    counts = ExtractCounts(vessels_in=len(vessels))
    frames = []
    for window_samples, window_counts in results:
        counts.add(window_counts)
        frames.append(window_samples)
    return pd.concat(frames, ignore_index=True), counts
