"""A study case batched with its variants against the case run alone beside the variants' batch.

Usage::

    .venv/bin/python benchmarks/variants_batch.py [--variants 10] [--repeats 2] [--policy DIR]

``aisfollow validate --variants N`` and ``select``'s suite run each of sine, rhine and
platoon's study case in one batch with its N variants
(:func:`ais_follow.validation.job.run_with_variants`). The baseline, run in the same process
on the same draws, is what they did before: the study case alone (its own loop over the
steps), then the variants' batch (:func:`ais_follow.validation.job.run_variants`). The two
give the same runs, bit for bit (``tests/test_validation_variants.py``); this checks that
too, on the metrics rows. Prints the seconds of each per scenario (the best of
``--repeats``, the two alternating) and their ratio.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import pandas as pd
import torch

from ais_follow.resources import SAMPLE_PROFILE, SHIPPED_POLICY, bundled
from ais_follow.reward.function import RewardConfig
from ais_follow.river.profile import load_profile
from ais_follow.rl.policy import load_policy
from ais_follow.validation.controllers import RLController
from ais_follow.validation.job import (
    _metrics_rows,
    _run_scenario,
    draw_variant_sets,
    run_variants,
    run_with_variants,
)
from ais_follow.validation.scenarios import validation_world

SCENARIOS = ("sine", "rhine", "platoon")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--variants", type=int, default=10)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--policy", type=Path, default=None)
    parser.add_argument("--seed", type=int, default=4_500_000)
    args = parser.parse_args()
    torch.set_num_threads(1)
    world = validation_world(RewardConfig())
    profile = load_profile(bundled(SAMPLE_PROFILE))
    controller = RLController(load_policy(args.policy or bundled(SHIPPED_POLICY)))
    sets = draw_variant_sets(world, profile, SCENARIOS, args.variants, args.seed)
    print(f"{args.variants} variants per scenario, policy {args.policy or SHIPPED_POLICY}")
    print("| scenario | case alone + variants' batch s | one batch s | ratio |")
    print("| --- | --- | --- | --- |")
    for scenario in SCENARIOS:
        best = {"apart": float("inf"), "together": float("inf")}
        for _ in range(args.repeats):
            start = time.perf_counter()
            frame = _run_scenario(scenario, world, controller, profile, None)
            apart_case = _metrics_rows(scenario, controller.name, frame, world)
            apart, _ = run_variants(
                [controller], world, profile, (scenario,), args.variants, args.seed, drawn=sets
            )
            best["apart"] = min(best["apart"], time.perf_counter() - start)
            start = time.perf_counter()
            frame, rows = run_with_variants(scenario, world, controller, profile, sets[scenario])
            together_case = _metrics_rows(scenario, controller.name, frame, world)
            best["together"] = min(best["together"], time.perf_counter() - start)
        pd.testing.assert_frame_equal(pd.DataFrame(rows), apart)
        pd.testing.assert_frame_equal(pd.DataFrame(together_case), pd.DataFrame(apart_case))
        ratio = best["apart"] / best["together"]
        print(f"| {scenario} | {best['apart']:.1f} | {best['together']:.1f} | {ratio:.2f}x |")


if __name__ == "__main__":
    main()
