r"""Groundings and what avoiding them costs: the AR(1) Monte Carlo, controller by controller.

The AR(1) validation world floors the depth below keel at 0.3 m and lets it fall there in a
few seconds; a follower grounds when its Barrass squat is above the depth at that moment. How
often that happens is set by the speed through the water a controller keeps, so this script
runs the AR(1) scenario (``aisfollow validate --scenarios ar1``, one report in ``--out``) for
policies, for IDM baselines of several desired speeds ``v0`` and for zero power at one seed
and prints, per controller: the groundings with their exact (Garwood) 95 % Poisson interval
per 1 000 episodes, the chance at that rate of passing three batches of 500 with none (the
Done-when of issue 17), the episodes no controller passes (``unavoidable``: grounded or
collided even at zero power) and the groundings in the others with their interval, the
near-groundings (least under-keel clearance below 0.05 m, some ten times as
many, so they separate controllers at fewer episodes), the least clearance, the least gap and
the mean study reward::

    python experiments/grounding_frontier.py \
        --policy models/mix_closing_rate_m200_s15_b8_guard_coast_half \
        --idm-speeds 4.5,4.0,3.5 --episodes 20000 --seed 2100000 --out reports/grounding_frontier

Pick a screening seed, not one to report. The table is written to ``frontier.csv`` and
``frontier.md`` in ``--out``.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import pandas as pd
from scipy import stats

from ais_follow.atomic import atomic_path, write_text_atomic
from ais_follow.events.job import DEFAULT_PROFILE
from ais_follow.reward.function import RewardConfig
from ais_follow.river.profile import load_profile
from ais_follow.rl.policy import load_policy
from ais_follow.sim.simulator import EnvConfig
from ais_follow.validation.controllers import Controller, IDMController, IDMParams, RLController
from ais_follow.validation.job import validate
from ais_follow.validation.metrics import NEAR_GROUNDING_M
from ais_follow.validation.scenarios import validation_world
from ais_follow.validation.variants import ZeroPower

BATCHES = (3, 500)
"""The Done-when's AR(1) test: this many batches of this many episodes, none grounded."""


def poisson_interval(count: int, level: float = 0.95) -> tuple[float, float]:
    """The exact (Garwood) interval of a Poisson mean from one ``count``."""
    tail = (1.0 - level) / 2.0
    low = 0.0 if count == 0 else stats.chi2.ppf(tail, 2 * count) / 2.0
    return float(low), float(stats.chi2.ppf(1.0 - tail, 2 * count + 2) / 2.0)


def frontier_row(name: str, episodes: pd.DataFrame) -> dict[str, float | int | str]:
    """One controller's groundings, near-groundings, margins and reward from its episodes."""
    n = len(episodes)
    grounded = int((episodes["grounded"] > 0).sum())
    low, high = poisson_interval(grounded)
    rate = grounded / n
    batches, size = BATCHES
    avoidable = episodes["unavoidable"] == 0
    grounded_avoidable = int((episodes.loc[avoidable, "grounded"] > 0).sum())
    avoidable_low, avoidable_high = poisson_interval(grounded_avoidable)
    return {
        "controller": name,
        "episodes": n,
        "collided": int((episodes["collided"] > 0).sum()),
        "grounded": grounded,
        "grounded_per_1000": 1000.0 * rate,
        "grounded_per_1000_low": 1000.0 * low / n,
        "grounded_per_1000_high": 1000.0 * high / n,
        "chance_of_none_in_3x500": math.exp(-batches * size * rate),
        "unavoidable": int((~avoidable).sum()),
        "grounded_avoidable": grounded_avoidable,
        "grounded_avoidable_per_1000": 1000.0 * grounded_avoidable / n,
        "grounded_avoidable_per_1000_low": 1000.0 * avoidable_low / n,
        "grounded_avoidable_per_1000_high": 1000.0 * avoidable_high / n,
        "near_groundings": int((episodes["min_under_keel_clearance_m"] < NEAR_GROUNDING_M).sum()),
        "least_under_keel_clearance_m": float(episodes["min_under_keel_clearance_m"].min()),
        "min_gap_m": float(episodes["min_gap_m"].min()),
        "mean_study_reward": float(episodes["mean_study_reward"].mean()),
    }


FORMATS = {
    "grounded_per_1000": ".3f",
    "grounded_per_1000_low": ".3f",
    "grounded_per_1000_high": ".3f",
    "grounded_avoidable_per_1000": ".3f",
    "grounded_avoidable_per_1000_low": ".3f",
    "grounded_avoidable_per_1000_high": ".3f",
    "chance_of_none_in_3x500": ".2f",
    "least_under_keel_clearance_m": ".3f",
    "min_gap_m": ".1f",
    "mean_study_reward": ".7f",
}
"""Each float column's format in ``frontier.md`` (the reward to 7 decimals: controllers differ
in the fourth significant figure)."""


def markdown(table: pd.DataFrame) -> str:
    """``table`` as a markdown table, floats in :data:`FORMATS`."""
    lines = ["| " + " | ".join(table.columns) + " |", "|" + " --- |" * len(table.columns)]
    for _, row in table.iterrows():
        cells = [format(row[c], FORMATS.get(c, "")) for c in table.columns]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _controllers(
    policies: list[Path], idm_speeds: list[float], config: EnvConfig
) -> list[Controller]:
    """RL controllers named by their folders, IDMs named by their desired speed, zero power."""
    chosen: list[Controller] = [RLController(load_policy(p), name=p.name) for p in policies]
    for speed in idm_speeds:
        params = IDMParams(desired_speed_ms=speed, time_gap_s=config.reward.mode_s)
        chosen.append(IDMController(config.vessel, params, name=f"idm_v0_{speed:g}"))
    return [*chosen, ZeroPower()]


def main(argv: list[str]) -> None:
    """Run every controller's AR(1) Monte Carlo and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", type=Path, action="append", default=[])
    parser.add_argument("--idm-speeds", default="4.5", help="comma-separated v0, m/s")
    parser.add_argument("--episodes", type=int, default=4000)
    parser.add_argument("--seed", type=int, required=True)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    speeds = [float(v) for v in args.idm_speeds.split(",") if v]
    config = validation_world(RewardConfig())
    profile = load_profile(DEFAULT_PROFILE)
    controllers = _controllers(args.policy, speeds, config)
    names = [c.name for c in controllers]
    if len(set(names)) < len(names):
        raise SystemExit(f"two controllers share a name (policy folders alike?): {names}")
    report = args.out / "report"  # one validate run: the zero-power pass is made once
    validate(
        controllers,
        report,
        config=config,
        profile=profile,
        scenarios=("ar1",),
        episodes=args.episodes,
        seed=args.seed,
    )
    episodes = pd.read_parquet(report / "ar1_episodes.parquet")
    rows = [frontier_row(name, episodes[episodes["controller"] == name]) for name in names]
    table = pd.DataFrame(rows)
    args.out.mkdir(parents=True, exist_ok=True)
    with atomic_path(args.out / "frontier.csv") as tmp:
        table.to_csv(tmp, index=False)
    text = markdown(table)
    write_text_atomic(args.out / "frontier.md", text + "\n")
    print(text)


if __name__ == "__main__":
    main(sys.argv[1:])
