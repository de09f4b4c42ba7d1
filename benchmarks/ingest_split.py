"""Ingest with the input held as one vessel bucket or split in two, as ratios to a pyarrow read.

Usage::

    .venv/bin/python benchmarks/ingest_split.py [--rows 1000000] [--vessels 1000] [--rounds 3]

Generates a MarineCadastre-layout CSV (``benchmarks/ingest.py``'s generator) small enough to
stay in memory, then per round times, in this process: ``pyarrow.csv.read_csv`` of it (the
baseline), ingest as one bucket (``split_reports`` above the input) and ingest split into
``bucket_threads`` buckets (the default), and prints each time and its ratio to the round's
read.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import pyarrow.csv as pa_csv

sys.path.insert(0, str(Path(__file__).parent))
from ingest import generate

from ais_follow.ingest.config import IngestOptions
from ais_follow.ingest.job import ingest


def main() -> None:
    """Run the rounds and print one JSON line per round."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rows", type=int, default=1_000_000)
    parser.add_argument("--vessels", type=int, default=1_000)
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    settings = {"one_bucket": IngestOptions(split_reports=10**12), "split": IngestOptions()}
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "mc.csv"
        generate(path, args.rows, args.vessels)
        for round_ in range(args.rounds):
            started = time.perf_counter()
            pa_csv.read_csv(path)
            row = {"round": round_, "pyarrow_s": time.perf_counter() - started}
            for name, options in settings.items():
                started = time.perf_counter()
                ingest([path], Path(folder) / f"{name}.parquet", options=options)
                row[f"{name}_s"] = time.perf_counter() - started
                row[f"{name}_ratio"] = row[f"{name}_s"] / row["pyarrow_s"]
            print(json.dumps({k: round(v, 2) for k, v in row.items()}))


if __name__ == "__main__":
    main()
