"""Rank the seeds of several ``aisfollow select`` screens together, by select's current rule.

Each screen's ``suite_metrics.parquet`` holds every run of its policies; they are summarised
(:func:`ais_follow.validation.selection.summarise_suite`) and ranked together
(:func:`ais_follow.validation.selection.rank`, default :class:`SelectionConfig`), the IDM's
AR(1) reward taken from an ``IDM (reference)`` row (a screen run with ``--with-idm`` on the
same suite). Screens must share the suite (seed, episodes, variants, replays). Prints the
ranking and writes it as CSV::

    python experiments/rank_screens.py reports/ranked.csv reports/a reports/b ...
"""

from __future__ import annotations

import sys
from pathlib import Path

import pandas as pd

from ais_follow.validation.selection import IDM_REFERENCE, SelectionConfig, rank, summarise_suite


def main(out: str, folders: list[str]) -> None:
    """Summarise and rank every policy of the screens in ``folders``; write ``out``."""
    metrics = pd.concat(
        [pd.read_parquet(Path(f) / "suite_metrics.parquet") for f in folders], ignore_index=True
    )
    summaries = pd.DataFrame(
        [{"policy": p, **summarise_suite(g)} for p, g in metrics.groupby("policy", sort=False)]
    )
    reference = summaries["policy"] == IDM_REFERENCE
    if not reference.any():
        raise SystemExit("no IDM (reference) row: screen one of them with select --with-idm")
    idm_reward = float(summaries.loc[reference, "ar1_mean_study_reward"].iloc[0])
    ranked = rank(summaries[~reference], SelectionConfig(), idm_reward)
    ranked.to_csv(out, index=False)
    print(ranked[["policy", "follows", "unsafe_runs", "worst_min_gap_m"]].head(10).to_string())


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2:])
