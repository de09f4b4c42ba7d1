r"""The IDM's law in the actor's place: behind a policy's coast guard and rate bound, or alone.

The kept policy's actor asks for full power nearly everywhere, and its guard sets the power
(docs/train.md, "What the actor asks for"). This script puts an analytic law where the actor
was. The Intelligent Driver Model (``ais_follow.validation.controllers``) asks for its power,
with its time gap ``T`` (s) and desired speed through the water ``v0`` (m/s). The policy's
coast guard, with its headway set to ``H`` s, caps that power, and the policy's rate bound
moves the power towards it. ``H`` 0 leaves the guard out: the IDM under the bound alone. Each
controller runs over the AR(1) episodes and the default sine, Rhine and platoon cases::

    python experiments/idm_behind_guard.py models/mix_closing_rate_m200_s15_b8_guard_coast_half \
        50,5.5,25 60,5.0,47.5 50,5.0,0 --seed 2100000 --episodes 4000 --out reports/idm_guard

Each controller is ``T,V0,H``. It writes ``idm_behind_guard.csv`` (one row per controller) and
prints it. Pick a screening seed, not one to report. Nothing here is shipped.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pandas as pd

from ais_follow.atomic import atomic_path
from ais_follow.resources import SAMPLE_PROFILE, bundled
from ais_follow.reward.function import RewardConfig
from ais_follow.river.profile import load_profile
from ais_follow.rl.policy import NumpyActor, load_policy
from ais_follow.sim.observation import FollowerState
from ais_follow.validation.controllers import (
    IDMController,
    IDMParams,
    RLController,
    bounded_idm,
)
from ais_follow.validation.job import _metrics_rows, run_ar1
from ais_follow.validation.scenarios import (
    platoon_scenario,
    rhine_scenario,
    sine_scenario,
    validation_world,
)


@dataclass
class IDMBehindGuard(RLController):
    """The IDM's power where the actor's action was, under the policy's guard and bound.

    Parameters
    ----------
    idm
        The IDM whose power is asked for (unbounded; the policy's bound applies after).
    """

    idm: IDMController | None = None

    def asked_power_w(self, state: FollowerState) -> np.ndarray:
        """The IDM's power, W (the guard and the bound follow in :class:`RLController`)."""
        assert self.idm is not None
        return self.idm(state)


def controller(actor: NumpyActor, time_gap_s: float, speed_ms: float, headway_s: float):
    """The IDM (``time_gap_s`` s, ``speed_ms`` m/s) behind ``actor``'s guard at ``headway_s`` s.

    ``headway_s`` 0: no guard, the IDM under ``actor``'s rate bound alone.
    """
    if actor.coast_guard is None:
        raise SystemExit("the policy has no coast guard to put the IDM behind")
    vessel = actor.coast_guard.vessel
    params = IDMParams(time_gap_s=time_gap_s, desired_speed_ms=speed_ms)
    if headway_s == 0:
        return bounded_idm(vessel, actor, params)
    guarded = replace(actor, coast_guard=replace(actor.coast_guard, time_gap_s=headway_s))
    return IDMBehindGuard(guarded, name="idm_guard", idm=IDMController(vessel, params))


def figures(rows: dict[str, pd.DataFrame]) -> dict[str, float]:
    """The row of one controller from its metrics rows per scenario."""
    ar1, sine = rows["ar1"], rows["sine"].iloc[0]
    rhine, platoon = rows["rhine"].iloc[0], rows["platoon"]
    every = pd.concat(rows.values())
    return {
        "ar1_least_gap_m": float(ar1["min_gap_m"].min()),
        "ar1_below_100_m": int((ar1["min_gap_m"] < 100).sum()),
        "ar1_below_150_m": int((ar1["min_gap_m"] < 150).sum()),
        "ar1_grounded": int(ar1["grounded"].sum()),
        "ar1_collided": int(ar1["collided"].sum()),
        "ar1_study_reward": float(ar1["mean_study_reward"].mean()),
        "sine_settled_gap_m": float(sine["settled_gap_m"]),
        "sine_min_gap_m": float(sine["min_gap_m"]),
        "rhine_min_gap_m": float(rhine["min_gap_m"]),
        "platoon_max_std_ratio": float(platoon["string_stability_ratio"].max()),
        "platoon_max_ptp_ratio": float(platoon["string_stability_ptp_ratio"].max()),
        "max_rms_power_rate_w_s": float(every["rms_power_rate_w_s"].max()),
    }


def main(argv: list[str]) -> None:
    """Run each controller over the AR(1) episodes and the cases; write the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("policy", type=Path)
    parser.add_argument("controllers", nargs="+", help="T_S,V0_MS,HEADWAY_S (0: no guard)")
    parser.add_argument("--seed", type=int, required=True, help="a screening seed")
    parser.add_argument("--episodes", type=int, default=4000, help="AR(1) episodes")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    world = validation_world(RewardConfig())
    profile = load_profile(bundled(SAMPLE_PROFILE))
    actor = load_policy(args.policy)
    table = []
    for text in args.controllers:
        fields = tuple(float(v) for v in text.split(","))
        if len(fields) != 3 or min(fields) < 0 or fields[0] <= 0 or fields[1] <= 0:
            raise SystemExit(f"a controller is T_S,V0_MS,HEADWAY_S (T, V0 > 0), got {text!r}")
        law = controller(actor, *fields)
        runs = {
            "ar1": run_ar1(world, law, args.episodes, args.seed),
            "sine": sine_scenario(world, law),
            "rhine": rhine_scenario(world, law, profile),
            "platoon": platoon_scenario(world, law, profile),
        }
        rows = {k: pd.DataFrame(_metrics_rows(k, law.name, v, world)) for k, v in runs.items()}
        row = {"time_gap_s": fields[0], "desired_speed_ms": fields[1], "headway_s": fields[2]}
        table.append({**row, **figures(rows)})
        print(pd.DataFrame(table[-1:]).to_string(index=False), flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    with atomic_path(args.out / "idm_behind_guard.csv") as tmp:
        pd.DataFrame(table).to_csv(tmp, index=False)


if __name__ == "__main__":
    main(sys.argv[1:])
