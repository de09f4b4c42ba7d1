"""The grounding-warning script's cut and its replay (experiments/grounding_warning.py)."""

from __future__ import annotations

import numpy as np
import pandas as pd

from ais_follow.resources import SHIPPED_POLICY, bundled
from ais_follow.reward.function import RewardConfig
from ais_follow.validation.job import run_ar1
from ais_follow.validation.scenarios import validation_world
from ais_follow.validation.selection import policy_controller
from tests.conftest import experiment


def test_grounding_steps_are_the_first_grounded_step_per_episode() -> None:
    warning = experiment("grounding_warning")
    steps = pd.DataFrame(
        {
            "episode": [0, 0, 1, 1, 1, 2],
            "time_s": [1.0, 2.0, 1.0, 2.0, 3.0, 1.0],
            "grounded": [False, False, False, True, True, False],
        }
    )
    found = warning.grounding_steps(steps, 4, 1.0)
    np.testing.assert_array_equal(found, [np.inf, 1, np.inf, np.inf])


def test_min_gap_steps_are_the_first_step_below_the_gap_per_episode() -> None:
    warning = experiment("grounding_warning")
    steps = pd.DataFrame(
        {
            "episode": [0, 0, 1, 1, 1, 2],
            "time_s": [1.0, 2.0, 1.0, 2.0, 3.0, 1.0],
            "gap_m": [150.0, 120.0, 130.0, 99.0, 40.0, 100.0],
            "grounded": [False, True, False, False, False, False],
        }
    )
    found = warning.failure_steps(steps, 4, 1.0, "min_gap", 100.0)
    np.testing.assert_array_equal(found, [np.inf, 1, np.inf, np.inf])  # 100 m is not below
    np.testing.assert_array_equal(
        warning.failure_steps(steps, 4, 1.0, "min_gap", 125.0), [1, 1, 0, np.inf]
    )
    grounded = warning.failure_steps(steps, 4, 1.0, "grounding", 100.0)
    np.testing.assert_array_equal(grounded, [1, np.inf, np.inf, np.inf])


def test_a_cut_replays_the_same_world_and_zeroes_the_engine_from_its_step() -> None:
    """Never cut, the run is the policy's own, step for step; cut, an episode's power is 0 W
    from its step on and the leader, river and stream are the same as before."""
    warning = experiment("grounding_warning")
    config = validation_world(RewardConfig())
    policy = bundled(SHIPPED_POLICY)
    as_is = run_ar1(config, policy_controller(policy), 6, 77)
    never = warning.CutAt(policy_controller(policy), np.full(6, np.inf))
    pd.testing.assert_frame_equal(run_ar1(config, never, 6, 77), as_is)
    cut_step = np.array([np.inf, 0, 40, np.inf, 10, 200])
    cut = run_ar1(config, warning.CutAt(policy_controller(policy), cut_step), 6, 77)
    step = (cut["time_s"] / config.dt_s).round().astype(int) - 1
    after = step.to_numpy() >= cut_step[cut["episode"].to_numpy()]
    assert after.any()
    assert (cut.loc[after, "power_w"] == 0).all()
    before = as_is.merge(cut, on=["episode", "time_s"], suffixes=("", "_cut"))
    for column in ("leader_speed_ms", "depth_below_keel_m", "cross_section_m2", "stream_ms"):
        np.testing.assert_array_equal(before[column], before[f"{column}_cut"])
    assert (before.loc[before["episode"] == 1, "power_w_cut"] == 0).all()
    untouched = before["episode"].isin([0, 3])
    np.testing.assert_array_equal(
        before.loc[untouched, "power_w"], before.loc[untouched, "power_w_cut"]
    )
