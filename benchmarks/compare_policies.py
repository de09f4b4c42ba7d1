"""Trained policies and the IDM side by side on the same held-back AR(1) episodes.

Usage::

    .venv/bin/python benchmarks/compare_policies.py RUN_OR_MODEL_FOLDER... \
        [--episodes 100] [--seed 1000000] [--floor 0.3]

Each policy folder (a run's ``seed_k`` or a shipped model) is evaluated with
:func:`ais_follow.rl.job.evaluate` on the same ``--episodes`` episodes, in the study's
environment with the depth-below-keel process floored at ``--floor`` m and the study's
reward (beta 0.0004), so that returns are comparable whatever reward a policy was trained
on. The IDM baseline (``ais_follow.validation.controllers``) runs on the same episodes. Prints a
Markdown table.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

import numpy as np

from ais_follow.rl.config import load_run_env
from ais_follow.rl.evaluation import evaluate
from ais_follow.rl.policy import load_policy
from ais_follow.sim.processes import ProcessConfig
from ais_follow.sim.simulator import EnvConfig, FollowerState
from ais_follow.validation.controllers import IDMController, IDMParams


def idm_policy(config: EnvConfig):
    """The IDM as a policy of normalised observations (inverting the observation scaling)."""
    controller = IDMController(config.vessel, IDMParams(time_gap_s=config.reward.mode_s))

    def act(obs: np.ndarray) -> np.ndarray:
        o = np.asarray(obs, float)
        speed = o[:, 0] * config.v_scale_ms
        state = FollowerState(
            speed,
            o[:, 1] * config.vessel.p_max_w,
            o[:, 2] * config.g_scale_m,
            speed - o[:, 3] * config.v_scale_ms,
            o[:, 4] * config.h_scale_m,
            o[:, 5] * config.a_scale_m2,
            o[:, 6] * config.v_scale_ms,
        )
        return controller(state)[:, None] / config.vessel.p_max_w

    return act


def main() -> None:
    """Evaluate and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("folders", nargs="*", type=Path)
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=1_000_000)
    parser.add_argument("--floor", type=float, default=0.3)
    args = parser.parse_args()
    config = replace(EnvConfig(), processes=ProcessConfig(min_depth_below_keel_m=args.floor))
    rows = [("idm", evaluate(idm_policy(config), config, args.episodes, args.seed))]
    for folder in args.folders:
        actor = load_policy(folder)
        trained = load_run_env(folder)
        # the policy's own observation settings; everything else as for all the others
        own = replace(
            config,
            time_gap_observation=trained.time_gap_observation if trained else False,
            t_scale_s=trained.t_scale_s if trained else config.t_scale_s,
        )
        rows.append((str(folder), evaluate(actor, own, args.episodes, args.seed)))
    print(
        f"{args.episodes} held-back episodes (seed {args.seed}), depth floor {args.floor} m, "
        "the study's reward\n"
    )
    print(
        "| policy | mean return | collisions | groundings | min gap m | min T s | RMS dP/dt kW/s |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for name, r in rows:
        print(
            f"| {name} | {r['mean_return']:.3f} | {r['collisions']} | {r['groundings']} | "
            f"{r['min_gap_m']:.0f} | {r['min_time_gap_s']:.1f} | "
            f"{r['rms_power_rate_w_s'] / 1e3:.1f} |"
        )


if __name__ == "__main__":
    main()
