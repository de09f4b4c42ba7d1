"""Quality figures of extraction and fit on the bundled synthetic day (no timings).

Usage::

    .venv/bin/python benchmarks/extract_quality.py [--out FILE.json]

Scores the extractor against the synthetic truth (``sample_data/synthetic/truth.parquet``)
and prints, for ``docs/extract.md`` and ``docs/fit-reward.md``:

- **gap cap**: the plain, truncated (at t_max) and cap-aware fits at ``--max-gap`` 3000 and
  10000 m, with recall and false share against the truth;
- **hysteresis**: events and the bootstrap interval of the cap-aware mu for event bridges
  of one grid step (none) up to 600 s;
- **sparse input**: the day thinned to one report per vessel every 1, 5, 10 and 15 minutes
  (a random phase per vessel), extracted with :func:`ais_follow.events.gaps.sparse_settings`.

Recall is the share of the truth's following samples found with the same follower, leader
and time; the false share is the share of extracted samples that are not in the truth.
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
import warnings
from pathlib import Path

import numpy as np
import pandas as pd

from ais_follow.events.core import ExtractConfig, extract_events, label_events
from ais_follow.events.gaps import sparse_settings
from ais_follow.events.job import resolve_river
from ais_follow.ingest.job import ingest
from ais_follow.reward.fit import (
    bootstrap_ci,
    fit_capped_lognormal,
    fit_lognormal,
    fit_truncated_lognormal,
    in_range,
    sample_bounds,
)
from ais_follow.synth.job import score_extraction

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "sample_data" / "synthetic"
T_MAX_S = 1000.0


def fits(samples: pd.DataFrame) -> dict[str, float]:
    """Plain, truncated and cap-aware mu and sigma of the samples' time gaps."""
    t = samples["time_gap_s"].to_numpy(float)
    keep = in_range(t, T_MAX_S)
    t = t[keep]
    cap = sample_bounds(t, samples["time_gap_cap_s"].to_numpy(float)[keep], T_MAX_S)
    out = {}
    for name, fit in (
        ("plain", fit_lognormal(t)),
        ("truncated", fit_truncated_lognormal(t, T_MAX_S)),
        ("cap_aware", fit_capped_lognormal(t, cap)),
    ):
        out[f"{name}_mu"], out[f"{name}_sigma"] = round(fit.mu, 3), round(fit.sigma, 3)
    return out


def thin(tracks: pd.DataFrame, every_s: float, seed: int = 0) -> pd.DataFrame:
    """One report per vessel every ``every_s`` (the first of each slot; a phase per vessel)."""
    t_s = tracks["time"].astype("int64") // 10**9
    rng = np.random.default_rng(seed)
    phase = tracks["vessel_id"].map(
        {v: rng.uniform(0, every_s) for v in tracks["vessel_id"].unique()}
    )
    slot = (t_s + phase) // every_s
    return tracks.loc[~pd.DataFrame({"v": tracks["vessel_id"], "s": slot}).duplicated()]


def scored(tracks, axis, profile, truth, config) -> tuple[pd.DataFrame, dict]:
    samples, _, counts = extract_events(tracks, axis, profile, config)
    score = score_extraction(samples, truth)
    row = {
        "recall": round(score["recall"], 3),
        "false_share": round(score["false_share"], 3),
        "samples": len(samples),
        "events": counts.events,
    }
    return samples, row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    warnings.simplefilter("ignore")
    with tempfile.TemporaryDirectory() as scratch:
        tracks_path = Path(scratch) / "tracks.parquet"
        ingest([SAMPLE / "ais.parquet"], tracks_path)
        tracks = pd.read_parquet(tracks_path)
    truth = pd.read_parquet(SAMPLE / "truth.parquet")
    axis, profile, *_ = resolve_river(None, None)
    result: dict[str, list] = {"gap_cap": [], "hysteresis": [], "sparse": []}
    for max_gap_m in (3000.0, 10_000.0):
        samples, row = scored(tracks, axis, profile, truth, ExtractConfig(max_gap_m=max_gap_m))
        result["gap_cap"].append({"max_gap_m": max_gap_m, **row, **fits(samples)})
    base = ExtractConfig()
    samples, _ = scored(tracks, axis, profile, truth, base)
    ids = np.concatenate([samples["follower_id"], samples["leader_id"]])
    codes, _ = pd.factorize(ids, sort=True)
    t_s = samples["time"].astype("int64").to_numpy() / 1e9
    kept = in_range(samples["time_gap_s"].to_numpy(float), T_MAX_S)
    t = samples["time_gap_s"].to_numpy(float)[kept]
    cap = sample_bounds(t, samples["time_gap_cap_s"].to_numpy(float)[kept], T_MAX_S)
    n = len(samples)
    for bridge_s in (base.grid_s, 20.0, 60.0, 120.0, 300.0, 600.0):
        events = label_events(codes[:n], codes[n:], t_s, bridge_s)
        ci = bootstrap_ci(t, events[kept], 1000, cap_s=cap)
        result["hysteresis"].append(
            {
                "event_bridge_s": bridge_s,
                "events": int(events.max() + 1),
                "single_sample_events": int((np.bincount(events) == 1).sum()),
                "cap_aware_mu_ci95": [round(v, 3) for v in ci["mu"]],
                "ci95_width": round(ci["mu"][1] - ci["mu"][0], 3),
            }
        )
    for every_s in (0.0, 60.0, 300.0, 600.0, 900.0):
        thinned = thin(tracks, every_s) if every_s else tracks
        settings = sparse_settings(every_s) if every_s else {}
        samples, row = scored(
            tracks=thinned,
            axis=axis,
            profile=profile,
            truth=truth,
            config=ExtractConfig(**settings),
        )
        result["sparse"].append(
            {"report_every_s": every_s, "reports": len(thinned), **settings, **row, **fits(samples)}
        )
    for name, rows in result.items():
        print(f"\n## {name}")
        print(pd.DataFrame(rows).to_string(index=False))
    if args.out is not None:
        args.out.write_text(
            json.dumps(result, indent=2, default=lambda v: None if math.isnan(v) else v)
        )


if __name__ == "__main__":
    main()
