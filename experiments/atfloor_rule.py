r"""The coast guard behind a leader at its floor: that leader taken slower, in an experiment.

In the AR(1) validation world the follower's closest approaches come behind a leader that
rides its 2 m/s floor through the water while the stream turns against it (docs/train.md).
The guard's coast floor takes a leader to coast down to the floor and no further, so behind
a leader already there it predicts no slowing over ground, though a falling stream will still
slow it. This script tries the simplest answer without changing the library: a leader within
``BAND_MS`` of the guard's ``leader_coast_floor_ms`` through the water is taken ``DELTA_MS``
slower over ground by the guard (only by the guard; the leader, the actor and the reward are
untouched); ``--reversion-horizon-s H`` adds the fall the stream's AR(1) process expects
over ``H`` from a stream above its mean (a leader at its floor falls with the stream);
``--headway-through-water`` takes the guard's time headway on the follower's speed through the
water instead of over ground (the IDM's and the reward's time gaps are on it). It
patches :func:`ais_follow.sim.simulator.coast_guard_gap_m` in this process,
writes a copy of the policy with the guard's headway set, and runs ``aisfollow validate`` on
the four cases (AR(1), sine, Rhine, platoon) for the policy alone::

    python experiments/atfloor_rule.py models/mix_closing_rate_m200_s15_b8_guard_coast_half \
        --delta-ms 1.0 --band-ms 0.1 --time-gap-s 47.5 --seed 2100000 --episodes 20000 \
        --out reports/atfloor_d1_t47.5

It prints the AR(1) least gap, the episodes below 100 m and 150 m, the collided and grounded
episodes, the mean study reward and the sine, Rhine and platoon figures. ``--delta-ms 0``
runs the guard as it is (a headway alone needs only ``experiments/guard_sweep.py``). Pick a
screening seed, not one to report. Nothing here is shipped: the rule is not in the library.

``--diagnose`` runs the policy as it is instead, keeps every AR(1) step, and writes
``diagnosis.csv`` (one row per episode whose least gap is below 150 m: the steps with the
leader at its floor in the 200 s up to the least gap, the stream's fall over them, the
stream at the least gap) and prints their medians.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pandas as pd
from aisfollow_cli.main import app

from ais_follow.atomic import atomic_path, write_json_atomic
from ais_follow.reward.function import RewardConfig
from ais_follow.rl.policy import copy_with_guard, load_policy
from ais_follow.sim import simulator
from ais_follow.sim.observation import FollowerState
from ais_follow.sim.processes import AR1, ProcessConfig
from ais_follow.sim.simulator import EnvConfig
from ais_follow.validation.job import run_ar1
from ais_follow.validation.scenarios import validation_world
from ais_follow.validation.selection import policy_controller

SCENARIOS = "ar1,sine,rhine,platoon"
CLOSE_M = 150.0
"""The diagnosis looks at the episodes whose least gap is below this, m."""
WINDOW_S = 200.0
"""And at the seconds up to their least gap."""


def leader_at_floor(leader_speed_ms, stream_ms, floor_ms: float, band_ms: float):
    """Whether a leader is within ``band_ms`` of its floor through the water (bool array).

    Parameters
    ----------
    leader_speed_ms, stream_ms
        The leader's speed over ground and the stream along the follower's way, m/s (numpy
        or JAX arrays, or pandas series).
    floor_ms
        The leader's floor through the water, m/s.
    band_ms
        How near the floor a leader counts as at it, m/s.
    """
    return abs(leader_speed_ms - stream_ms - floor_ms) < band_ms


def at_floor_rule(
    delta_ms: float,
    band_ms: float,
    reversion_horizon_s: float = 0.0,
    stream: AR1 | None = None,
    dt_s: float = 1.0,
    through_water: bool = False,
) -> Callable[..., np.ndarray]:
    """The guard's gap with a leader at its floor taken slower over ground.

    A leader at its floor over ground is the stream plus the floor, so it slows as the stream
    falls. The slowdown taken is ``delta_ms`` plus, with ``reversion_horizon_s``, the fall the
    stream's AR(1) process expects over that horizon from a stream above its mean:
    ``(1 - phi ** (H / dt)) * max(stream - mean, 0)``. With ``through_water`` the guard's time
    headway is on the follower's speed through the water instead of over ground (as the IDM's
    and the reward's time gaps are): the gap comes down by ``time_gap_s * (max(v - stream, 0)
    - max(v, 0))``, which against the cap's margin on the speed over ground is the same as a
    margin on the speed through the water.

    Parameters
    ----------
    delta_ms
        A fixed slowdown over ground of a leader at its floor, m/s.
    band_ms
        How near the floor through the water a leader counts as at it, m/s.
    reversion_horizon_s
        Horizon of the stream's expected fall, s (0: none).
    stream
        The stream's AR(1) process (default: the validation world's).
    dt_s
        The process's step, s.
    through_water
        Take the guard's headway on the speed through the water.
    """
    original = simulator.coast_guard_gap_m
    stream = stream or ProcessConfig().stream
    reversion = 1.0 - stream.phi ** (reversion_horizon_s / dt_s)

    def gap_m(
        guard: simulator.CoastGuard,
        state: FollowerState,
        resistance: simulator.GuardResistance | None = None,
    ) -> np.ndarray:
        floor = guard.leader_coast_floor_ms
        if floor and (delta_ms > 0 or reversion > 0):
            # the cap's shared resistance is at the leader's speed before this rule slows it
            resistance = None
            xp = simulator.namespace(state.speed_ms, state.leader_speed_ms, state.stream_ms)
            leader = xp.asarray(state.leader_speed_ms, float)
            stream_ms = xp.asarray(state.stream_ms, float)
            at_floor = leader_at_floor(leader, stream_ms, floor, band_ms)
            slowdown = delta_ms + reversion * xp.maximum(stream_ms - stream.mean, 0.0)
            state = dataclasses.replace(
                state, leader_speed_ms=xp.where(at_floor, leader - slowdown, leader)
            )
        gap = original(guard, state, resistance)
        if through_water and guard.time_gap_s > 0:
            xp = simulator.namespace(state.speed_ms, state.stream_ms, gap)
            speed = xp.asarray(state.speed_ms, float)
            water = xp.maximum(speed - xp.asarray(state.stream_ms, float), 0.0)
            gap = gap - guard.time_gap_s * (water - xp.maximum(speed, 0.0))
        return gap

    return gap_m


def summary(report: Path) -> dict[str, float | int]:
    """The figures of one run from its ``ar1_episodes.csv`` and ``metrics.csv``."""
    episodes = pd.read_csv(report / "ar1_episodes.csv")
    episodes = episodes[episodes["controller"] == "rl"]
    metrics = pd.read_csv(report / "metrics.csv")
    metrics = metrics[metrics["controller"] == "rl"]
    ar1 = metrics[metrics["scenario"] == "ar1"]
    sine = metrics[metrics["scenario"] == "sine"].iloc[0]
    rhine = metrics[metrics["scenario"] == "rhine"].iloc[0]
    platoon = metrics[metrics["scenario"] == "platoon"]
    return {
        "ar1_least_gap_m": round(float(episodes["min_gap_m"].min()), 1),
        "ar1_below_100_m": int((episodes["min_gap_m"] < 100).sum()),
        "ar1_below_150_m": int((episodes["min_gap_m"] < 150).sum()),
        "ar1_collided": int((episodes["collided"] > 0).sum()),
        "ar1_grounded": int((episodes["grounded"] > 0).sum()),
        "ar1_study_reward": float(ar1["mean_study_reward"].iloc[0]),
        "sine_settled_gap_m": round(float(sine["settled_gap_m"]), 1),
        "sine_min_gap_m": round(float(sine["min_gap_m"]), 1),
        "rhine_min_gap_m": round(float(rhine["min_gap_m"]), 1),
        "platoon_max_std_ratio": round(float(platoon["string_stability_ratio"].max()), 3),
        "platoon_max_ptp_ratio": round(float(platoon["string_stability_ptp_ratio"].max()), 3),
        "max_rms_power_rate_w_s": round(float(metrics["rms_power_rate_w_s"].max()), 0),
    }


def floor_diagnosis(steps: pd.DataFrame, floor_ms: float, band_ms: float) -> pd.DataFrame:
    """Per close episode: the leader at its floor, and the stream, before the least gap.

    Parameters
    ----------
    steps
        AR(1) steps while alive (:func:`ais_follow.validation.job.run_ar1`): ``episode``,
        ``time_s`` (s), ``gap_m`` (m), ``leader_speed_ms`` and ``stream_ms`` (m/s, over ground and
        along the follower's way).
    floor_ms
        The leader's floor through the water, m/s.
    band_ms
        How near the floor a leader counts as at it, m/s.

    Returns
    -------
    pandas.DataFrame
        One row per episode whose least gap is below :data:`CLOSE_M`: ``least_gap_m``,
        ``time_s`` of it, ``steps_at_floor`` and ``steps`` in the :data:`WINDOW_S` up to it,
        ``stream_fall_ms`` (the stream at the window's start less at the least gap, m/s),
        ``stream_ms`` at the least gap.
    """
    least = steps.loc[steps.groupby("episode")["gap_m"].idxmin()]
    least = least[least["gap_m"] < CLOSE_M].set_index("episode")
    close = steps[steps["episode"].isin(least.index)]
    rows = []
    for episode, at in least.iterrows():
        window = close[
            (close["episode"] == episode)
            & (close["time_s"] > at["time_s"] - WINDOW_S)
            & (close["time_s"] <= at["time_s"])
        ].sort_values("time_s")
        at_floor = leader_at_floor(
            window["leader_speed_ms"], window["stream_ms"], floor_ms, band_ms
        )
        rows.append(
            {
                "episode": int(episode),
                "least_gap_m": float(at["gap_m"]),
                "time_s": float(at["time_s"]),
                "steps_at_floor": int(at_floor.sum()),
                "steps": len(window),
                "stream_fall_ms": float(window["stream_ms"].iloc[0] - at["stream_ms"]),
                "stream_ms": float(at["stream_ms"]),
            }
        )
    return pd.DataFrame(rows)


def diagnose(args: argparse.Namespace) -> None:
    """Run the policy as it is over the AR(1) episodes and write the close episodes' diagnosis."""
    guard = load_policy(args.policy).coast_guard
    floor = guard.leader_coast_floor_ms if guard is not None else 0.0
    if not floor:
        raise SystemExit(f"{args.policy}: the policy's coast guard has no leader_coast_floor_ms")
    config = validation_world(RewardConfig())
    steps = run_ar1(config, policy_controller(args.policy), args.episodes, args.seed)
    table = floor_diagnosis(steps, floor, args.band_ms)
    args.out.mkdir(parents=True, exist_ok=True)
    with atomic_path(args.out / "diagnosis.csv") as tmp:
        table.to_csv(tmp, index=False)
    at_floor = leader_at_floor(steps["leader_speed_ms"], steps["stream_ms"], floor, args.band_ms)
    print(f"episodes below {CLOSE_M:g} m: {len(table)}")
    near = int((table["steps_at_floor"] > 0).sum())
    print(f"with the leader at its floor in the {WINDOW_S:g} s before: {near}")
    print(f"median steps at the floor: {table['steps_at_floor'].median():g}")
    print(f"median stream fall, m/s: {table['stream_fall_ms'].median():.2f}")
    print(f"stream against the follower at the least gap: {(table['stream_ms'] < 0).sum()}")
    print(f"share of all steps with the leader at its floor: {at_floor.mean():.3f}")


def main(argv: list[str]) -> None:
    """Run the policy behind the patched guard and print its figures."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("policy", type=Path)
    parser.add_argument("--delta-ms", type=float, default=0.0, help="m/s slower; 0: none")
    parser.add_argument("--band-ms", type=float, default=0.1, help="at the floor within, m/s")
    parser.add_argument(
        "--reversion-horizon-s", type=float, default=0.0, help="the stream's expected fall over"
    )
    parser.add_argument("--time-gap-s", type=float, default=None, help="the guard's headway")
    parser.add_argument(
        "--headway-through-water", action="store_true", help="the headway on the water speed"
    )
    parser.add_argument("--seed", type=int, required=True, help="a screening seed")
    parser.add_argument("--episodes", type=int, default=20000, help="AR(1) episodes")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--diagnose", action="store_true", help="the close episodes, as is")
    args = parser.parse_args(argv)
    if args.diagnose:
        diagnose(args)
        return
    if args.time_gap_s is None:
        raise SystemExit("--time-gap-s is needed unless --diagnose")
    if args.delta_ms < 0 or args.band_ms <= 0 or args.reversion_horizon_s < 0:
        raise SystemExit("--delta-ms and --reversion-horizon-s must be >= 0, --band-ms > 0")
    copy_with_guard(args.policy, args.out / "policy", time_gap_s=args.time_gap_s)
    simulator.coast_guard_gap_m = at_floor_rule(
        args.delta_ms,
        args.band_ms,
        args.reversion_horizon_s,
        dt_s=EnvConfig().dt_s,
        through_water=args.headway_through_water,
    )
    report = args.out / "report"
    app(
        [
            "validate", "--policy", str(args.out / "policy"), "--scenarios", SCENARIOS,
            "--controllers", "rl", "--seed", str(args.seed), "--episodes", str(args.episodes),
            "--out", str(report), "--quiet",
        ],
        standalone_mode=False,
    )  # fmt: skip
    figures = summary(report)
    settings = {k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items()}
    write_json_atomic(args.out / "atfloor.json", {**settings, **figures})
    for name, value in figures.items():
        print(f"{name}: {value}")


if __name__ == "__main__":
    main(sys.argv[1:])
