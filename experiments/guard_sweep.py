r"""The coast guard alone: one trained actor behind guards of other margins, bands, time gaps.

Behind the guards with a 200 m margin (docs/train.md) the actor asks for more than the guard
allows most of the time, so the guard sets the power; this sweep changes only the guard of a
trained policy (its ``policy.json``'s ``action.coast_guard`` block: ``min_gap_m``, ``band_m``,
``time_gap_s``, ``leader_slowdown_ms`` and its filter, ``leader_coast_floor_ms`` and its ramp
share; weights, bound, hold and observation as trained) and runs the default sine, Rhine and
platoon cases with ``aisfollow validate``, one markdown row per guard::

    python experiments/guard_sweep.py runs/b8_guard_hold_g200/seed_0 0,200,150 30,80,75 50,25,50 \
        --out reports/guard_sweep

Each guard is
``TIME_GAP_S,MIN_GAP_M,BAND_M[,SLOWDOWN_MS[,FILTER_S,HORIZON_S[,COAST_FLOOR_MS[,RAMP_SHARE
[,MAX_SQUAT_M,SQUAT_TIME_S[,SQUAT_STREAM_SHARE[,SQUAT_STREAM_FALL_MS]]]]]]]`` (no slowdown: 0;
no filter: the slowdown always, else the filtered leader deceleration times the horizon, at most the
slowdown; a coast floor: the leader taken to coast down to that speed through the water; its
ramp share, 1 if not given: the share of the follower's cut, from its end, the leader coasts
over; a squat cap, 0 if not given: the squat the follower's speed through the water is held
to, and its time constant; the share of a stream with the follower the squat cap takes as
gone, 0 if not given; the fall of the stream it allows for at once, 0 if not given).
``--ar1-seed N`` adds the AR(1) scenario's episodes
(``--ar1-episodes``, 500) at seed ``N`` (pick a screening seed, not one to report): its
lowest minimum gap, the episodes below 100 m and 150 m, the episodes that collided or
grounded, those whose under-keel clearance fell below 0.05 m (near-groundings, some ten
times as many as groundings) and the least clearance, and the mean study reward. Guards
other than the one trained with are not what the actor learnt behind: a row here says what
the guard does, not what training behind it would give (that takes a training run with the
guard's settings). ``--idm`` runs the IDM beside each guard, so that ``aisfollow pass-chance
OUT/guard_*/report`` can estimate each guard's chance of passing the AR(1) targets.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

import pandas as pd

from ais_follow.rl.policy import copy_with_guard, load_policy
from ais_follow.validation.metrics import NEAR_GROUNDING_M

HEADER = (
    "| time gap s | margin m | band m | slowdown m/s | filter s | horizon s | coast floor m/s "
    "| ramp share | max squat m | squat time s | squat stream share | squat stream fall m/s "
    "| sine settled gap m | sine min gap m "
    "| Rhine min gap m | platoon min gap m | platoon std ratios | platoon peak-to-peak ratios |"
)
GUARD_FORMAT = (
    "TIME_GAP_S,MIN_GAP_M,BAND_M[,SLOWDOWN_MS[,FILTER_S,HORIZON_S[,COAST_FLOOR_MS[,RAMP_SHARE"
    "[,MAX_SQUAT_M,SQUAT_TIME_S[,SQUAT_STREAM_SHARE[,SQUAT_STREAM_FALL_MS]]]]]]]"
)
OPTIONAL_DEFAULTS = (0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0)
"""The optional fields' values when not given: slowdown, filter, horizon, floor, ramp share,
squat cap (0: none), its time constant, its stream share and its stream fall."""
GUARD_LENGTHS = (3, 4, 6, 7, 8, 10, 11, 12)
"""The numbers of fields a guard may have."""
AR1_HEADER = (
    " AR(1) min gap m | AR(1) episodes < 100 m | < 150 m | AR(1) collided or grounded "
    "| AR(1) under keel < 0.05 m | AR(1) least under keel m | AR(1) study reward |"
)


def guard_policy(
    policy: Path,
    folder: Path,
    time_gap_s: float,
    min_gap_m: float,
    band_m: float,
    leader_slowdown_ms: float = 0.0,
    filter_s: float = 0.0,
    horizon_s: float = 0.0,
    coast_floor_ms: float = 0.0,
    ramp_share: float = 1.0,
    max_squat_m: float = 0.0,
    squat_time_s: float = 0.0,
    squat_stream_share: float = 0.0,
    squat_stream_fall_ms: float = 0.0,
    fixed_point_cap: bool = False,
) -> None:
    """A copy of ``policy`` in ``folder``, its guard's margin, band, headway, slowdown replaced.

    A squat cap of 0 m is none (:func:`ais_follow.rl.policy.copy_with_guard` does the copy).
    """
    squat = max_squat_m > 0
    copy_with_guard(
        policy,
        folder,
        min_gap_m=min_gap_m,
        band_m=band_m,
        time_gap_s=time_gap_s,
        leader_slowdown_ms=leader_slowdown_ms,
        leader_decel_filter_s=filter_s,
        leader_decel_horizon_s=horizon_s,
        leader_coast_floor_ms=coast_floor_ms,
        leader_coast_ramp_share=ramp_share,
        fixed_point_cap=fixed_point_cap,
        max_squat_m=max_squat_m if squat else None,
        squat_time_s=squat_time_s if squat else None,
        squat_stream_share=squat_stream_share,
        squat_stream_fall_ms=squat_stream_fall_ms,
    )


def guard_row(guard: tuple[float, ...], metrics: pd.DataFrame, report: Path) -> str:
    """The markdown row of one guard from its ``metrics.csv`` (and AR(1) episodes, if run).

    Only the policy's rows (``rl``): with ``--idm`` the IDM's are in the same tables.
    """
    metrics = metrics[metrics["controller"] == "rl"]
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
    ar1 = metrics[(metrics["scenario"] == "ar1") & (metrics["controller"] == "rl")]
    if len(ar1):
        episodes = pd.read_csv(report / "ar1_episodes.csv")
        episodes = episodes[episodes["controller"] == "rl"]
        cells += [
            f"{episodes['min_gap_m'].min():.1f}",
            f"{(episodes['min_gap_m'] < 100).sum()}",
            f"{(episodes['min_gap_m'] < 150).sum()}",
            f"{((episodes['collided'] > 0) | (episodes['grounded'] > 0)).sum()}",
            f"{(episodes['min_under_keel_clearance_m'] < NEAR_GROUNDING_M).sum()}",
            f"{episodes['min_under_keel_clearance_m'].min():.3f}",
            f"{ar1.iloc[0]['mean_study_reward']:.6f}",
        ]
    return "| " + " | ".join(cells) + " |"


def main(argv: list[str]) -> None:
    """Run the sweep and print its table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("policy", type=Path)
    parser.add_argument("guards", nargs="+", help=f"{GUARD_FORMAT}")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--ar1-seed", type=int, default=None, help="also AR(1), at this seed")
    parser.add_argument("--ar1-episodes", type=int, default=500, help="AR(1) episodes")
    parser.add_argument(
        "--fixed-point-cap", action="store_true", help="every guard caps at its fixed point too"
    )
    parser.add_argument(
        "--idm",
        action="store_true",
        help="run the IDM beside each guard (for aisfollow pass-chance on the reports)",
    )
    args = parser.parse_args(argv)
    if load_policy(args.policy).coast_guard is None:
        raise SystemExit(f"{args.policy}: the policy has no coast guard to sweep")
    rows = []
    for text in args.guards:
        guard = tuple(float(v) for v in text.split(","))
        if len(guard) not in GUARD_LENGTHS:
            raise SystemExit(f"a guard is {GUARD_FORMAT}, got {text!r}")
        guard = guard + OPTIONAL_DEFAULTS[len(guard) - 3 :]
        name = "guard_" + "_".join(f"{g:g}" for g in guard)
        guard_policy(
            args.policy, args.out / name / "policy", *guard, fixed_point_cap=args.fixed_point_cap
        )
        report = args.out / name / "report"
        command = [
            sys.executable, "-m", "ais_follow", "validate",
            "--policy", str(args.out / name / "policy"),
            "--scenarios", "sine,rhine,platoon" + (",ar1" if args.ar1_seed is not None else ""),
            "--controllers", "rl,idm" if args.idm else "rl", "--out", str(report), "--quiet",
        ]  # fmt: skip
        if args.ar1_seed is not None:
            command += ["--seed", str(args.ar1_seed), "--episodes", str(args.ar1_episodes)]
        subprocess.run(command, check=True)
        rows.append(guard_row(guard, pd.read_csv(report / "metrics.csv"), report))
    header = HEADER + (AR1_HEADER if args.ar1_seed is not None else "")
    print(header)
    print("|" + " --- |" * (header.count("|") - 1))
    print("\n".join(rows))


if __name__ == "__main__":
    main(sys.argv[1:])
