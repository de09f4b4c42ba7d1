"""The grounding frontier script's statistics (experiments/grounding_frontier.py)."""

from __future__ import annotations

import math

import pandas as pd
import pytest

from tests.conftest import experiment


def test_the_poisson_interval_is_garwoods() -> None:
    frontier = experiment("grounding_frontier")
    # the published exact 95 % limits for 0, 1 and 10 events
    assert frontier.poisson_interval(0) == pytest.approx((0.0, 3.689), abs=1e-3)
    assert frontier.poisson_interval(1) == pytest.approx((0.0253, 5.572), abs=1e-3)
    assert frontier.poisson_interval(10) == pytest.approx((4.795, 18.39), abs=1e-2)


def test_a_frontier_row_counts_groundings_near_groundings_and_the_chance_of_none() -> None:
    frontier = experiment("grounding_frontier")
    episodes = pd.DataFrame(
        {
            "collided": [0, 0, 1, 0],
            "grounded": [1, 0, 0, 0],
            "min_under_keel_clearance_m": [-0.01, 0.04, 0.2, 0.06],
            "min_gap_m": [300.0, 250.0, -1.0, 400.0],
            "mean_study_reward": [0.002, 0.001, 0.003, 0.002],
            "unavoidable": [1, 0, 0, 0],
        }
    )
    row = frontier.frontier_row("x", episodes)
    assert (row["episodes"], row["collided"], row["grounded"]) == (4, 1, 1)
    assert row["near_groundings"] == 2  # the grounded one and the 0.04 m one
    assert row["grounded_per_1000"] == 250.0
    assert row["grounded_per_1000_low"] < 250.0 < row["grounded_per_1000_high"]
    assert row["chance_of_none_in_3x500"] == pytest.approx(math.exp(-1500 * 0.25))
    assert row["least_under_keel_clearance_m"] == -0.01
    assert (row["unavoidable"], row["grounded_avoidable"]) == (1, 0)  # its one grounding
    assert row["grounded_avoidable_per_1000"] == 0.0
    assert row["grounded_avoidable_per_1000_high"] == pytest.approx(1000 * 3.689 / 4, abs=0.5)
    assert row["mean_study_reward"] == pytest.approx(0.002)
    text = frontier.markdown(pd.DataFrame([row]))
    assert "| 0.0020000 |" in text  # the reward to 7 decimals
    assert text.count("\n") == 2  # header, rule, one row
