"""Every seed, and the interquartile mean with a bootstrap interval across seeds.

Reads a ``selection.csv`` of ``aisfollow select`` (one row per seed of a config) and prints a
markdown table per seed, then the interquartile mean (IQM: the mean of the middle half of the
seeds) and its 95 % percentile-bootstrap interval (10 000 resamples of the seeds) for the
unsafe runs, worst minimum gap, AR(1) minimum gap, largest RMS power rate and AR(1) study
reward. Used for ``models/ddpg_paper/evaluation.md``::

    python experiments/seed_statistics.py reports/coast_select/selection.csv
"""

from __future__ import annotations

import sys

import numpy as np
import pandas as pd
from scipy import stats

COLUMNS = {
    "unsafe_runs": "unsafe runs",
    "worst_min_gap_m": "worst min gap m",
    "min_gap_ar1_m": "AR(1) min gap m",
    "max_rms_power_rate_w_s": "largest RMS dP/dt W/s",
    "ar1_mean_study_reward": "AR(1) study reward per step",
}


def iqm(values: np.ndarray) -> float:
    """Interquartile mean: the mean of the middle 50 % (25 % trimmed each side)."""
    return float(stats.trim_mean(values, 0.25))


def bootstrap_interval(values: np.ndarray, seed: int = 0) -> tuple[float, float]:
    """95 % percentile-bootstrap interval of the IQM across seeds (10 000 resamples)."""
    rng = np.random.default_rng(seed)
    draws = rng.choice(values, size=(10_000, values.size), replace=True)
    means = stats.trim_mean(draws, 0.25, axis=1)
    low, high = np.percentile(means, [2.5, 97.5])
    return float(low), float(high)


def main(path: str) -> None:
    """Print the per-seed table and the IQM table of the selection.csv at ``path``."""
    table = pd.read_csv(path).sort_values("policy")
    head = ["policy", "follows", *COLUMNS.values()]
    print("| " + " | ".join(head) + " |")
    print("|" + " --- |" * len(head))
    for _, row in table.iterrows():
        cells = [row["policy"], str(row.get("follows", ""))]
        cells += [f"{row[c]:.4g}" for c in COLUMNS]
        print("| " + " | ".join(cells) + " |")
    print()
    print("| measure | IQM over seeds | 95 % bootstrap interval |")
    print("| --- | --- | --- |")
    for column, label in COLUMNS.items():
        values = table[column].to_numpy(float)
        low, high = bootstrap_interval(values)
        print(f"| {label} | {iqm(values):.4g} | [{low:.4g}, {high:.4g}] |")


if __name__ == "__main__":
    main(sys.argv[1])
