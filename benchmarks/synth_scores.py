"""Scores of extraction on the synthetic test bed, and where the samples go (no timings).

Usage::

    .venv/bin/python benchmarks/synth_scores.py [--hours 6] [--seeds 5] [--out scores.csv]

Generates the test bed of ``docs/synth.md`` (three laws times ``--seeds`` seeds, ``--hours``
each), ingests and extracts each with the default settings, and prints per day: recall and
precision against the physical truth, the cap-aware fits of truth and extraction, and the
realised law of deliberate following episodes. For the first day it also breaks down the
missed and the false samples by cause, by extracting once more with relaxed criteria to see
each follower's candidate leader.
"""

from __future__ import annotations

import argparse
import tempfile
import warnings
from pathlib import Path

import numpy as np
import pandas as pd

from ais_follow.events.core import ExtractConfig, extract_events
from ais_follow.events.job import DEFAULT_AXIS, DEFAULT_PROFILE
from ais_follow.ingest.job import ingest
from ais_follow.reward.fit import fit_capped_lognormal, fit_lognormal, in_range, sample_bounds
from ais_follow.river.axis import load_axis
from ais_follow.river.profile import load_profile
from ais_follow.synth.config import SynthConfig, TrafficConfig
from ais_follow.synth.job import score_extraction, synthesise

LAWS = ((5.41, 1.06), (4.8, 0.7), (5.8, 0.8))
KEY = ["time", "follower_id"]


def capped_fit(time_gap_s: np.ndarray, cap_s: np.ndarray):
    keep = in_range(time_gap_s, 1000.0)
    t = time_gap_s[keep]
    return fit_capped_lognormal(t, sample_bounds(t, cap_s[keep], 1000.0))


def breakdown(tracks, truth, fleet, samples, axis, profile) -> dict[str, dict[str, int]]:
    """Missed and false samples of one day by cause."""
    relaxed, _, _ = extract_events(
        tracks, axis, profile, ExtractConfig(max_speed_diff_ms=100.0, max_gap_m=1e6)
    )
    silent = set(fleet.loc[~fleet["sends_dimensions"], "vessel_id"].astype(str))
    for frame in (samples, relaxed):
        frame["follower_id"] = frame["follower_id"].astype(str)
        frame["leader_id"] = frame["leader_id"].astype(str)
    truth = truth.rename(columns={"vessel_id": "follower_id"})
    true = truth[truth["following"]]
    found = true.merge(
        samples[[*KEY, "leader_id"]].rename(columns={"leader_id": "ext"}), on=KEY, how="left"
    )
    missed = found[found["ext"] != found["leader_id"]]
    candidate = relaxed[[*KEY, "leader_id", "speed_diff_ms", "gap_m"]].rename(
        columns={"leader_id": "cand", "speed_diff_ms": "cand_dv", "gap_m": "cand_gap"}
    )
    missed = missed.merge(candidate, on=KEY, how="left")
    missed_cause = np.select(
        [
            missed["leader_id"].isin(silent),
            missed["cand"].isna(),
            missed["cand"] != missed["leader_id"],
            missed["cand_dv"].abs() >= 0.2,
        ],
        [
            "leader sends no dimensions",
            "no measured follower or no leader",
            "another leader",
            "|dv| noise",
        ],
        "other",
    )
    extracted = samples.merge(
        truth[[*KEY, "leader_id", "speed_diff_ms", "following"]].rename(
            columns={"leader_id": "true_leader", "speed_diff_ms": "true_dv"}
        ),
        on=KEY,
        how="left",
    )
    false = extracted[
        ~(
            extracted["following"].fillna(False).astype(bool)
            & (extracted["true_leader"] == extracted["leader_id"])
        )
    ]
    false_cause = np.select(
        [
            false["true_leader"].isna(),
            false["true_leader"] != false["leader_id"],
            false["true_dv"].abs() >= 0.2,
        ],
        ["truth: no leader", "truth: another leader", "|dv| noise"],
        "other",
    )
    return {
        f"missed ({len(missed)} of {len(true)})": pd.Series(missed_cause).value_counts().to_dict(),
        f"false ({len(false)} of {len(samples)})": pd.Series(false_cause).value_counts().to_dict(),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--hours", type=float, default=6.0)
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    warnings.simplefilter("ignore")
    axis, profile = load_axis(DEFAULT_AXIS), load_profile(DEFAULT_PROFILE)
    rows, episodes = [], {}
    for mu, sigma in LAWS:
        for seed in range(args.seeds):
            with tempfile.TemporaryDirectory() as scratch:
                folder = Path(scratch)
                traffic = TrafficConfig(hours=args.hours, seed=seed, mu=mu, sigma=sigma)
                synthesise(folder, axis, profile, SynthConfig(traffic=traffic))
                ingest([folder / "ais.parquet"], folder / "tracks.parquet")
                tracks = pd.read_parquet(folder / "tracks.parquet")
                truth = pd.read_parquet(folder / "truth.parquet")
                fleet = pd.read_parquet(folder / "vessels.parquet")
            samples, _, _ = extract_events(tracks, axis, profile)
            score = score_extraction(samples, truth)
            physical = truth[truth["following"]]
            truth_fit = capped_fit(
                physical["time_gap_s"].to_numpy(),
                3000.0 / physical["speed_through_water_ms"].to_numpy(),
            )
            fit = capped_fit(samples["time_gap_s"].to_numpy(), samples["time_gap_cap_s"].to_numpy())
            rows.append(
                {
                    "mu": mu,
                    "sigma": sigma,
                    "seed": seed,
                    "true_samples": score["true_samples"],
                    "recall": round(score["recall"], 3),
                    "precision": round(1 - score["false_share"], 3),
                    "truth_mu": round(truth_fit.mu, 3),
                    "truth_sigma": round(truth_fit.sigma, 3),
                    "extracted_mu": round(fit.mu, 3),
                    "extracted_sigma": round(fit.sigma, 3),
                }
            )
            steady = truth[truth["deliberate"] & (truth["time_gap_s"] > 0)]
            medians = steady.groupby(["vessel_id", "leader_id"])["time_gap_s"].median()
            episodes.setdefault((mu, sigma), []).append(medians.to_numpy())
            if mu == LAWS[0][0] and seed == 0:
                causes = breakdown(tracks, truth, fleet, samples, axis, profile)
    table = pd.DataFrame(rows)
    print(table.to_string(index=False))
    for (mu, sigma), values in episodes.items():
        fit = fit_lognormal(np.concatenate(values))
        print(
            f"deliberate episodes, drawn {mu} / {sigma}: "
            f"realised {fit.mu:.3f} / {fit.sigma:.3f} (n {fit.n_samples})"
        )
    print("first day:", causes)
    if args.out is not None:
        table.to_csv(args.out, index=False)


if __name__ == "__main__":
    main()
