"""Ingest throughput against a bare pyarrow read of the same CSV, and peak memory.

Usage::

    .venv/bin/python benchmarks/ingest.py [--rows 2000000] [--vessels 2000] [--keep DIR]

Generates a MarineCadastre-layout CSV of ``--rows`` reports (vessels moving on straight
lines, reports every 10 s, shuffled in blocks so a few arrive out of order), then times in
this process:

- ``pyarrow.csv.read_csv`` of the file (all columns, type inference, threads): the baseline;
- ``ais_follow.ingest.job.ingest`` of the same file to Parquet (detection, parsing, cleaning,
  sorting, static join, writing).

and prints rows/s and the ratio; then, as whole processes, ``aisfollow ingest`` of the file
against ``python -c "import pyarrow.csv; pyarrow.csv.read_csv(f)"``. Peak memory of each is
measured in a fresh subprocess (``VmHWM``), so the two do not share a heap.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.csv as pa_csv

HEADER = (
    "MMSI,BaseDateTime,LAT,LON,SOG,COG,Heading,VesselName,IMO,CallSign,VesselType,Status,"
    "Length,Width,Draft,Cargo,TransceiverClass"
)


def generate(path: Path, n_rows: int, n_vessels: int, seed: int = 0) -> None:
    """Write a MarineCadastre-layout CSV of ``n_rows`` synthetic reports."""
    rng = np.random.default_rng(seed)
    per_vessel = int(np.ceil(n_rows / n_vessels))
    vessel = np.repeat(np.arange(n_vessels), per_vessel)[:n_rows]
    step = np.tile(np.arange(per_vessel), n_vessels)[:n_rows]
    start = rng.integers(0, 3600, n_vessels)
    t = np.datetime64("2024-05-01T00:00:00") + (start[vessel] + 10 * step).astype("timedelta64[s]")
    speed = rng.uniform(2.0, 6.0, n_vessels)
    lat = 49.9 + rng.uniform(0, 0.5, n_vessels)[vessel] + speed[vessel] * 10 * step / 111_195.0
    lon = 7.5 + rng.uniform(0, 0.3, n_vessels)[vessel] + rng.normal(0, 2e-5, n_rows)
    order = np.argsort(t.astype(np.int64) + rng.integers(0, 20, n_rows), kind="stable")
    table = pa.table(
        {
            "MMSI": (211_000_000 + vessel)[order],
            "BaseDateTime": pa.array(t[order].astype("datetime64[s]").astype(str)),
            "LAT": np.round(lat[order], 6),
            "LON": np.round(lon[order], 6),
            "SOG": np.round(speed[vessel][order] / 0.514444, 1),
            "COG": np.round(rng.uniform(0, 359.9, n_rows), 1),
            "Heading": rng.integers(0, 360, n_rows),
            "VesselName": pa.array(["SHIP"] * n_rows),
            "IMO": pa.array([""] * n_rows),
            "CallSign": pa.array(["CALL"] * n_rows),
            "VesselType": np.full(n_rows, 79),
            "Status": np.zeros(n_rows, dtype=int),
            "Length": np.full(n_rows, 110),
            "Width": np.full(n_rows, 11),
            "Draft": np.full(n_rows, 2.8),
            "Cargo": np.full(n_rows, 70),
            "TransceiverClass": pa.array(["A"] * n_rows),
        }
    )
    pa_csv.write_csv(table, path, write_options=pa_csv.WriteOptions(quoting_style="none"))


def _child(mode: str, path: str, out: str) -> None:
    started = time.perf_counter()
    if mode == "pyarrow":
        rows = pa_csv.read_csv(path).num_rows
    else:
        from ais_follow.ingest.job import ingest

        rows = ingest([path], out).rows_in
    elapsed = time.perf_counter() - started
    print(json.dumps({"rows": rows, "seconds": elapsed, "peak_mib": _peak_rss_mib()}))


def _peak_rss_mib() -> float:
    """High-water resident memory of this process (VmHWM, reset at exec unlike ru_maxrss)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def _measure(mode: str, path: Path, out: Path) -> dict:
    result = subprocess.run(
        [sys.executable, __file__, "--child", mode, str(path), str(out)],
        check=True,
        capture_output=True,
        text=True,
    )
    return json.loads(result.stdout.strip().splitlines()[-1])


def _in_process(path: Path, out: Path) -> tuple[float, float]:
    from ais_follow.ingest.job import ingest

    started = time.perf_counter()
    pa_csv.read_csv(path)
    baseline = time.perf_counter() - started
    started = time.perf_counter()
    ingest([path], out)
    return baseline, time.perf_counter() - started


def _whole_processes(path: Path, out: Path) -> tuple[float, float]:
    """Wall time of the CLI run as a user runs it, and of a bare pyarrow read, both as processes.

    ``aisfollow ingest`` (CLI start, imports, read, rules, Parquet write) against ``python -c
    "import pyarrow.csv; pyarrow.csv.read_csv(f)"``, the same interpreter.
    """
    commands = (
        [sys.executable, "-c", f"import pyarrow.csv; pyarrow.csv.read_csv({str(path)!r})"],
        [sys.executable, "-m", "aisfollow_cli.main", "ingest", str(path), "--out", str(out), "-q"],
    )
    times = []
    for command in commands:
        started = time.perf_counter()
        subprocess.run(command, check=True, capture_output=True)
        times.append(time.perf_counter() - started)
    return times[0], times[1]


def main() -> None:
    """Run the benchmark and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rows", type=int, default=2_000_000)
    parser.add_argument("--vessels", type=int, default=2_000)
    parser.add_argument("--keep", type=Path, default=None, help="keep files in this folder")
    args = parser.parse_args()
    folder = args.keep or Path(tempfile.mkdtemp(prefix="aisfollow-bench-"))
    folder.mkdir(parents=True, exist_ok=True)
    csv_path, out = folder / "reports.csv", folder / "tracks.parquet"
    generate(csv_path, args.rows, args.vessels)
    size_mib = csv_path.stat().st_size / 2**20
    baseline_s, ingest_s = _in_process(csv_path, out)
    arrow_mem = _measure("pyarrow", csv_path, out)
    ingest_mem = _measure("ingest", csv_path, out)
    print(f"input: {args.rows:,} rows, {size_mib:,.0f} MiB CSV, {args.vessels:,} vessels")
    print(f"{'':24s}{'seconds':>10s}{'rows/s':>14s}{'peak MiB':>10s}")
    for name, seconds, mem in (
        ("pyarrow read_csv", baseline_s, arrow_mem),
        ("aisfollow ingest", ingest_s, ingest_mem),
    ):
        print(f"{name:24s}{seconds:10.2f}{args.rows / seconds:14,.0f}{mem['peak_mib']:10,.0f}")
    print(f"in process: ingest / pyarrow read {ingest_s / baseline_s:.2f}x (goal <= 2.5x)")
    arrow_proc_s, ingest_proc_s = _whole_processes(csv_path, out)
    print(
        f"whole processes: aisfollow ingest {ingest_proc_s:.2f} s / python -c pyarrow read "
        f"{arrow_proc_s:.2f} s = {ingest_proc_s / arrow_proc_s:.2f}x (goal <= 3x)"
    )


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        _child(*sys.argv[2:5])
    else:
        main()
