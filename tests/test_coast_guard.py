"""The coast guard (issue 17): an analytic cap on the power, in the step, the policy, validation.

That both backends step it alike is in tests/test_jax_backend.py (its 500-step episode).
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from ais_follow.errors import ConfigError
from ais_follow.rl.config import load_train_config
from ais_follow.rl.policy import NumpyActor, export_onnx, load_policy, save_policy
from ais_follow.sim import dynamics
from ais_follow.sim.observation import FollowerState, ObservationSpec, coast_gap_m
from ais_follow.sim.simulator import (
    CoastGuard,
    EnvConfig,
    coast_guard_cap_w,
    coast_guard_gap_m,
    draw_reset,
    draw_step,
    follower_state,
    rate_limited_power_w,
    reset_batch,
    step_batch,
)
from ais_follow.validation.controllers import RLController

VESSEL = dynamics.VesselParams()


def _state(speed, power, gap, leader, depth=3.0, area=1500.0, stream=0.0) -> FollowerState:
    """A :class:`FollowerState` of arrays broadcast to one length (SI units)."""
    values = (speed, power, gap, leader, depth, area, stream)
    return FollowerState(*np.broadcast_arrays(*(np.asarray(v, float) for v in values)))


def _full_power_actor(env: EnvConfig) -> NumpyActor:
    """An actor that asks for full power whatever it sees (bias 10 before the tanh)."""
    size = ObservationSpec.from_env(env).size
    return NumpyActor(weights=(np.zeros((1, size)),), biases=(np.array([10.0]),))


def test_the_guard_gap_is_the_coast_gap_without_a_cut_bound_and_less_with_one() -> None:
    state = _state([5.0, 4.0, 3.0, 3.0], [6e5, 6e5, 0.0, 6e5], 900.0, [3.0, 4.0, 3.5, 3.0])
    instant = coast_guard_gap_m(CoastGuard(VESSEL, cut_rate_w_s=0.0), state)
    np.testing.assert_allclose(instant, coast_gap_m(VESSEL, state))
    ramped = coast_guard_gap_m(CoastGuard(VESSEL, cut_rate_w_s=8000.0), state)
    # at 5 m/s half of 600 kW slows the follower: it is taken to hold its speed over the 75 s
    # ramp, closing at 2 m/s, before it coasts as without the bound
    assert instant[0] - ramped[0] == pytest.approx(150.0)
    # at 3 m/s half of 600 kW speeds it up: the ramp closes a gap even at equal speeds
    assert dynamics.acceleration(VESSEL, 3e5, 3.0, state.river)[3] > 0
    assert instant[3] - ramped[3] > 0.0
    # not closing and at zero power: nothing to ramp, nothing closed
    np.testing.assert_allclose(ramped[1:3], [900.0, 900.0])
    # a faster cut is a shorter ramp
    faster = coast_guard_gap_m(CoastGuard(VESSEL, cut_rate_w_s=20_000.0), state)
    assert ramped[0] < faster[0] < instant[0]


def test_the_cap_is_zero_below_the_margin_full_above_the_band_and_linear_between() -> None:
    guard = CoastGuard(VESSEL, min_gap_m=150.0, band_m=150.0)
    # at equal speeds (no closing, instant cut) the guard gap is the gap itself
    state = _state(3.0, 0.0, [100.0, 150.0, 187.5, 225.0, 300.0, 900.0], 3.0)
    np.testing.assert_allclose(
        coast_guard_cap_w(guard, state), np.array([0.0, 0.0, 0.25, 0.5, 1.0, 1.0]) * 1e6
    )


@pytest.mark.parametrize("cut_w_s", [0.0, 8000.0, 20_000.0])
def test_behind_a_leader_holding_its_speed_the_guarded_follower_keeps_the_margin(
    cut_w_s: float,
) -> None:
    rng = np.random.default_rng(5)
    n = 64
    leader = rng.uniform(2.0, 4.0, n)
    stream = rng.uniform(-1.0, 1.0, n)
    depth, area = rng.uniform(1.5, 5.0, n), rng.uniform(900.0, 2500.0, n)
    river = dynamics.RiverGeometry(depth, area, stream)
    guard = CoastGuard(VESSEL, 150.0, 150.0, cut_w_s)
    lowest = {}
    for guarded in (True, False):
        speed = leader + rng.uniform(0.0, 1.5, n)
        power = rng.uniform(0.0, 6e5, n)
        gap = np.full(n, 2500.0)
        position = np.zeros(n)
        start = coast_guard_gap_m(guard, _state(speed, power, gap, leader, depth, area, stream))
        assert start.min() > 300.0
        least = gap.copy()
        for _ in range(2500):  # full power asked throughout
            sensed = _state(speed, power, gap, leader, depth, area, stream)
            asked = np.full(n, VESSEL.p_max_w)
            if guarded:
                asked = np.minimum(asked, coast_guard_cap_w(guard, sensed))
            limit = 8000.0 if cut_w_s else 0.0
            power = rate_limited_power_w(asked, power, limit, 1.0, cut_w_s)
            speed, moved, _ = dynamics.step(VESSEL, power, speed, position, river, 1.0)
            gap = gap - (moved - position) + leader
            position = moved
            least = np.minimum(least, gap)
        lowest[guarded] = least
    assert lowest[True].min() > 145.0  # the margin, less a few metres of 1 s steps
    assert lowest[False].min() < 0.0  # unguarded, full power collides


def test_the_step_caps_the_power_asked_for() -> None:
    rng = np.random.default_rng(2)
    config = EnvConfig(coast_guard=True, coast_guard_min_gap_m=150.0, coast_guard_band_m=150.0)
    state = reset_batch(config, draw_reset(rng, 32))
    state = state._replace(gap_m=np.linspace(100.0, 700.0, 32))
    _, info = step_batch(config, state, np.ones(32), draw_step(rng, 32))
    cap = coast_guard_cap_w(config.coast_guard_params(), follower_state(state))
    np.testing.assert_allclose(info["power_w"], cap)
    assert (cap == 0.0).any()
    assert (cap == VESSEL.p_max_w).any()
    unguarded = replace(config, coast_guard=False)
    _, info = step_batch(unguarded, state, np.ones(32), draw_step(rng, 32))
    np.testing.assert_allclose(info["power_w"], VESSEL.p_max_w)


def test_the_config_validates_the_guard_and_reads_it_from_toml(tmp_path: Path) -> None:
    assert EnvConfig().coast_guard_params() is None
    for bad in (-1.0, float("nan")):
        with pytest.raises(ConfigError, match="coast_guard_min_gap_m"):
            EnvConfig(coast_guard=True, coast_guard_min_gap_m=bad)
    for bad in (0.0, float("inf")):
        with pytest.raises(ConfigError, match="coast_guard_band_m"):
            EnvConfig(coast_guard=True, coast_guard_band_m=bad)
    path = tmp_path / "train.toml"
    path.write_text(
        "[env]\npower_rate_limit_w_s = 5000.0\npower_cut_rate_limit_w_s = 12000.0\n"
        "coast_guard = true\ncoast_guard_min_gap_m = 120.0\ncoast_guard_band_m = 200.0\n"
    )
    guard = load_train_config(path).env.coast_guard_params()
    assert (guard.min_gap_m, guard.band_m, guard.cut_rate_w_s) == (120.0, 200.0, 12_000.0)
    path.write_text("[env]\npower_rate_limit_w_s = 5000.0\ncoast_guard = true\n")
    assert load_train_config(path).env.coast_guard_params().cut_rate_w_s == 5000.0


def test_a_policy_keeps_its_guard_and_applies_it_in_validation(tmp_path: Path) -> None:
    env = EnvConfig(power_rate_limit_w_s=8000.0, coast_guard=True)
    actor = _full_power_actor(env).with_environment(env)
    assert actor.coast_guard == env.coast_guard_params()
    save_policy(tmp_path, actor, ObservationSpec.from_env(env), {})
    block = json.loads((tmp_path / "policy.json").read_text())["action"]["coast_guard"]
    assert (block["min_gap_m"], block["band_m"], block["cut_rate_w_s"]) == (150.0, 150.0, 8000.0)
    loaded = load_policy(tmp_path)
    assert loaded.coast_guard == actor.coast_guard
    # equal speeds, at zero power: the guard gap is the gap; then the 8 kW/s bound
    state = _state(3.0, [0.0, 0.0, 0.0, 5e5], [100.0, 225.0, 900.0, 200.0], 3.0)
    cap = coast_guard_cap_w(loaded.coast_guard, state)
    assert cap[3] < 5e5 - 8000.0  # at 500 kW the ramp's closing brings the cap well down
    np.testing.assert_allclose(RLController(loaded)(state), [0.0, 8000.0, 8000.0, 5e5 - 8000.0])
    unguarded = replace(loaded, coast_guard=None)
    np.testing.assert_allclose(RLController(unguarded)(state), [8000.0] * 3 + [508_000.0])
    # a policy file without a guard has none; a broken block is named
    save_policy(tmp_path / "plain", unguarded, ObservationSpec.from_env(env), {})
    assert load_policy(tmp_path / "plain").coast_guard is None
    description = json.loads((tmp_path / "policy.json").read_text())
    del description["action"]["coast_guard"]["band_m"]
    (tmp_path / "policy.json").write_text(json.dumps(description))
    with pytest.raises(ConfigError, match=r"policy\.json.*coast_guard.*band_m"):
        load_policy(tmp_path)


def test_an_onnx_export_states_the_guard(tmp_path: Path) -> None:
    pytest.importorskip("onnx", reason="ONNX export needs the onnx extra")
    import onnx

    env = EnvConfig(power_rate_limit_w_s=8000.0, coast_guard=True, coast_guard_min_gap_m=120.0)
    export_onnx(_full_power_actor(env).with_environment(env), tmp_path / "actor.onnx")
    doc = onnx.load(str(tmp_path / "actor.onnx")).doc_string
    for stated in ("120 m or less", "8000 W/s", "coast guard"):
        assert stated in doc
