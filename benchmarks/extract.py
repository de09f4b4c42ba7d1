"""Extraction time for a day of Middle Rhine traffic, beside ingest of the same input.

Usage::

    .venv/bin/python benchmarks/extract.py [--vessels 300] [--step 5]

Until the synthetic traffic generator (``aisfollow synth``) lands, this builds a simple day
itself: vessels entering at both ends of the illustrative Middle Rhine axis at random times,
in two lanes by direction (with scatter), at constant speeds over ground, some released in
platoons so that following occurs; reports every ``--step`` s with a few metres of GPS noise.
It writes them as canonical tracks (Parquet) and times, in this process, ``ingest`` of those
tracks (the baseline: reading, cleaning, sorting, writing) and ``extract_events`` on them.
Target: under 30 s on 2 cores for >= 300 vessels and >= 500 000 reports.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

from ais_follow.events import extract_events
from ais_follow.extract import DEFAULT_AXIS, DEFAULT_PROFILE
from ais_follow.ingest import ingest
from ais_follow.river_axis import load_axis
from ais_follow.river_profile import load_profile
from ais_follow.schema import TRACK_COLUMN_NAMES


def generate(n_vessels: int, step_s: float, seed: int = 0) -> pd.DataFrame:
    """A day of constant-speed traffic on the sample axis as canonical tracks."""
    rng = np.random.default_rng(seed)
    axis = load_axis(DEFAULT_AXIS)
    km_lo, km_hi = axis.km_range
    frames = []
    for i in range(n_vessels):
        downstream = i % 2 == 0
        speed = rng.uniform(2.5, 5.0) * (1 if downstream else -1)
        # platoons: every fourth vessel enters 5 to 15 minutes after the one two before it
        start = rng.uniform(0, 20 * 3600) if i % 4 < 2 else frames[-2][1] + rng.uniform(300, 900)
        if i % 4 >= 2:
            speed = frames[-2][2] + rng.uniform(-0.1, 0.1)
        duration = (km_hi - km_lo) * 1000 / abs(speed)
        t = np.arange(0.0, duration, step_s)
        km = (km_lo if downstream else km_hi) + speed * t / 1000
        lane = (-35.0 if downstream else 35.0) + rng.normal(0, 8)
        x, y = axis.xy_at(km, np.full(len(km), lane))
        x, y = x + rng.normal(0, 3, len(x)), y + rng.normal(0, 3, len(y))
        lon, lat = axis.to_lonlat(x, y)
        cog = (axis.bearing_at(km) + (0 if downstream else 180)) % 360
        frames.append((t, start, speed, lat, lon, cog, i))
    rows = []
    for t, start, speed, lat, lon, cog, i in frames:
        length = rng.uniform(80, 135)
        rows.append(
            pd.DataFrame(
                {
                    "vessel_id": f"v{i:04d}",
                    "time": pd.Timestamp("2024-05-01", tz="UTC")
                    + pd.to_timedelta(start + t, unit="s"),
                    "lat": lat,
                    "lon": lon,
                    "sog_ms": np.round(abs(speed) / 0.0514444) * 0.0514444,
                    "cog_deg": np.round(cog, 1),
                    "heading_deg": np.round(cog),
                    "to_bow_m": round(length * 0.75),
                    "to_stern_m": round(length * 0.25),
                    "to_port_m": 5.0,
                    "to_starboard_m": 6.0,
                    "length_m": round(length),
                    "beam_m": 11.0,
                    "draught_m": 2.5,
                    "ship_type": 79,
                    "eri_ship_type": 8010,
                    "source": "benchmark",
                }
            )
        )
    return pd.concat(rows, ignore_index=True)[list(TRACK_COLUMN_NAMES)]


def main() -> None:
    """Run the benchmark and print the figures."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--vessels", type=int, default=300)
    parser.add_argument("--step", type=float, default=5.0)
    args = parser.parse_args()
    tracks = generate(args.vessels, args.step)
    folder = Path(tempfile.mkdtemp(prefix="aisfollow-bench-"))
    tracks_path = folder / "day.parquet"
    tracks.to_parquet(tracks_path, index=False)
    axis, profile = load_axis(DEFAULT_AXIS), load_profile(DEFAULT_PROFILE)
    started = time.perf_counter()
    ingest([tracks_path], folder / "tracks.parquet")
    ingest_s = time.perf_counter() - started
    cleaned = pd.read_parquet(folder / "tracks.parquet")
    started = time.perf_counter()
    _, _, counts = extract_events(cleaned, axis, profile)
    extract_s = time.perf_counter() - started
    print(f"input: {len(tracks):,} reports of {args.vessels} vessels over one day")
    print(f"ingest of the same input: {ingest_s:6.2f} s")
    print(
        f"extract_events:           {extract_s:6.2f} s ({len(tracks) / extract_s:,.0f} reports/s)"
    )
    print(f"ratio extract / ingest:   {extract_s / ingest_s:.2f}")
    print(
        f"grid samples {counts.grid_samples:,}, following samples {counts.following_samples:,}, "
        f"events {counts.events}"
    )
    print("target: extract under 30 s")


if __name__ == "__main__":
    main()
