"""The process what-if script's worlds and its table (experiments/process_whatif.py)."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from ais_follow.errors import ConfigError
from ais_follow.reward.function import RewardConfig
from ais_follow.sim.processes import AR1
from ais_follow.validation.config import ChanceConfig
from ais_follow.validation.pass_chance import chance_of_none
from ais_follow.validation.scenarios import validation_world
from ais_follow.validation.targets import TargetConfig
from tests.conftest import experiment


def test_a_changed_world_scales_only_the_named_processes_and_keeps_their_means() -> None:
    whatif = experiment("process_whatif")
    fixed = validation_world(RewardConfig())
    changes = whatif.parse_worlds("stream=0.5:0.998, leader_speed=2:0.9")[0]
    world = whatif.changed_world(fixed, changes)
    stream, leader = world.processes.stream, world.processes.leader_speed
    assert stream.phi == 0.998
    assert stream.c == 0.0
    assert stream.std == pytest.approx(0.5 * fixed.processes.stream.std, rel=1e-12)
    assert leader.phi == 0.9
    assert leader.mean == pytest.approx(fixed.processes.leader_speed.mean, rel=1e-12)
    assert leader.std == pytest.approx(2.0 * fixed.processes.leader_speed.std, rel=1e-12)
    assert world.processes.depth_below_keel == fixed.processes.depth_below_keel
    assert world.processes.cross_section == fixed.processes.cross_section
    assert world.processes.min_depth_below_keel_m == fixed.processes.min_depth_below_keel_m
    assert world.vessel == fixed.vessel
    assert world.reward == fixed.reward
    depth = fixed.processes.depth_below_keel
    same = whatif.scaled_process(depth, 1.0, depth.phi)
    assert same.c == pytest.approx(depth.c, rel=1e-12)
    assert same.variance == pytest.approx(depth.variance, rel=1e-12)
    assert whatif.world_name(changes) == "stream_std0.5_phi0.998+leader_speed_std2_phi0.9"
    assert whatif.changed_world(fixed, []) == fixed


def test_the_swing_is_the_std_of_the_stationary_change_over_300_s() -> None:
    whatif = experiment("process_whatif")
    process = AR1(0.0, 0.993, 0.030)
    rng = np.random.default_rng(5)
    x = process.stationary(rng.standard_normal(40_000))
    start = x.copy()
    for _ in range(300):
        x = process.step(x, rng.standard_normal(x.size))
    measured = float(np.std(x - start))
    assert whatif.swing_std(process, 1.0) == pytest.approx(measured, rel=0.02)
    assert whatif.swing_std(process, 1.0, horizon_s=1e9) == pytest.approx(
        math.sqrt(2.0) * process.std
    )


def test_worlds_are_parsed_and_bad_ones_named() -> None:
    whatif = experiment("process_whatif")
    assert whatif.parse_worlds("fixed; stream=1:0.993;") == [[], [("stream", 1.0, 0.993)]]
    with pytest.raises(ConfigError, match=r"'stream=0\.5' is not PROCESS=FACTOR:PHI"):
        whatif.parse_worlds("stream=0.5")
    with pytest.raises(ConfigError, match=r"'stream=a:0\.9' is not PROCESS=FACTOR:PHI"):
        whatif.parse_worlds("stream=a:0.9")
    with pytest.raises(ConfigError, match="unknown process 'wind'"):
        whatif.parse_worlds("wind=1:0.9")
    with pytest.raises(ConfigError, match="'stream' is changed twice"):
        whatif.parse_worlds("stream=1:0.9,stream=2:0.9")
    with pytest.raises(ConfigError, match="no world"):
        whatif.parse_worlds(" ; ")
    with pytest.raises(ConfigError, match="0 < PHI < 1"):
        whatif.changed_world(validation_world(RewardConfig()), [("depth_below_keel", 1.0, 1.0)])


def test_world_rows_count_failures_and_compare_the_reward_with_the_idm() -> None:
    whatif = experiment("process_whatif")
    n = 1600
    episode = np.arange(n)
    base = {
        "episode": episode,
        "collided": 0,
        "grounded": 0,
        "unavoidable": 0,
        "rms_power_rate_w_s": 5_000.0,
        "min_gap_m": 300.0,
    }
    idm = pd.DataFrame(base | {"controller": "idm", "mean_study_reward": 1.0})
    policy = pd.DataFrame(base | {"controller": "p", "mean_study_reward": 0.5})
    policy.loc[[3, 700], "grounded"] = 1
    policy.loc[[10], "min_gap_m"] = 50.0
    idm.loc[[20], "rms_power_rate_w_s"] = 20_000.0
    world = validation_world(RewardConfig())
    rows = whatif.world_rows(
        "w",
        world,
        pd.concat([policy, idm], ignore_index=True),
        ["p", "idm"],
        TargetConfig(),
        ChanceConfig(draws=200, resamples=0),
    )
    p, i = rows
    assert (p["controller"], p["grounded"], p["below_min_gap"], p["least_gap_m"]) == ("p", 2, 1, 50)
    assert p["chance_ar1_safe"] == pytest.approx(chance_of_none(2, n, 1500))
    assert p["chance_ar1_min_gap"] == pytest.approx(chance_of_none(1, n, 1500))
    assert p["chance_ar1_reward"] == 0.0  # below the IDM in every batch
    assert p["chance_ar1_rms_power_rate"] == pytest.approx(1.0)
    assert i["chance_ar1_rms_power_rate"] == pytest.approx(chance_of_none(1, n, 1500))
    assert "chance_ar1_reward" not in i  # the IDM is the baseline, not compared with itself
    assert i["chance_ar1_safe"] == pytest.approx(1.0)
    assert p["stream_std_ms"] == pytest.approx(world.processes.stream.std)
