"""The at-floor experiment's guard rule (experiments/atfloor_rule.py)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from ais_follow.sim import dynamics, simulator
from ais_follow.sim.observation import FollowerState
from ais_follow.sim.simulator import CoastGuard, coast_guard_gap_m
from tests.conftest import experiment

VESSEL = dynamics.VesselParams()
FLOOR_MS = 2.0


def _states(rng: np.random.Generator, n: int) -> FollowerState:
    stream = rng.uniform(-2.0, 2.0, n)
    # half the leaders within 0.05 m/s of the floor through the water, half 0.3 to 2 m/s above
    offset = np.where(np.arange(n) % 2 == 0, rng.uniform(-0.05, 0.05, n), rng.uniform(0.3, 2, n))
    values = (
        rng.uniform(1.0, 6.0, n),
        rng.uniform(0.0, 8e5, n),
        rng.uniform(100.0, 900.0, n),
        stream + FLOOR_MS + offset,
        rng.uniform(1.5, 5.0, n),
        rng.uniform(900.0, 2500.0, n),
        stream,
    )
    return FollowerState(*np.broadcast_arrays(*(np.asarray(v, float) for v in values)))


def test_the_rule_takes_only_a_leader_at_its_floor_slower() -> None:
    rule = experiment("atfloor_rule").at_floor_rule(1.0, 0.1)
    guard = CoastGuard(VESSEL, 0.0, 50.0, 8000.0, leader_coast_floor_ms=FLOOR_MS)
    state = _states(np.random.default_rng(3), 200)
    at_floor = np.arange(200) % 2 == 0
    gap = rule(guard, state)
    slower = replace(state, leader_speed_ms=state.leader_speed_ms - 1.0)
    np.testing.assert_allclose(gap[at_floor], coast_guard_gap_m(guard, slower)[at_floor])
    np.testing.assert_allclose(gap[~at_floor], coast_guard_gap_m(guard, state)[~at_floor])
    assert (gap[at_floor] < coast_guard_gap_m(guard, state)[at_floor] - 1.0).all()


def test_the_rule_leaves_a_guard_without_a_floor_and_a_zero_delta_alone() -> None:
    module = experiment("atfloor_rule")
    state = _states(np.random.default_rng(4), 100)
    no_floor = CoastGuard(VESSEL, 0.0, 50.0, 8000.0)
    np.testing.assert_array_equal(
        module.at_floor_rule(1.0, 0.1)(no_floor, state), coast_guard_gap_m(no_floor, state)
    )
    floored = CoastGuard(VESSEL, 0.0, 50.0, 8000.0, leader_coast_floor_ms=FLOOR_MS)
    np.testing.assert_array_equal(
        module.at_floor_rule(0.0, 0.1)(floored, state), coast_guard_gap_m(floored, state)
    )


def test_the_diagnosis_counts_the_floor_and_the_stream_before_the_least_gap() -> None:
    module = experiment("atfloor_rule")
    time_s = np.arange(1.0, 401.0)
    # episode 0 comes to 120 m at 300 s behind a leader at its floor from 250 s as the stream
    # falls from 1 to -1 m/s; episode 1 never comes within 150 m
    stream = np.interp(time_s, [0.0, 200.0, 300.0, 400.0], [1.0, 1.0, -1.0, -1.0])
    leader = np.where(time_s > 250.0, stream + FLOOR_MS, stream + 3.0)
    gap = 120.0 + np.abs(time_s - 300.0)
    steps = pd.concat(
        [
            pd.DataFrame(
                {
                    "episode": episode,
                    "time_s": time_s,
                    "gap_m": gap + 100.0 * episode,
                    "leader_speed_ms": leader,
                    "stream_ms": stream,
                }
            )
            for episode in (0, 1)
        ],
        ignore_index=True,
    )
    table = module.floor_diagnosis(steps, FLOOR_MS, 0.1)
    assert table["episode"].tolist() == [0]
    row = table.iloc[0]
    assert row["least_gap_m"] == 120.0
    assert row["time_s"] == 300.0
    assert row["steps"] == 200
    assert row["steps_at_floor"] == 50
    assert row["stream_fall_ms"] == pytest.approx(1.0 - (-1.0))
    assert row["stream_ms"] == pytest.approx(-1.0)


def test_the_reversion_term_takes_a_leader_at_its_floor_slower_by_the_streams_expected_fall():
    module = experiment("atfloor_rule")
    guard = CoastGuard(VESSEL, 0.0, 50.0, 8000.0, leader_coast_floor_ms=FLOOR_MS)
    state = _states(np.random.default_rng(5), 200)
    stream = module.ProcessConfig().stream
    expected_fall = (1.0 - stream.phi**100) * np.maximum(state.stream_ms - stream.mean, 0.0)
    at_floor = np.arange(200) % 2 == 0
    gap = module.at_floor_rule(0.0, 0.1, reversion_horizon_s=100.0)(guard, state)
    slower = replace(state, leader_speed_ms=state.leader_speed_ms - expected_fall)
    np.testing.assert_allclose(gap[at_floor], coast_guard_gap_m(guard, slower)[at_floor])
    np.testing.assert_allclose(gap[~at_floor], coast_guard_gap_m(guard, state)[~at_floor])
    # with the stream against the follower (below its mean of 0) nothing more is taken
    against = at_floor & (state.stream_ms < 0)
    assert against.any()
    np.testing.assert_allclose(gap[against], coast_guard_gap_m(guard, state)[against])
    assert (
        gap[at_floor & (state.stream_ms > 0.5)]
        < coast_guard_gap_m(guard, state)[at_floor & (state.stream_ms > 0.5)]
    ).all()


def test_a_headway_through_the_water_caps_on_the_margin_of_the_speed_through_the_water(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    module = experiment("atfloor_rule")
    guard = CoastGuard(VESSEL, 20.0, 50.0, 8000.0, time_gap_s=47.5)
    state = _states(np.random.default_rng(5), 200)
    plain = coast_guard_gap_m(guard, state)
    monkeypatch.setattr(
        simulator, "coast_guard_gap_m", module.at_floor_rule(0.0, 0.1, through_water=True)
    )
    water = np.maximum(state.speed_ms - state.stream_ms, 0.0)
    share = np.clip((plain - 20.0 - 47.5 * water) / 50.0, 0.0, 1.0)
    cap = simulator.coast_guard_cap_w(guard, state)
    np.testing.assert_allclose(cap, share * VESSEL.p_max_w, atol=1e-6)
    assert 0.0 < share.mean() < 1.0  # the margin differs from over ground's where it binds
    over_ground = np.clip((plain - 20.0 - 47.5 * state.speed_ms) / 50.0, 0.0, 1.0)
    assert np.abs(share - over_ground).max() > 0.5
