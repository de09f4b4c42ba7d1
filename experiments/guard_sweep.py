r"""The coast guard alone: one trained actor behind guards of other margins, bands, time gaps.

Behind the guards with a 200 m margin (docs/train.md) the actor asks for more than the guard
allows most of the time, so the guard sets the power; this sweep changes only the guard of a
trained policy (its ``policy.json``'s ``action.coast_guard`` block: ``min_gap_m``, ``band_m``,
``time_gap_s``; weights, bound, hold and observation as trained) and runs the default sine,
Rhine and platoon cases with ``aisfollow validate``, one markdown row per guard::

    python experiments/guard_sweep.py runs/b8_guard_hold_g200/seed_0 0,200,150 30,80,75 50,25,50 \
        --out reports/guard_sweep

Each guard is ``TIME_GAP_S,MIN_GAP_M,BAND_M``. Guards other than the one trained with are
not what the actor learnt behind: a row here says what the guard does, not what training
behind it would give (that takes a training run with ``coast_guard_time_gap_s``).
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pandas as pd

from ais_follow.atomic import write_json_atomic

HEADER = (
    "| time gap s | margin m | band m | sine settled gap m | sine min gap m | Rhine min gap m "
    "| platoon min gap m | platoon std ratios | platoon peak-to-peak ratios |\n"
    "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"
)


def guard_policy(
    policy: Path, folder: Path, time_gap_s: float, min_gap_m: float, band_m: float
) -> None:
    """A copy of ``policy`` in ``folder`` with its guard's margin, band and time gap replaced."""
    if folder.exists():
        shutil.rmtree(folder)
    shutil.copytree(policy, folder)
    path = folder / "policy.json"
    description = json.loads(path.read_text())
    block = description["action"]["coast_guard"]
    block.update(min_gap_m=min_gap_m, band_m=band_m, time_gap_s=time_gap_s)
    write_json_atomic(path, description)


def guard_row(guard: tuple[float, float, float], metrics: pd.DataFrame) -> str:
    """The markdown row of one guard from its ``metrics.csv``."""
    sine = metrics[metrics["scenario"] == "sine"].iloc[0]
    rhine = metrics[metrics["scenario"] == "rhine"].iloc[0]
    platoon = metrics[metrics["scenario"] == "platoon"]
    stds = ", ".join(f"{r:.4f}" for r in platoon["string_stability_ratio"])
    ptps = ", ".join(f"{r:.3f}" for r in platoon["string_stability_ptp_ratio"])
    cells = [
        *(f"{g:g}" for g in guard),
        f"{sine['settled_gap_m']:.0f}",
        f"{sine['min_gap_m']:.0f}",
        f"{rhine['min_gap_m']:.0f}",
        f"{platoon['min_gap_m'].min():.0f}",
        stds,
        ptps,
    ]
    return "| " + " | ".join(cells) + " |"


def main(argv: list[str]) -> None:
    """Run the sweep and print its table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("policy", type=Path)
    parser.add_argument("guards", nargs="+", help="TIME_GAP_S,MIN_GAP_M,BAND_M")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    if "coast_guard" not in json.loads((args.policy / "policy.json").read_text())["action"]:
        raise SystemExit(f"{args.policy}: the policy has no coast guard to sweep")
    rows = []
    for text in args.guards:
        guard = tuple(float(v) for v in text.split(","))
        if len(guard) != 3:
            raise SystemExit(f"a guard is TIME_GAP_S,MIN_GAP_M,BAND_M, got {text!r}")
        name = "guard_" + "_".join(f"{g:g}" for g in guard)
        guard_policy(args.policy, args.out / name / "policy", *guard)
        report = args.out / name / "report"
        command = [
            sys.executable, "-m", "ais_follow", "validate",
            "--policy", str(args.out / name / "policy"),
            "--scenarios", "sine,rhine,platoon", "--controllers", "rl",
            "--out", str(report), "--quiet",
        ]  # fmt: skip
        subprocess.run(command, check=True)
        rows.append(guard_row(guard, pd.read_csv(report / "metrics.csv")))
    print(HEADER)
    print("\n".join(rows))


if __name__ == "__main__":
    main(sys.argv[1:])
