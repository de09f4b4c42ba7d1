"""One row per training idea: medians over its seeds on the selection suite.

Reads the ``selection.csv`` of ``aisfollow select`` for each idea (one row per seed) and prints
the markdown rows of docs/train.md's table of ideas: seeds without an unsafe run, the medians
of unsafe runs, worst minimum gap, AR(1) minimum gap, seeds with an AR(1) minimum gap of 100 m
or more, largest RMS power rate, AR(1) study reward, the sine case's settled gap and the
largest platoon std ratio, the seeds that drift backwards somewhere (lowest speed over
ground below 0; screens before the replays: blank), and the seeds that follow (AR(1) study
reward at least the share of the IDM's that ``select`` used, and, in screens with
``min_speed_ms``, no follower drifting backwards)::

    python experiments/idea_table.py long=reports/long/selection.csv beta=reports/beta.csv

A screen run with ``select --with-idm`` also gets a row of the IDM on the same suite.
"""

from __future__ import annotations

import sys

import pandas as pd

HEADER = (
    "| idea | seeds | seeds without an unsafe run | median unsafe runs | median worst min gap m "
    "| median AR(1) min gap m | seeds with AR(1) min gap >= 100 m | median largest RMS dP/dt "
    "kW/s | median AR(1) study reward x 1e-3 | median sine settled gap m | median largest "
    "platoon std ratio | seeds that drift back | seeds that follow |"
)


def idea_row(name: str, table: pd.DataFrame) -> str:
    """The markdown row of one idea from its ``selection.csv`` table."""
    cells = [
        name,
        len(table),
        int((table["unsafe_runs"] == 0).sum()),
        f"{table['unsafe_runs'].median():g}",
        f"{table['worst_min_gap_m'].median():.0f}",
        f"{table['min_gap_ar1_m'].median():.0f}",
        int((table["min_gap_ar1_m"] >= 100).sum()),
        f"{table['max_rms_power_rate_w_s'].median() / 1e3:.1f}",
        f"{table['ar1_mean_study_reward'].median() * 1e3:.2f}",
        f"{table['sine_settled_gap_m'].median():.0f}",
        f"{table['max_string_stability_ratio'].median():.2f}",
        int((table["min_speed_ms"] < 0).sum()) if "min_speed_ms" in table else "",
        int(table["follows"].sum()),
    ]
    return "| " + " | ".join(str(c) for c in cells) + " |"


def main(arguments: list[str]) -> None:
    """Print the header and one row per ``name=selection.csv`` argument."""
    print(HEADER)
    print("|" + " --- |" * (HEADER.count("|") - 1))
    for argument in arguments:
        name, _, path = argument.partition("=")
        table = pd.read_csv(path)
        reference = table["reference"] if "reference" in table else pd.Series(False, table.index)
        print(idea_row(name, table[~reference]))
        if reference.any():  # select --with-idm: the IDM's own row, on the same suite
            print(idea_row(f"{name}: the IDM on the same suite", table[reference]))


if __name__ == "__main__":
    main(sys.argv[1:])
