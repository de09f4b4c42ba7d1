r"""What a guarded policy's actor asks for in the AR(1) episodes, and how often the guard binds.

`aisfollow validate` records each step's ``asked_power_w`` (the actor's action times
``P_max``) and ``guard_cap_w`` (the coast guard's cap) and reports each run's
``guard_bound_share`` (docs/validate.md). This script tabulates the same over the gap: for the
AR(1) steps in each gap bin, the share at which the guard lowered the power asked for, the mean
share of ``P_max`` asked for and the shares of steps asked at full power (at least 99 %) and at
none (at most 1 %)::

    python experiments/asked_power.py models/mix_closing_rate_m200_s15_b8_guard_coast_half \
        --seed 2100000 --episodes 1000 --out reports/asked_power

It writes ``asked_power.csv`` and prints the table. ``aisfollow validate --controllers
rl,guard`` runs the policy beside its guard alone (full power asked): where the two agree, the
guard, not the actor, is the controller. Pick a screening seed, not one to report.
"""

from __future__ import annotations

import argparse
import itertools
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from ais_follow.atomic import atomic_path
from ais_follow.reward.function import RewardConfig
from ais_follow.validation.job import guard_bound_share, run_ar1
from ais_follow.validation.scenarios import validation_world
from ais_follow.validation.selection import policy_controller

GAP_EDGES_M = (150.0, 200.0, 250.0, 300.0, 400.0, 600.0, 1000.0)
"""Inner edges of the gap bins, m (the outer bins are open)."""
FULL_SHARE = 0.99
"""A step asked at this share of ``P_max`` or more is asked at full power."""
NONE_SHARE = 0.01
"""A step asked at this share of ``P_max`` or less is asked at none."""


def asked_table(frame: pd.DataFrame, p_max_w: float) -> pd.DataFrame:
    """One row per gap bin of the traced steps of ``frame`` (a :func:`run_ar1` frame).

    Columns: ``gap_bin`` (m), ``steps``, ``guard_bound`` (share of steps whose guard cap is
    below the power asked for, :func:`ais_follow.validation.job.guard_bound_share`),
    ``asked_mean`` (mean share of ``P_max`` asked for), ``asked_full`` and ``asked_none``
    (shares of steps asked at full power and at none), and a last row ``all`` over every step.

    Parameters
    ----------
    frame
        Steps with ``gap_m`` (m), ``asked_power_w`` and ``guard_cap_w`` (W).
    p_max_w
        The follower's ``P_max``, W.
    """
    traced = frame[frame["asked_power_w"].notna()]
    share = traced["asked_power_w"] / p_max_w
    steps = pd.DataFrame(
        {
            "asked_power_w": traced["asked_power_w"],
            "guard_cap_w": traced["guard_cap_w"],
            "asked": share,
            "full": share >= FULL_SHARE,
            "none": share <= NONE_SHARE,
        }
    )
    edges = [-np.inf, *GAP_EDGES_M, np.inf]
    labels = [f"{lo:g} to {hi:g}" for lo, hi in itertools.pairwise(edges)]
    steps["gap_bin"] = pd.cut(traced["gap_m"], edges, labels=labels, right=False)
    rows = [(str(b), group) for b, group in steps.groupby("gap_bin", observed=True)]
    rows.append(("all", steps))
    return pd.DataFrame(
        [
            {
                "gap_bin": name,
                "steps": len(group),
                "guard_bound": guard_bound_share(group["asked_power_w"], group["guard_cap_w"]),
                "asked_mean": float(group["asked"].mean()),
                "asked_full": float(group["full"].mean()),
                "asked_none": float(group["none"].mean()),
            }
            for name, group in rows
        ]
    )


def markdown(table: pd.DataFrame) -> str:
    """``table`` as a markdown table, shares to three decimals."""
    lines = ["| " + " | ".join(table.columns) + " |", "|" + " --- |" * len(table.columns)]
    for row in table.itertuples(index=False):
        cells = [f"{v:.3f}" if isinstance(v, float) else str(v) for v in row]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str]) -> None:
    """Tabulate a policy's AR(1) steps over the gap."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("policy", type=Path)
    parser.add_argument("--seed", type=int, required=True, help="a screening seed")
    parser.add_argument("--episodes", type=int, default=1000, help="AR(1) episodes")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    world = validation_world(RewardConfig())
    frame = run_ar1(world, policy_controller(args.policy), args.episodes, args.seed)
    table = asked_table(frame, world.vessel.p_max_w)
    args.out.mkdir(parents=True, exist_ok=True)
    with atomic_path(args.out / "asked_power.csv") as tmp:
        table.to_csv(tmp, index=False)
    print(markdown(table))


if __name__ == "__main__":
    main(sys.argv[1:])
