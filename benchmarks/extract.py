"""Extraction time for a synthetic day of Middle Rhine traffic, beside ingest of the same input.

Usage::

    .venv/bin/python benchmarks/extract.py [--vessels-per-day 320] [--hours 24] [--seed 0]

Generates the day with ``aisfollow synth`` (Parquet), then times, in this process, ``ingest``
of the AIS (the baseline: reading, cleaning, sorting, writing) and ``extract_events`` on the
ingested tracks, and scores the extraction against the truth. Target: under 30 s on 2 cores
for at least 300 vessels and 500 000 reports.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import pandas as pd

from ais_follow.events.core import extract_events
from ais_follow.events.job import DEFAULT_AXIS, DEFAULT_PROFILE
from ais_follow.ingest.job import ingest
from ais_follow.river.axis import load_axis
from ais_follow.river.profile import load_profile
from ais_follow.synth.config import SynthConfig, TrafficConfig
from ais_follow.synth.job import score_extraction, synthesise


def main() -> None:
    """Run the benchmark and print the figures."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--vessels-per-day", type=float, default=320.0)
    parser.add_argument("--hours", type=float, default=24.0)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    axis, profile = load_axis(DEFAULT_AXIS), load_profile(DEFAULT_PROFILE)
    folder = Path(tempfile.mkdtemp(prefix="aisfollow-bench-"))
    started = time.perf_counter()
    traffic = TrafficConfig(hours=args.hours, seed=args.seed, vessels_per_day=args.vessels_per_day)
    summary = synthesise(folder, axis, profile, SynthConfig(traffic=traffic))
    synth_s = time.perf_counter() - started
    started = time.perf_counter()
    ingest([folder / "ais.parquet"], folder / "tracks.parquet")
    ingest_s = time.perf_counter() - started
    tracks = pd.read_parquet(folder / "tracks.parquet")
    started = time.perf_counter()
    samples, _, counts = extract_events(tracks, axis, profile)
    extract_s = time.perf_counter() - started
    score = score_extraction(samples, pd.read_parquet(folder / "truth.parquet"))
    print(
        f"input: {summary['reports']:,} reports of {summary['vessels']} vessels, {args.hours:g} h"
    )
    print(f"synth (not timed against):  {synth_s:6.1f} s")
    print(f"ingest of the same input:   {ingest_s:6.2f} s")
    print(
        f"extract_events:             {extract_s:6.2f} s "
        f"({summary['reports'] / extract_s:,.0f} reports/s)"
    )
    print(f"ratio extract / ingest:     {extract_s / ingest_s:.2f}")
    print(
        f"following samples {counts.following_samples:,}, events {counts.events}, "
        f"recall {score['recall']:.3f}, false share {score['false_share']:.3f}"
    )
    print("target: extract under 30 s")


if __name__ == "__main__":
    main()
