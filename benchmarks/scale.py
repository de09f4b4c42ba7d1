"""Ingest + extract at archive scale: the pandas engine against the Dask engine.

Usage::

    .venv/bin/python benchmarks/scale.py [--millions 1,5,10] [--workers 1,2] [--keep DIR]

Generates one synthetic Middle Rhine day with ``aisfollow synth`` (Parquet, about 0.96
million reports at 320 vessels a day), then writes as many day files as each size needs by
shifting the day by whole days and giving its vessels new ids (``<id>d<k>``), so every size
is a folder of daily AIS files. For each size the pandas engine, and the Dask engine with
each worker count of ``--workers``, run in a fresh subprocess each: ``ingest`` of the folder
and ``extract`` of the tracks; the parent samples the resident memory of that process and
all its children (the Dask workers) every 0.1 s. Printed: wall times (ingest, extract, both)
and peak memory per run, each Dask run's ratios to the pandas run of the same benchmark
(whole, extract alone, memory), and whether its event samples equal the pandas engine's.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import pandas as pd
import psutil

GIB = 1 << 30


def make_days(folder: Path, millions: float, day: pd.DataFrame) -> list[Path]:
    """Write day files until they hold ``millions`` million reports; return them."""
    folder.mkdir(parents=True, exist_ok=True)
    target = int(millions * 1e6)
    files, total, k = [], 0, 0
    while total < target:
        part = day.iloc[: target - total] if target - total < len(day) else day
        shifted = part.assign(
            vessel_id=part["vessel_id"].astype(str) + f"d{k}",
            time=part["time"] + pd.Timedelta(days=k),
        )
        path = folder / f"ais_day{k:03d}.parquet"
        if not path.exists():
            shifted.to_parquet(path, index=False)
        files.append(path)
        total += len(part)
        k += 1
    return files


def run_engine(engine: str, inputs: Path, out: Path, workers: int) -> dict[str, float]:
    """Ingest and extract in this process (the subprocess side)."""
    from ais_follow.events.job import run_extract
    from ais_follow.ingest.job import ingest
    from ais_follow.scale.config import DaskOptions
    from ais_follow.scale.dask_engine import dask_client, extract_dask, ingest_dask

    out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    if engine == "pandas":
        report = ingest([inputs], out / "tracks.parquet")
        ingest_s = time.perf_counter() - started
        result = run_extract([out / "tracks.parquet"], out / "samples.parquet")
    else:
        with dask_client(DaskOptions(workers=workers)) as client:
            report = ingest_dask([inputs], out / "tracks", client)
            ingest_s = time.perf_counter() - started
            result = extract_dask([out / "tracks"], out / "samples.parquet", client)
    return {
        "reports": report.rows_in,
        "ingest_s": ingest_s,
        "total_s": time.perf_counter() - started,
        "events": result.counts.events,
    }


def measure(engine: str, inputs: Path, out: Path, workers: int) -> dict[str, float]:
    """Run one engine in a subprocess, sampling the memory of its process tree."""
    command = [sys.executable, __file__, "--child", engine, str(inputs), str(out), str(workers)]
    process = subprocess.Popen(command, stdout=subprocess.PIPE, text=True)
    peak = 0
    done = threading.Event()

    def sample() -> None:
        nonlocal peak
        root = psutil.Process(process.pid)
        while not done.is_set():
            try:
                tree = [root, *root.children(recursive=True)]
                peak = max(peak, sum(p.memory_info().rss for p in tree if p.is_running()))
            except psutil.Error:
                pass
            time.sleep(0.1)

    thread = threading.Thread(target=sample, daemon=True)
    thread.start()
    output, _ = process.communicate()
    done.set()
    thread.join()
    if process.returncode != 0:
        raise SystemExit(f"{engine} run failed ({process.returncode})")
    figures = json.loads(output.strip().splitlines()[-1])
    figures["peak_gib"] = peak / GIB
    return figures


def main() -> None:
    """Run the benchmark and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--millions", default="1,5,10")
    parser.add_argument(
        "--workers", default="2", help="comma-separated worker counts of the Dask engine"
    )
    parser.add_argument("--keep", type=Path, default=None)
    parser.add_argument("--engines", default="pandas,dask", help="comma-separated")
    parser.add_argument("--child", nargs=4, default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        engine, inputs, out, workers = args.child
        print(json.dumps(run_engine(engine, Path(inputs), Path(out), int(workers))))
        return
    from ais_follow.events.job import DEFAULT_AXIS, DEFAULT_PROFILE
    from ais_follow.river.axis import load_axis
    from ais_follow.river.profile import load_profile
    from ais_follow.synth.config import SynthConfig, TrafficConfig
    from ais_follow.synth.job import synthesise

    base = args.keep or Path(tempfile.mkdtemp(prefix="aisfollow-scale-"))
    day_folder = base / "day"
    if not (day_folder / "ais.parquet").exists():
        traffic = TrafficConfig(hours=24, seed=0, vessels_per_day=320)
        synthesise(
            day_folder, load_axis(DEFAULT_AXIS), load_profile(DEFAULT_PROFILE), SynthConfig(traffic)
        )
    day = pd.read_parquet(day_folder / "ais.parquet")
    worker_counts = [int(w) for w in str(args.workers).split(",")]
    runs = [
        (engine, w)
        for engine in args.engines.split(",")
        for w in (worker_counts if engine == "dask" else [0])
    ]
    rows = []
    for millions in (float(m) for m in args.millions.split(",")):
        inputs = base / f"in_{millions:g}M"
        make_days(inputs, millions, day)
        figures = {}
        for engine, workers in runs:
            name = engine if engine == "pandas" else f"dask, {workers} worker{'s' * (workers > 1)}"
            out = base / f"out_{millions:g}M_{engine}{workers or ''}"
            figures[name] = measure(engine, inputs, out, workers)
            figures[name]["samples"] = out / "samples.parquet"
        rows.append((millions, figures))
        print(f"{millions:g} M done", file=sys.stderr)
    print(f"\nworkers: {args.workers}; files in {base}\n")
    print(
        "| reports | engine | ingest s | extract s | ingest+extract s | peak GiB | events | "
        "time / pandas | extract time / pandas | memory / pandas | samples identical |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for _millions, figures in rows:
        p = figures.get("pandas")
        truth = pd.read_parquet(p["samples"]) if p is not None else None
        for name, f in figures.items():
            both = name != "pandas" and p is not None
            extract_s = f["total_s"] - f["ingest_s"]
            ratios = (
                (
                    f"{f['total_s'] / p['total_s']:.2f}",
                    f"{extract_s / (p['total_s'] - p['ingest_s']):.2f}",
                    f"{f['peak_gib'] / p['peak_gib']:.2f}",
                    str(truth.equals(pd.read_parquet(f["samples"]))),
                )
                if both
                else ("", "", "", "")
            )
            print(
                f"| {f['reports']:,} | {name} | {f['ingest_s']:.1f} | {extract_s:.1f} | "
                f"{f['total_s']:.1f} | {f['peak_gib']:.2f} | {f['events']:,} | "
                + " | ".join(ratios)
                + " |"
            )


if __name__ == "__main__":
    main()
