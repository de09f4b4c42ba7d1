"""The coast guard (issue 17): an analytic cap on the power, in the step, the policy, validation.

That both backends step it alike is in tests/test_jax_backend.py (its 500-step episode).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from ais_follow.errors import ConfigError
from ais_follow.rl.config import load_train_config
from ais_follow.rl.policy import (
    NumpyActor,
    copy_with_guard,
    export_onnx,
    load_policy,
    save_policy,
)
from ais_follow.sim import dynamics
from ais_follow.sim.observation import FollowerState, ObservationSpec, coast_gap_m
from ais_follow.sim.rollout import rollout
from ais_follow.sim.simulator import (
    CoastGuard,
    EnvConfig,
    coast_guard_cap_w,
    coast_guard_gap_m,
    coast_guard_hold_w,
    coast_guard_squat_cap_w,
    coasting_leader_over_ramp,
    draw_reset,
    draw_step,
    filtered_leader_accel_ms2,
    follower_state,
    guard_leader_speed_ms,
    rate_limited_power_w,
    reset_batch,
    step_batch,
)
from ais_follow.validation.controllers import RLController

VESSEL = dynamics.VesselParams()


STATE_FIELDS = (
    *("speed_ms", "power_w", "gap_m", "leader_speed_ms"),
    *("depth_below_keel_m", "cross_section_m2", "stream_ms"),
)
"""The fields :func:`_state` sets, in its order."""


def _state(speed, power, gap, leader, depth=3.0, area=1500.0, stream=0.0) -> FollowerState:
    """A :class:`FollowerState` of arrays broadcast to one length (SI units)."""
    values = (speed, power, gap, leader, depth, area, stream)
    return FollowerState(*np.broadcast_arrays(*(np.asarray(v, float) for v in values)))


def _full_power_actor(env: EnvConfig) -> NumpyActor:
    """An actor that asks for full power whatever it sees (bias 10 before the tanh)."""
    size = ObservationSpec.from_env(env).size
    return NumpyActor(weights=(np.zeros((1, size)),), biases=(np.array([10.0]),))


def _follow_at_full_power(
    guard: CoastGuard | None,
    leader: np.ndarray | Callable[[int], np.ndarray],
    river: dynamics.RiverGeometry,
    speed: np.ndarray,
    power: np.ndarray,
    gap: np.ndarray,
    steps: int,
    rise_w_s: float = 8000.0,
    cut_w_s: float = 8000.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Followers asking for full power behind leaders holding their speed (1 s steps).

    ``leader`` is the leaders' speed over ground (m/s), or a function of the step giving it
    (leaders that change their speed). The power asked for is capped by ``guard`` (``None``:
    unguarded) and moves within the rate bound (``rise_w_s`` up, ``cut_w_s`` down, W/s; 0:
    none). Returns the final speeds (m/s) and gaps (m), and the lowest speeds and gaps on the
    way (starting values included).
    """
    position = np.zeros_like(speed)
    slowest, least = speed.copy(), gap.copy()
    speed_at = leader if callable(leader) else lambda _: leader
    for step in range(steps):
        leader = speed_at(step)
        sensed = _state(speed, power, gap, leader, *river)
        asked = np.full_like(speed, VESSEL.p_max_w)
        if guard is not None:
            asked = np.minimum(asked, coast_guard_cap_w(guard, sensed))
        power = rate_limited_power_w(asked, power, rise_w_s, 1.0, cut_w_s)
        speed, moved, _ = dynamics.step(VESSEL, power, speed, position, river, 1.0)
        gap = gap - (moved - position) + (leader + speed_at(step + 1)) / 2.0
        position = moved
        slowest, least = np.minimum(slowest, speed), np.minimum(least, gap)
    return speed, gap, slowest, least


def _guarded_env(tmp_path: Path, settings: str) -> EnvConfig:
    """The environment of a train TOML: an 8 kW/s bound, the coast guard and ``settings``."""
    path = tmp_path / "train.toml"
    path.write_text(f"[env]\npower_rate_limit_w_s = 8000.0\ncoast_guard = true\n{settings}")
    return load_train_config(path).env


def _saved_guard(tmp_path: Path, env: EnvConfig) -> tuple[NumpyActor, CoastGuard | None]:
    """A full-power actor of ``env`` saved as a policy: the actor and the guard loaded back."""
    actor = _full_power_actor(env).with_environment(env)
    save_policy(tmp_path / "guarded", actor, ObservationSpec.from_env(env), {})
    return actor, load_policy(tmp_path / "guarded").coast_guard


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
        start = coast_guard_gap_m(guard, _state(speed, power, gap, leader, depth, area, stream))
        assert start.min() > 300.0
        rise_w_s = 8000.0 if cut_w_s else 0.0
        lowest[guarded] = _follow_at_full_power(
            guard if guarded else None, leader, river, speed, power, gap, 2500, rise_w_s, cut_w_s
        )[3]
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


def test_a_policy_copied_with_a_changed_guard_keeps_everything_else(tmp_path: Path) -> None:
    env = EnvConfig(power_rate_limit_w_s=8000.0, coast_guard=True, coast_guard_hold=True)
    actor, guard = _saved_guard(tmp_path, env)
    source = tmp_path / "guarded"
    (source / "evaluation.md").write_text("as trained")
    before = (source / "policy.json").read_text()
    stale = tmp_path / "copy"
    stale.mkdir()
    (stale / "left_over.txt").write_text("from an earlier copy")
    changed = copy_with_guard(source, stale, time_gap_s=42.5, min_gap_m=0.0)
    assert changed == replace(guard, time_gap_s=42.5, min_gap_m=0.0)
    copied = load_policy(stale)
    assert copied.coast_guard == changed
    assert copied.coast_guard.hold_speed_ms == guard.hold_speed_ms  # the rest as trained
    for w, w_copied in zip(actor.weights, copied.weights, strict=True):
        np.testing.assert_array_equal(np.float32(w), w_copied)
    assert (stale / "evaluation.md").read_text() == "as trained"
    assert not (stale / "left_over.txt").exists()  # replaced, not merged
    assert (source / "policy.json").read_text() == before
    # bad settings are refused before anything is written; no scratch folder is left
    with pytest.raises(ConfigError, match="not settings of the coast guard: margin_m"):
        copy_with_guard(source, tmp_path / "other", margin_m=100.0)
    with pytest.raises(ConfigError, match="coast_guard_band_m must be finite and positive"):
        copy_with_guard(source, stale, band_m=-1.0)
    assert load_policy(stale).coast_guard == changed
    assert sorted(p.name for p in tmp_path.iterdir()) == ["copy", "guarded"]
    save_policy(
        tmp_path / "plain", replace(actor, coast_guard=None), ObservationSpec.from_env(env), {}
    )
    with pytest.raises(ConfigError, match="no coast guard to change"):
        copy_with_guard(tmp_path / "plain", tmp_path / "other")


def test_an_onnx_export_states_the_guard(tmp_path: Path) -> None:
    pytest.importorskip("onnx", reason="ONNX export needs the onnx extra")
    import onnx

    env = EnvConfig(power_rate_limit_w_s=8000.0, coast_guard=True, coast_guard_min_gap_m=120.0)
    export_onnx(_full_power_actor(env).with_environment(env), tmp_path / "actor.onnx")
    doc = onnx.load(str(tmp_path / "actor.onnx")).doc_string
    for stated in ("120 m or less", "8000 W/s", "coast guard"):
        assert stated in doc


def _held(cut_w_s: float = 8000.0, hold_ms: float = 0.3, hold_s: float = 60.0) -> CoastGuard:
    """The default guard with a hold."""
    return CoastGuard(VESSEL, 150.0, 150.0, cut_w_s, hold_speed_ms=hold_ms, hold_time_s=hold_s)


def test_the_hold_is_the_power_that_holds_the_hold_speed_or_the_leaders_if_lower() -> None:
    guard = _held()
    # at the hold speed the floor holds it; below it pushes, well above it is 0
    leader = [2.0, 2.0, 2.0, 0.05, -0.05]
    state = _state([0.3, 0.1, 2.0, 0.05, 0.0], 0.0, 100.0, leader, stream=-1.0)
    floor = coast_guard_hold_w(guard, state)
    held = dynamics.acceleration(VESSEL, floor, state.speed_ms, state.river)
    assert held[0] == pytest.approx(0.0, abs=1e-9)
    assert floor[0] > 0.0  # against the stream, holding 0.3 m/s over ground takes power
    assert held[1] == pytest.approx((0.3 - 0.1) / 60.0)
    assert floor[2] == 0.0  # 1.7 m/s above: coasting slows it by less than asked for
    # a leader slower than the hold speed is held to, even one drifting back
    assert held[3] == pytest.approx(0.0, abs=1e-9)
    assert floor[4] > 0.0
    assert held[4] == pytest.approx(-0.05 / 60.0)
    # the cap is the guard's, raised to the floor; without a hold it is the guard's alone
    plain = coast_guard_cap_w(CoastGuard(VESSEL, 150.0, 150.0, 8000.0), state)
    np.testing.assert_allclose(plain, 0.0)  # 100 m: below the margin
    np.testing.assert_allclose(coast_guard_cap_w(guard, state), np.maximum(plain, floor))
    with pytest.raises(ValueError, match="no hold"):
        coast_guard_hold_w(CoastGuard(VESSEL), state)


def test_the_hold_keeps_a_follower_whose_margin_broke_from_drifting_back() -> None:
    rng = np.random.default_rng(8)
    n = 64
    leader = rng.uniform(0.2, 1.0, n)  # a slow leader (as a platoon's that slowed)
    stream = rng.uniform(-2.0, -1.0, n)  # against the follower
    depth, area = rng.uniform(1.5, 5.0, n), rng.uniform(900.0, 2500.0, n)
    river = dynamics.RiverGeometry(depth, area, stream)
    lowest_speed, lowest_gap = {}, {}
    for guard in (_held(), CoastGuard(VESSEL, 150.0, 150.0, 8000.0)):
        held = guard.hold_speed_ms is not None
        speed = leader - rng.uniform(0.0, 0.1, n)  # not closing, 100 m behind: inside the margin
        power = dynamics.power_for_acceleration(VESSEL, 0.0, speed, river)
        gap = np.full(n, 100.0)
        _, _, slowest, least = _follow_at_full_power(guard, leader, river, speed, power, gap, 1200)
        lowest_speed[held], lowest_gap[held] = slowest, least
    assert lowest_speed[False].min() < -0.2  # at zero power the stream carries it back
    assert (lowest_speed[False] < 0.0).mean() > 0.5
    assert lowest_speed[True].min() > 0.0  # held: it never goes backwards
    # and never closes in: it is held no faster than the leader, then guarded as before
    assert lowest_gap[True].min() > 99.0


def test_a_hold_is_validated_kept_in_the_policy_and_stated_in_onnx(tmp_path: Path) -> None:
    for bad in ({"coast_guard_hold_speed_ms": -0.1}, {"coast_guard_hold_time_s": 0.0}):
        with pytest.raises(ConfigError, match=next(iter(bad))):
            EnvConfig(coast_guard=True, coast_guard_hold=True, **bad)
    with pytest.raises(ConfigError, match="set coast_guard = true too"):
        EnvConfig(coast_guard_hold=True)
    with pytest.raises(ConfigError, match="both hold_speed_ms and hold_time_s"):
        CoastGuard(VESSEL, hold_speed_ms=0.3)
    assert EnvConfig(coast_guard=True).coast_guard_params().hold_speed_ms is None
    env = _guarded_env(tmp_path, "coast_guard_hold = true\ncoast_guard_hold_speed_ms = 0.5\n")
    guard = env.coast_guard_params()
    assert (guard.hold_speed_ms, guard.hold_time_s) == (0.5, EnvConfig().coast_guard_hold_time_s)
    actor, loaded = _saved_guard(tmp_path, env)
    assert loaded == guard
    # a block written before the hold (without its keys) reads as a guard without one
    block = guard.to_json()
    assert CoastGuard.from_json(block) == guard
    old = {key: value for key, value in block.items() if not key.startswith("hold")}
    assert CoastGuard.from_json(old) == replace(guard, hold_speed_ms=None, hold_time_s=None)
    with pytest.raises(ConfigError, match="hold_time_s"):
        CoastGuard.from_json({**old, "hold_speed_ms": 0.5})
    pytest.importorskip("onnx", reason="ONNX export needs the onnx extra")
    import onnx

    export_onnx(actor, tmp_path / "actor.onnx")
    assert "min(0.5 m/s, the leader's speed)" in onnx.load(str(tmp_path / "actor.onnx")).doc_string


def test_a_time_headway_raises_the_margin_by_the_time_gap_times_the_speed() -> None:
    rng = np.random.default_rng(11)
    n = 200
    speed = rng.uniform(-0.5, 6.0, n)
    values = (
        speed,
        rng.uniform(0.0, 8e5, n),
        rng.uniform(50.0, 900.0, n),
        rng.uniform(0.0, 6.0, n),
        rng.uniform(1.5, 5.0, n),
        rng.uniform(900.0, 2500.0, n),
        rng.uniform(-1.5, 1.5, n),
    )
    state = _state(*values)
    timed = coast_guard_cap_w(CoastGuard(VESSEL, 100.0, 75.0, 8000.0, time_gap_s=30.0), state)
    # follower by follower, the fixed margin of 100 m + 30 s x its speed over ground (>= 0)
    for i in range(n):
        one = _state(*(v[i : i + 1] for v in values))
        margin = 100.0 + 30.0 * max(speed[i], 0.0)
        fixed = coast_guard_cap_w(CoastGuard(VESSEL, margin, 75.0, 8000.0), one)
        assert timed[i] == pytest.approx(fixed[0], abs=1e-6)
    assert 0.1 < (timed == 0.0).mean() < 0.9  # the sample covers both sides of the margin
    # a time gap of 0 is the fixed margin
    plain = coast_guard_cap_w(CoastGuard(VESSEL, 100.0, 75.0, 8000.0), state)
    zero = coast_guard_cap_w(CoastGuard(VESSEL, 100.0, 75.0, 8000.0, time_gap_s=0.0), state)
    np.testing.assert_array_equal(zero, plain)


def test_with_a_time_headway_the_follower_settles_further_back_the_faster_it_goes() -> None:
    rng = np.random.default_rng(12)
    n = 64
    leader = rng.uniform(1.5, 3.5, n)  # leaders a follower at full power can catch
    stream = rng.uniform(-0.5, 0.5, n)
    depth, area = rng.uniform(2.0, 5.0, n), rng.uniform(1200.0, 2500.0, n)
    river = dynamics.RiverGeometry(depth, area, stream)
    guard = CoastGuard(VESSEL, 100.0, 75.0, 8000.0, time_gap_s=30.0)
    speed = leader + rng.uniform(0.0, 1.0, n)
    power = dynamics.power_for_acceleration(VESSEL, 0.0, speed, river)
    start = np.full(n, 1500.0)
    speed, gap, _, least = _follow_at_full_power(guard, leader, river, speed, power, start, 6000)
    settled = np.abs(speed - leader) < 0.01
    assert settled.mean() > 0.9
    headway = 100.0 + 30.0 * leader
    # settled at the leader's speed, inside the band above the speed's margin
    assert (gap[settled] > headway[settled] - 5.0).all()
    assert (gap[settled] < headway[settled] + 75.0 + 5.0).all()
    assert least.min() > 100.0 + 30.0 * leader.min() - 5.0
    # the faster pairs keep the larger gaps: the gap grows with the speed
    assert np.corrcoef(leader[settled], gap[settled])[0, 1] > 0.9


@pytest.mark.parametrize(
    ("setting", "value", "stated"),
    [
        ("time_gap_s", 30.0, "80 m grow by 30 s times the follower's speed over ground"),
        ("leader_slowdown_ms", 0.75, "The leader is taken 0.75 m/s slower over ground than it is"),
        ("leader_coast_floor_ms", 2.0, "coast like the follower down to 2 m/s through the water"),
    ],
)
def test_a_guard_setting_is_validated_kept_in_the_policy_and_stated_in_onnx(
    tmp_path: Path, setting: str, value: float, stated: str
) -> None:
    """The time headway and the leader slowdown: TOML, policy.json (old blocks), ONNX."""
    key = f"coast_guard_{setting}"
    for bad in (-1.0, float("inf"), float("nan")):
        with pytest.raises(ConfigError, match=key):
            EnvConfig(coast_guard=True, **{key: bad})
    with pytest.raises(ConfigError, match="set coast_guard = true too"):
        EnvConfig(**{key: value})
    assert getattr(EnvConfig(coast_guard=True).coast_guard_params(), setting) == 0.0
    env = _guarded_env(tmp_path, f"coast_guard_min_gap_m = 80.0\n{key} = {value}\n")
    guard = env.coast_guard_params()
    assert (guard.min_gap_m, getattr(guard, setting)) == (80.0, value)
    actor, loaded = _saved_guard(tmp_path, env)
    assert loaded == guard
    # a block without it (every policy written before) reads as the guard without it
    block = guard.to_json()
    assert block[setting] == value
    old = {name: v for name, v in block.items() if name != setting}
    assert CoastGuard.from_json(old) == replace(guard, **{setting: 0.0})
    assert setting not in CoastGuard(VESSEL).to_json()
    pytest.importorskip("onnx", reason="ONNX export needs the onnx extra")
    import onnx

    export_onnx(actor, tmp_path / "actor.onnx")
    assert stated in onnx.load(str(tmp_path / "actor.onnx")).doc_string


def test_the_fixed_point_cap_is_validated_kept_in_the_policy_and_stated_in_onnx(
    tmp_path: Path,
) -> None:
    with pytest.raises(ConfigError, match="set coast_guard = true too"):
        EnvConfig(coast_guard_fixed_point_cap=True)
    env = _guarded_env(
        tmp_path, "coast_guard_leader_coast_floor_ms = 2.0\ncoast_guard_fixed_point_cap = true\n"
    )
    guard = env.coast_guard_params()
    assert guard.fixed_point_cap
    assert guard.leader_coast_floor_ms == 2.0
    actor, loaded = _saved_guard(tmp_path, env)
    assert loaded == guard
    block = guard.to_json()
    assert block["fixed_point_cap"] is True
    old = {name: v for name, v in block.items() if name != "fixed_point_cap"}
    assert CoastGuard.from_json(old) == replace(guard, fixed_point_cap=False)
    assert "fixed_point_cap" not in CoastGuard(VESSEL).to_json()
    with pytest.raises(ConfigError, match=r"action\.coast_guard"):
        CoastGuard.from_json(block | {"fixed_point_cap": "yes"})
    pytest.importorskip("onnx", reason="ONNX export needs the onnx extra")
    import onnx

    export_onnx(actor, tmp_path / "actor.onnx")
    assert (
        "The cap is at most its fixed point" in onnx.load(str(tmp_path / "actor.onnx")).doc_string
    )


def test_a_leader_slowdown_is_the_guard_behind_a_leader_that_much_slower() -> None:
    rng = np.random.default_rng(13)
    n = 200
    stream = rng.uniform(-1.5, 1.5, n)
    values = (
        rng.uniform(0.0, 6.0, n),
        rng.uniform(0.0, 8e5, n),
        rng.uniform(50.0, 900.0, n),
        stream + rng.uniform(0.0, 4.0, n),  # some leaders below the floor already
        rng.uniform(1.5, 5.0, n),
        rng.uniform(900.0, 2500.0, n),
        stream,
    )
    state = _state(*values)
    guard = CoastGuard(VESSEL, 100.0, 75.0, 8000.0, leader_slowdown_ms=1.0)
    slowed = guard_leader_speed_ms(guard, state)
    # 1 m/s slower, but not below 0.5 m/s through the water; a leader below that keeps its speed
    floor = np.minimum(state.leader_speed_ms, stream + dynamics.COAST_LEADER_FLOOR_MS)
    np.testing.assert_allclose(slowed, np.maximum(state.leader_speed_ms - 1.0, floor))
    assert (slowed < state.leader_speed_ms - 0.99).mean() > 0.5
    assert (slowed == state.leader_speed_ms).any()
    plain = CoastGuard(VESSEL, 100.0, 75.0, 8000.0)
    behind_slower = replace(state, leader_speed_ms=slowed)
    np.testing.assert_allclose(
        coast_guard_gap_m(guard, state), coast_guard_gap_m(plain, behind_slower)
    )
    capped = coast_guard_cap_w(guard, state)
    np.testing.assert_allclose(capped, coast_guard_cap_w(plain, behind_slower))
    held = coast_guard_cap_w(plain, state)
    assert (capped <= held + 1e-9).all()
    assert (capped < held - 1.0).mean() > 0.2
    # the hold still holds the follower at the leader's speed as it is, not at the slower one
    hold = CoastGuard(VESSEL, 100.0, 75.0, 8000.0, 0.3, 60.0, leader_slowdown_ms=1.0)
    np.testing.assert_allclose(
        coast_guard_hold_w(hold, state),
        coast_guard_hold_w(replace(hold, leader_slowdown_ms=0), state),
    )


def test_with_a_leader_slowdown_the_margin_holds_when_the_leader_drops_by_as_much() -> None:
    rng = np.random.default_rng(14)
    n = 64
    before = rng.uniform(2.5, 4.0, n)  # leaders a follower at full power can catch
    river = dynamics.RiverGeometry(
        rng.uniform(2.0, 5.0, n), rng.uniform(1200.0, 2500.0, n), rng.uniform(-0.5, 0.5, n)
    )
    after = before - 1.0  # at step 4000, every leader loses 1 m/s at once

    def leader(step: int) -> np.ndarray:
        return before if step < 4000 else after

    least = {}
    for slowdown in (0.0, 1.0):
        guard = CoastGuard(VESSEL, 100.0, 75.0, 8000.0, leader_slowdown_ms=slowdown)
        speed = before + rng.uniform(0.0, 1.0, n)
        power = dynamics.power_for_acceleration(VESSEL, 0.0, speed, river)
        start = np.full(n, 1500.0)
        speed, _, _, least[slowdown] = _follow_at_full_power(
            guard, leader, river, speed, power, start, 7000
        )
        assert (np.abs(speed - after) < 0.05).mean() > 0.9  # caught up again by the end
    # allowed for, the drop leaves the margin (less a few metres of 1 s steps); not allowed
    # for, it breaks it
    assert least[1.0].min() > 95.0
    assert least[0.0].min() < 60.0


def _coasting_leaders(
    before: np.ndarray, river: dynamics.RiverGeometry, floor_ms: float, cut_step: int, steps: int
) -> np.ndarray:
    """Leader speeds over ground by 1 s step: ``before``, then coasting from ``cut_step`` on.

    Leaders like the follower, at zero power down to ``floor_ms`` through the water, held
    there; rows are steps.
    """
    speeds = np.empty((steps + 1, before.size))
    speeds[: cut_step + 1] = before
    position = np.zeros_like(before)
    for step in range(cut_step, steps):
        new, position, _ = dynamics.step(
            VESSEL, np.zeros_like(before), speeds[step], position, river, 1.0
        )
        speeds[step + 1] = np.maximum(new, np.minimum(speeds[step], river.stream_ms + floor_ms))
    return speeds


def test_with_a_coast_floor_the_margin_holds_when_the_leader_cuts_its_power() -> None:
    rng = np.random.default_rng(16)
    n = 64
    river = dynamics.RiverGeometry(
        rng.uniform(2.0, 5.0, n), rng.uniform(1200.0, 2500.0, n), rng.uniform(-0.5, 0.5, n)
    )
    before = river.stream_ms + rng.uniform(3.0, 4.0, n)  # through the water, above the floor
    leaders = _coasting_leaders(before, river, 2.0, 4000, 7000)
    assert (leaders[-1] - river.stream_ms < 2.01).all()  # every leader is down to the floor
    least = {}
    for floor in (0.0, 2.0):
        guard = CoastGuard(VESSEL, 100.0, 75.0, 8000.0, leader_coast_floor_ms=floor)
        speed = before + rng.uniform(0.0, 1.0, n)
        power = dynamics.power_for_acceleration(VESSEL, 0.0, speed, river)
        start = np.full(n, 1500.0)
        speed, _, _, least[floor] = _follow_at_full_power(
            guard, lambda step: leaders[step], river, speed, power, start, 7000
        )
        assert (np.abs(speed - leaders[-1]) < 0.05).mean() > 0.9  # following again at the end
    # the leader's cut allowed for, it leaves the margin (less a few metres of 1 s steps and
    # the prediction's held deceleration); a leader taken to hold its speed breaks it
    assert least[2.0].min() > 95.0
    assert least[0.0].min() < 60.0


def test_a_coast_floor_costs_no_margin_at_the_leaders_speed_and_zero_power() -> None:
    rng = np.random.default_rng(17)
    n = 100
    stream = rng.uniform(-1.0, 1.0, n)
    speed = stream + rng.uniform(2.0, 5.0, n)
    gap = rng.uniform(100.0, 800.0, n)
    depth, area = rng.uniform(1.0, 5.0, n), rng.uniform(800.0, 2500.0, n)
    coasting = CoastGuard(VESSEL, 100.0, 75.0, 8000.0, leader_coast_floor_ms=2.0)
    plain = replace(coasting, leader_coast_floor_ms=0.0)
    steady = _state(speed, 0.0, gap, speed, depth, area, stream)
    np.testing.assert_allclose(coast_guard_gap_m(coasting, steady), gap)
    # closing, or at power (a leader coasting over the follower's cut), it costs margin
    for changes in ({"speed_ms": speed + 0.5}, {"power_w": np.full(n, 6e5)}):
        state = replace(steady, **changes)
        lost = coast_guard_gap_m(plain, state) - coast_guard_gap_m(coasting, state)
        above_floor = steady.leader_speed_ms - stream > 2.0
        assert (lost[above_floor] > 0.0).all()
        assert np.median(lost[above_floor]) > 10.0
        np.testing.assert_allclose(lost[~above_floor], 0.0, atol=1e-9)


def _cut_and_coast_least_gap_m(
    state: FollowerState, cut_w_s: float, leader_coasts_after_s: np.ndarray, floor_ms: float
) -> np.ndarray:
    """The least gap (m) of followers cutting their power at ``cut_w_s`` and coasting.

    Their leaders (vessels like them, in the same river) hold their speed for
    ``leader_coasts_after_s`` (s), then cut their power at once and coast down to
    ``floor_ms`` through the water; 0.25 s steps, 3 000 s.
    """
    river = state.river
    speed, leader = state.speed_ms.copy(), state.leader_speed_ms.copy()
    gap, least = state.gap_m.copy(), state.gap_m.copy()
    floor = np.minimum(leader, river.stream_ms + floor_ms)
    zero, origin, dt = np.zeros_like(speed), np.zeros_like(speed), 0.25
    for step in range(12000):
        power = np.maximum(state.power_w - cut_w_s * step * dt, 0.0)
        new_speed, moved, _ = dynamics.step(VESSEL, power, speed, origin, river, dt)
        coasted, _, _ = dynamics.step(VESSEL, zero, leader, origin, river, dt)
        coasting = step * dt >= leader_coasts_after_s
        new_leader = np.where(coasting, np.maximum(coasted, np.minimum(leader, floor)), leader)
        gap = gap - moved + (leader + new_leader) / 2.0 * dt
        speed, leader = new_speed, new_leader
        least = np.minimum(least, gap)
    return least


def test_the_ramp_share_is_the_part_of_the_cut_the_leader_coasts_over() -> None:
    rng = np.random.default_rng(19)
    n = 48
    stream = rng.uniform(-0.5, 0.5, n)
    speed = stream + rng.uniform(3.5, 5.0, n)  # through the water, above the 2 m/s floor
    leader = speed - rng.uniform(0.0, 0.8, n)
    power = rng.uniform(2e5, 6e5, n)
    state = _state(speed, power, 2000.0, leader, rng.uniform(2.5, 5.0, n), 1800.0, stream)
    cut = 8000.0
    ramp_s = power / cut
    shares = (0.0, 0.5, 1.0)
    # the integrations of every share (the leader coasting after (1 - share) of the cut), in
    # one batch of 3 x n followers (the dynamics are row by row: the same as one by one)
    tiled = _state(*(np.tile(getattr(state, name), len(shares)) for name in STATE_FIELDS))
    coasts_after = np.concatenate([(1.0 - share) * ramp_s for share in shares])
    integrated = _cut_and_coast_least_gap_m(tiled, cut, coasts_after, 2.0).reshape(-1, n)
    gaps, leasts = {}, dict(zip(shares, integrated, strict=True))
    for share, least in leasts.items():
        guard = CoastGuard(
            VESSEL, 100.0, 75.0, cut, leader_coast_floor_ms=2.0, leader_coast_ramp_share=share
        )
        gaps[share] = coast_guard_gap_m(guard, state)
        # the leader coasting over the last share of the cut leaves at least the guard gap:
        # the prediction errs towards closing (over the cut the follower is taken to hold its
        # speed where it slows, by 40 to 70 m here in the median), but within 100 m
        assert (least > gaps[share] - 1.0).all()
        assert np.median(least - gaps[share]) < 100.0
    # a leader coasting over more of the cut sheds more speed: the gap left is smaller
    assert (gaps[0.0] > gaps[0.5] + 1.0).all()
    assert (gaps[0.5] > gaps[1.0] + 1.0).all()
    # share 0 is the leader holding its speed over the cut, then coasting with the follower
    held = coast_guard_gap_m(CoastGuard(VESSEL, 100.0, 75.0, cut), state)
    after_cut = leasts[0.0]  # the leader coasting only once the follower's power is out
    assert (after_cut < held - 1.0).mean() > 0.3  # a leader holding on does not foresee (40 %)
    # at zero power there is no cut: every share is the same
    coasting = replace(state, power_w=np.zeros(n))
    for share in (0.0, 0.5):
        guard = CoastGuard(
            VESSEL, 100.0, 75.0, cut, leader_coast_floor_ms=2.0, leader_coast_ramp_share=share
        )
        np.testing.assert_allclose(
            coast_guard_gap_m(guard, coasting),
            coast_guard_gap_m(replace(guard, leader_coast_ramp_share=1.0), coasting),
        )


def test_the_ramp_share_is_validated_kept_in_the_policy_and_stated_in_onnx(
    tmp_path: Path,
) -> None:
    key = "coast_guard_leader_coast_ramp_share"
    for bad in (-0.1, 1.5, float("nan")):
        with pytest.raises(ConfigError, match=key):
            EnvConfig(coast_guard=True, coast_guard_leader_coast_floor_ms=2.0, **{key: bad})
    with pytest.raises(ConfigError, match="set coast_guard = true too"):
        EnvConfig(**{key: 0.5})
    with pytest.raises(ConfigError, match="coast_guard_leader_coast_floor_ms > 0"):
        EnvConfig(coast_guard=True, **{key: 0.5})
    env = _guarded_env(tmp_path, f"coast_guard_leader_coast_floor_ms = 2.0\n{key} = 0.25\n")
    guard = env.coast_guard_params()
    assert guard.leader_coast_ramp_share == 0.25
    actor, loaded = _saved_guard(tmp_path, env)
    assert loaded == guard
    block = guard.to_json()
    assert block["leader_coast_ramp_share"] == 0.25
    old = {name: v for name, v in block.items() if name != "leader_coast_ramp_share"}
    assert CoastGuard.from_json(old) == replace(guard, leader_coast_ramp_share=1.0)
    assert "leader_coast_ramp_share" not in replace(guard, leader_coast_ramp_share=1.0).to_json()
    pytest.importorskip("onnx", reason="ONNX export needs the onnx extra")
    import onnx

    export_onnx(actor, tmp_path / "actor.onnx")
    stated = "holds its speed over the first 0.75 of the follower's cut"
    assert stated in onnx.load(str(tmp_path / "actor.onnx")).doc_string


def _fixed_point_case(n: int, seed: int) -> tuple[CoastGuard, FollowerState]:
    """A fixed-point guard and ``n`` random follower states, many inside its band."""
    rng = np.random.default_rng(seed)
    stream = rng.uniform(-1.0, 1.0, n)
    leader = stream + rng.uniform(2.0, 4.5, n)
    state = _state(
        leader + rng.uniform(-0.5, 1.0, n),
        rng.uniform(0.0, 1e6, n),
        rng.uniform(150.0, 900.0, n),
        leader,
        rng.uniform(1.0, 5.0, n),
        rng.uniform(800.0, 2500.0, n),
        stream,
    )
    state = replace(state, leader_accel_ms2=np.zeros(n))  # an optional field set
    guard = CoastGuard(
        VESSEL, 25.0, 50.0, 12000.0, time_gap_s=40.0, leader_coast_floor_ms=2.0,
        fixed_point_cap=True,
    )  # fmt: skip
    return guard, state


def test_the_fixed_point_cap_keeps_its_own_place_in_the_band() -> None:
    guard, state = _fixed_point_case(3000, seed=18)
    present = coast_guard_cap_w(replace(guard, fixed_point_cap=False), state)
    capped = coast_guard_cap_w(guard, state)
    assert (capped <= present + 1e-6).all()
    assert ((capped < present - 1e3) & (state.power_w < present)).any()  # it binds below P
    # one Newton step: taken at the new cap, the plain cap is much nearer to it than the
    # plain cap at the present power was to the present power
    share = capped / VESSEL.p_max_w
    inside = (share > 1e-3) & (share < 0.999) & (capped < present - 1.0)
    assert inside.sum() > 20
    plain = replace(guard, fixed_point_cap=False)
    residual = np.abs(present - state.power_w)
    again = coast_guard_cap_w(plain, replace(state, power_w=capped))
    assert np.median((np.abs(again - capped) / residual)[inside]) < 0.1


def _two_plain_caps_newton_w(guard: CoastGuard, state: FollowerState) -> np.ndarray:
    """The fixed-point cap from two calls of the plain cap, W: the formula, written out."""
    from ais_follow.sim.simulator import FIXED_POINT_STEP

    plain = replace(guard, fixed_point_cap=False)
    p_max = VESSEL.p_max_w
    present = np.clip(state.power_w / p_max, 0.0, 1.0)
    share = coast_guard_cap_w(plain, state) / p_max
    above_w = coast_guard_cap_w(plain, replace(state, power_w=(present + FIXED_POINT_STEP) * p_max))
    slope = np.maximum((share - above_w / p_max) / FIXED_POINT_STEP, 0.0)
    newton = np.clip(present + (share - present) / (1.0 + slope), 0.0, 1.0)
    return np.minimum(share, newton) * p_max


@pytest.mark.parametrize("shape", [(), (600,), (20, 30)])
def test_the_fixed_point_cap_is_the_newton_step_from_two_plain_caps(shape) -> None:
    # the cap at the present power and one FIXED_POINT_STEP above it are evaluated in one
    # stacked call; they must be what two calls of the plain cap give, for any batch shape
    guard, state = _fixed_point_case(600, seed=19)
    expected = _two_plain_caps_newton_w(guard, state)
    share = expected / VESSEL.p_max_w
    inside = (share > 0.01) & (share < 0.99)
    assert inside.sum() > 20  # the Newton step matters only inside the band
    plain_w = coast_guard_cap_w(replace(guard, fixed_point_cap=False), state)
    assert (expected < plain_w - 1e3).sum() > 10  # and binds below the plain cap there
    pick = int(np.flatnonzero(inside)[0])

    def shaped(values: np.ndarray | None) -> np.ndarray | None:
        if values is None:
            return None
        return values[pick] if shape == () else values.reshape(shape)

    state = FollowerState(*(shaped(getattr(state, f)) for f in state.__dataclass_fields__))
    expected = shaped(expected)
    capped = coast_guard_cap_w(guard, state)
    assert np.shape(capped) == shape
    np.testing.assert_allclose(capped, expected, rtol=1e-9, atol=1e-6)


def _every_part_guard(squat: bool = False) -> CoastGuard:
    """A guard with every part the shipped policy's has (and a squat cap, optionally)."""
    squat_cap = dict(max_squat_m=0.12, squat_time_s=30.0, squat_stream_share=0.4) if squat else {}
    return CoastGuard(
        VESSEL, 0.0, 50.0, 12000.0, hold_speed_ms=0.3, hold_time_s=60.0, time_gap_s=47.5,
        leader_slowdown_ms=2.0, leader_decel_filter_s=60.0, leader_decel_horizon_s=100.0,
        leader_coast_floor_ms=2.0, leader_coast_ramp_share=0.5, fixed_point_cap=True,
        **squat_cap,
    )  # fmt: skip


def _filtered_case(n: int, seed: int) -> FollowerState:
    """``n`` follower states with the leader's filtered acceleration the filtered guard reads,
    a quarter of them slow (-0.3 to 0.6 m/s over ground), where the hold lifts the cap."""
    _, state = _fixed_point_case(n, seed)
    rng = np.random.default_rng(seed + 1)
    speed = state.speed_ms.copy()
    speed[: n // 4] = rng.uniform(-0.3, 0.6, n // 4)
    filtered = rng.normal(0.0, 0.01, n)
    return replace(state, speed_ms=speed, leader_accel_filtered_ms2=filtered)


def _guard_gap_from_its_parts_m(guard: CoastGuard, state: FollowerState) -> np.ndarray:
    """The guard gap written out from the public parts, each resistance evaluated apart, m."""
    predicted = replace(state, leader_speed_ms=guard_leader_speed_ms(guard, state))
    power = np.maximum(state.power_w, 0.0)
    ramp_s = power / guard.cut_rate_w_s
    gain = np.maximum(dynamics.acceleration(VESSEL, power / 2.0, state.speed_ms, state.river), 0)
    leader_end, leader_run_m = coasting_leader_over_ramp(guard, predicted, ramp_s)
    closing = state.speed_ms * ramp_s + gain * ramp_s**2 / 2.0 - leader_run_m
    coasting = dynamics.coasting_closing_m(
        VESSEL,
        state.speed_ms + gain * ramp_s,
        leader_end,
        state.river,
        leader_floor_ms=guard.leader_coast_floor_ms,
    )
    return state.gap_m - closing - coasting


@pytest.mark.parametrize("squat", [False, True])
def test_the_guards_parts_share_one_resistance_and_give_what_they_give_apart(
    monkeypatch: pytest.MonkeyPatch, squat: bool
) -> None:
    # the follower's resistance (its gain over the cut, the hold, the squat cap) and the
    # leader's (its coasting over the cut) are evaluated once, in one call under numpy; the
    # cap must be what the parts give with every resistance evaluated on its own
    guard, state = _every_part_guard(squat), _filtered_case(400, seed=23)
    np.testing.assert_allclose(
        coast_guard_gap_m(guard, state), _guard_gap_from_its_parts_m(guard, state), atol=1e-9
    )
    hold_w = coast_guard_hold_w(guard, state)
    assert ((hold_w > 0) & (hold_w < VESSEL.p_max_w)).sum() > 10  # the hold matters
    unheld = replace(
        guard, hold_speed_ms=None, hold_time_s=None, max_squat_m=None, squat_time_s=None,
        squat_stream_share=0.0,
    )  # fmt: skip
    expected = np.maximum(coast_guard_cap_w(unheld, state), hold_w)
    if squat:
        squat_w = coast_guard_squat_cap_w(guard, state)
        assert (squat_w < expected - 1e3).sum() > 10  # the squat cap binds
        expected = np.minimum(expected, squat_w)
    np.testing.assert_allclose(coast_guard_cap_w(guard, state), expected, rtol=1e-12, atol=1e-6)
    calls = []
    evaluate = dynamics.resistance

    def counted(*args, **kwargs):
        calls.append(np.shape(args[1]))
        return evaluate(*args, **kwargs)

    monkeypatch.setattr(dynamics, "resistance", counted)
    coast_guard_cap_w(guard, state)
    # the shared follower and leader (stacked), then the coasting integral's nodes
    assert calls == [(2, 400), (dynamics.COAST_NODES, 2, 400)]


def _steady_power_rate_w_s(guard: CoastGuard, steps: int = 2400) -> tuple[float, float]:
    """RMS power rate (W/s) of followers at full power asked behind steady leaders, and their
    lowest gap (m), over the last third of ``steps`` 1 s steps."""
    rng = np.random.default_rng(19)
    n = 16
    river = dynamics.RiverGeometry(
        rng.uniform(2.0, 5.0, n), rng.uniform(1200.0, 2500.0, n), rng.uniform(-0.5, 0.5, n)
    )
    leader = river.stream_ms + rng.uniform(3.0, 4.0, n)
    speed, position, gap = leader.copy(), np.zeros(n), np.full(n, 600.0)
    power = dynamics.power_for_acceleration(VESSEL, 0.0, speed, river)
    rates, least = [], np.inf
    for step in range(steps):
        sensed = _state(speed, power, gap, leader, *river)
        asked = np.minimum(VESSEL.p_max_w, coast_guard_cap_w(guard, sensed))
        new = rate_limited_power_w(asked, power, 8000.0, 1.0, 12000.0)
        if step >= 2 * steps // 3:
            rates.append(new - power)
            least = min(least, gap.min())
        power = new
        speed, moved, _ = dynamics.step(VESSEL, power, speed, position, river, 1.0)
        gap = gap - (moved - position) + leader
        position = moved
    return float(np.sqrt(np.mean(np.square(rates)))), float(least)


def test_the_fixed_point_cap_stops_the_power_swinging_behind_a_coast_floor() -> None:
    guard = CoastGuard(
        VESSEL, 25.0, 50.0, 12000.0, time_gap_s=40.0, leader_coast_floor_ms=2.0,
        fixed_point_cap=True,
    )  # fmt: skip
    swinging, _ = _steady_power_rate_w_s(replace(guard, fixed_point_cap=False))
    steady, least = _steady_power_rate_w_s(guard)
    assert swinging > 3000.0
    assert steady < 300.0
    assert least > 25.0 + 40.0 * 2.5  # settled behind the margin


def _filtered_guard(**changes: float) -> CoastGuard:
    """A guard that reads the leader's slowing from a 30 s filter over 100 s, at most 1 m/s."""
    settings = {
        "leader_slowdown_ms": 1.0,
        "leader_decel_filter_s": 30.0,
        "leader_decel_horizon_s": 100.0,
    }
    return CoastGuard(VESSEL, 100.0, 75.0, 8000.0, **settings | changes)


def test_the_filter_is_an_exponential_average_of_the_leaders_accelerations() -> None:
    rng = np.random.default_rng(15)
    noise = rng.normal(0.0, 0.184, (20_000, 4))  # the study's leader innovations, m/s a step
    filtered, trace = np.zeros(4), []
    for k, accel in enumerate(noise - 0.01):  # a steady slowing of 0.01 m/s^2 under the noise
        new = filtered_leader_accel_ms2(filtered, accel, 1.0, 30.0)
        np.testing.assert_allclose(new, filtered + (accel - filtered) / 30.0)
        filtered = new
        if k >= 1000:
            trace.append(filtered)
    trace = np.array(trace)
    # it finds the slowing and leaves sigma * sqrt(a / (2 - a)) of the noise, a = 1/30
    assert trace.mean() == pytest.approx(-0.01, abs=0.003)
    assert trace.std() == pytest.approx(0.184 * np.sqrt((1 / 30) / (2 - 1 / 30)), rel=0.1)


def test_a_filtered_guard_allows_for_the_slowing_it_reads_at_most_its_slowdown() -> None:
    guard = _filtered_guard()
    filtered = np.array([0.02, 0.0, -0.002, -0.005, -0.02, -0.5])
    state = replace(_state(np.full(6, 4.0), 0.0, 600.0, 4.0), leader_accel_filtered_ms2=filtered)
    # the deceleration times the 100 s horizon, within 0 and 1 m/s
    np.testing.assert_allclose(
        guard_leader_speed_ms(guard, state), 4.0 - np.array([0.0, 0.0, 0.2, 0.5, 1.0, 1.0])
    )
    fixed = CoastGuard(VESSEL, 100.0, 75.0, 8000.0, leader_slowdown_ms=0.5)
    assert coast_guard_cap_w(guard, state)[3] == pytest.approx(coast_guard_cap_w(fixed, state)[3])
    with pytest.raises(ValueError, match="filtered acceleration"):
        coast_guard_cap_w(guard, _state(4.0, 0.0, 600.0, 4.0))


def _guarded_rollout(config: EnvConfig, act: Callable, seed: int = 9) -> np.ndarray:
    """The engine power (W) of every step of 32 AR(1) episodes, ``(steps, 32)``."""
    return np.array([step.info["power_w"] for step in rollout(config, act, 32, seed)])


def test_a_filtered_guard_steps_in_validation_as_in_training() -> None:
    """One actor, guard and world: the guard in the step (training) and in the policy."""
    guarded = EnvConfig(
        episode_steps=400,
        initial_gap_m=400.0,
        power_rate_limit_w_s=8000.0,
        coast_guard=True,
        coast_guard_min_gap_m=100.0,
        coast_guard_band_m=75.0,
        coast_guard_leader_slowdown_ms=1.0,
        coast_guard_leader_decel_filter_s=30.0,
        coast_guard_leader_decel_horizon_s=100.0,
    )
    world = EnvConfig(episode_steps=400, initial_gap_m=400.0)  # no bound, no guard

    def full_power(state: FollowerState) -> np.ndarray:
        return np.ones_like(state.speed_ms)

    trained = _guarded_rollout(guarded, full_power)
    actor = _full_power_actor(guarded).with_environment(guarded)
    controller = RLController(replace(actor, observation=ObservationSpec.from_env(guarded)))

    def validate(state: FollowerState) -> np.ndarray:  # as validation's AR(1) runs it
        return controller(state) / VESSEL.p_max_w

    validated = _guarded_rollout(world, validate)
    assert trained.shape == validated.shape
    assert trained.shape[0] > 100
    np.testing.assert_allclose(validated, trained, rtol=1e-6, atol=1e-6)  # W: the /P_max round trip
    # a second run through the same controller starts its filter afresh
    controller.reset()
    np.testing.assert_allclose(_guarded_rollout(world, validate), validated)
    # the guard binds, and the filter matters: the fixed 1 m/s and no slowdown differ
    assert (trained < VESSEL.p_max_w - 1.0).mean() > 0.2
    for unfiltered in (
        replace(guarded, coast_guard_leader_decel_filter_s=0.0),
        replace(guarded, coast_guard_leader_decel_filter_s=0.0, coast_guard_leader_slowdown_ms=0.0),
    ):
        other = _guarded_rollout(unfiltered, full_power)
        steps = min(len(other), len(trained))
        assert np.abs(other[:steps] - trained[:steps]).max() > 1e4


def test_a_leader_filter_is_validated_kept_in_the_policy_and_stated_in_onnx(
    tmp_path: Path,
) -> None:
    with pytest.raises(ConfigError, match="set coast_guard = true too"):
        EnvConfig(coast_guard_leader_decel_filter_s=30.0)
    with pytest.raises(ConfigError, match="most slowdown allowed for"):
        EnvConfig(coast_guard=True, coast_guard_leader_decel_filter_s=30.0)
    with pytest.raises(ConfigError, match="at least the action's dt_s"):
        EnvConfig(
            coast_guard=True,
            coast_guard_leader_slowdown_ms=1.0,
            coast_guard_leader_decel_filter_s=0.5,
        )
    for name in ("leader_decel_filter_s", "leader_decel_horizon_s"):
        with pytest.raises(ConfigError, match=f"coast_guard_{name}"):
            _filtered_guard(**{name: -1.0})
    with pytest.raises(ConfigError, match="most slowdown allowed for"):
        _filtered_guard(leader_decel_horizon_s=0.0)
    assert EnvConfig(coast_guard=True).coast_guard_params().filters_leader is False
    env = _guarded_env(
        tmp_path,
        "coast_guard_leader_slowdown_ms = 1.0\ncoast_guard_leader_decel_filter_s = 30.0\n"
        "coast_guard_leader_decel_horizon_s = 100.0\n",
    )
    guard = env.coast_guard_params()
    assert (guard.leader_decel_filter_s, guard.leader_decel_horizon_s) == (30.0, 100.0)
    # without a filter the horizon is not the guard's
    assert (
        replace(env, coast_guard_leader_decel_filter_s=0.0)
        .coast_guard_params()
        .leader_decel_horizon_s
        == 0.0
    )
    actor, loaded = _saved_guard(tmp_path, env)
    assert loaded == guard
    block = guard.to_json()
    old = {k: v for k, v in block.items() if not k.startswith("leader_decel")}
    assert CoastGuard.from_json(old) == replace(
        guard, leader_decel_filter_s=0.0, leader_decel_horizon_s=0.0
    )
    assert "leader_decel_filter_s" not in CoastGuard(VESSEL, leader_slowdown_ms=1.0).to_json()
    # the filter needs the leader's acceleration sensed
    state = _state(4.0, 0.0, 600.0, 4.0)
    with pytest.raises(ConfigError, match="leaders' accelerations sensed"):
        RLController(replace(actor, observation=ObservationSpec.from_env(env)))(state)
    pytest.importorskip("onnx", reason="ONNX export needs the onnx extra")
    import onnx

    export_onnx(actor, tmp_path / "actor.onnx")
    doc = onnx.load(str(tmp_path / "actor.onnx")).doc_string
    assert "filtered over 30 s (negated) times 100 s, within 0 and 1 m/s" in doc


def test_a_policy_whose_filter_is_shorter_than_its_step_is_refused_on_load(
    tmp_path: Path,
) -> None:
    env = EnvConfig(
        power_rate_limit_w_s=8000.0,
        coast_guard=True,
        coast_guard_leader_slowdown_ms=2.0,
        coast_guard_leader_decel_filter_s=60.0,
    )
    actor = _full_power_actor(env).with_environment(env)
    save_policy(tmp_path / "guarded", actor, ObservationSpec.from_env(env), {})
    assert load_policy(tmp_path / "guarded").coast_guard.leader_decel_filter_s == 60.0
    path = tmp_path / "guarded" / "policy.json"
    description = json.loads(path.read_text())
    description["action"]["coast_guard"]["leader_decel_filter_s"] = 0.5  # the step is 1 s
    path.write_text(json.dumps(description))
    with pytest.raises(ConfigError, match=r"policy\.json: .*at least the action's dt_s \(1\.0 s\)"):
        load_policy(tmp_path / "guarded")


def _squat_capped(max_squat_m: float = 0.25, squat_time_s: float = 30.0) -> CoastGuard:
    """A guard far from binding on the gap, its squat cap at ``max_squat_m`` (m)."""
    return CoastGuard(VESSEL, 0.0, 50.0, 8000.0, max_squat_m=max_squat_m, squat_time_s=squat_time_s)


def test_the_squat_cap_is_the_power_that_steers_to_the_squats_speed_even_over_a_hold() -> None:
    guard = _squat_capped()
    depth, area, stream = np.array([4.0, 4.0, 5.0, 4.0]), 900.0, np.array([1.0, 1.0, 0.5, 0.0])
    limit = dynamics.squat_speed_ms(VESSEL, 0.25, area, dynamics.water_depth(VESSEL, depth))
    through_water = limit + np.array([0.0, -0.15, 0.3, 0.5])  # at, below, above, further
    state = _state(through_water + stream, 5e5, 1e6, 10.0, depth, area, stream)
    cap = coast_guard_squat_cap_w(guard, state)
    accel = dynamics.acceleration(VESSEL, cap, state.speed_ms, state.river)
    assert accel[0] == pytest.approx(0.0, abs=1e-9)  # holds the squat's speed
    np.testing.assert_allclose(accel[1:], np.array([0.15, -0.3, -0.5]) / 30.0, rtol=1e-9)
    # over 5 s, 0.5 m/s is 0.1 m/s^2 to shed: coasting sheds less, the cap is 0
    assert coast_guard_squat_cap_w(_squat_capped(squat_time_s=5.0), state)[3] == 0.0
    # 1e6 m of gap: the gap allows full power, the squat cap sets it
    np.testing.assert_allclose(coast_guard_cap_w(guard, state), cap)
    # the squat cap binds over the hold too (a hold at 9 m/s asks for more)
    held = replace(guard, hold_speed_ms=9.0, hold_time_s=60.0)
    assert (coast_guard_hold_w(held, state) > cap).all()
    np.testing.assert_allclose(coast_guard_cap_w(held, state), cap)
    with pytest.raises(ValueError, match="no squat cap"):
        coast_guard_squat_cap_w(CoastGuard(VESSEL), state)


def test_behind_the_squat_cap_a_follower_at_full_power_squats_no_more_than_allowed() -> None:
    rng = np.random.default_rng(7)
    n = 48
    depth, area = rng.uniform(0.3, 5.0, n), rng.uniform(700.0, 1200.0, n)
    stream = rng.uniform(-2.0, 1.0, n)
    river = dynamics.RiverGeometry(depth, area, stream)
    water = dynamics.water_depth(VESSEL, depth)
    limit = dynamics.squat_speed_ms(VESSEL, 0.25, area, water)
    start = stream + rng.uniform(0.5, 0.8, n) * limit  # below the squat's speed
    most, final = {}, {}  # each run's largest squat (m) and final speed through the water
    for capped in (False, True):
        speed, power = start.copy(), dynamics.power_for_acceleration(VESSEL, 0.0, start, river)
        position, most[capped] = np.zeros(n), np.zeros(n)
        for _ in range(1200):
            sensed = _state(speed, power, 1e6, 10.0, depth, area, stream)
            asked = np.full(n, VESSEL.p_max_w)
            if capped:
                asked = np.minimum(asked, coast_guard_cap_w(_squat_capped(), sensed))
            power = rate_limited_power_w(asked, power, 8000.0, 1.0, 8000.0)
            speed, position, _ = dynamics.step(VESSEL, power, speed, position, river, 1.0)
            squat = dynamics.squat(VESSEL, speed - stream, area, water)
            most[capped] = np.maximum(most[capped], squat)
        final[capped] = speed - stream
    unguarded = most[False] > 0.26
    assert unguarded.mean() > 0.25  # at full power, a third squat more than 0.25 m
    assert most[True].max() < 0.25 * 1.01  # behind the cap none does
    # and those that could go faster end at the squat's speed, not below it
    np.testing.assert_allclose(final[True][unguarded], limit[unguarded], rtol=1e-3)


def test_the_squat_caps_stream_share_sheds_what_a_weakening_following_stream_adds() -> None:
    share = 0.4
    shared = replace(_squat_capped(), squat_stream_share=share)
    depth, area = np.full(4, 4.0), 900.0
    stream = np.array([1.5, 1.5, -1.0, 0.0])  # with, with, against the follower, slack
    limit = dynamics.squat_speed_ms(VESSEL, 0.25, area, dynamics.water_depth(VESSEL, depth))
    # through the water at the speed the stream's weakening by its share takes to the limit
    through_water = limit - share * np.maximum(stream, 0.0) + np.array([0.0, 0.2, 0.0, 0.0])
    state = _state(through_water + stream, 5e5, 1e6, 10.0, depth, area, stream)
    cap = coast_guard_squat_cap_w(shared, state)
    accel = dynamics.acceleration(VESSEL, cap, state.speed_ms, state.river)
    assert accel[0] == pytest.approx(0.0, abs=1e-9)  # holds there
    assert accel[1] == pytest.approx(-0.2 / 30.0, rel=1e-9)  # sheds the excess
    plain = coast_guard_squat_cap_w(_squat_capped(), state)
    assert cap[0] < plain[0]  # without the share it would speed up to the limit
    np.testing.assert_allclose(cap[2:], plain[2:])  # against the stream or slack: no change
    # a follower held at the share's speed, then the stream weakens by that share at once
    river = dynamics.RiverGeometry(depth[:2], np.full(2, area), stream[:2])
    water = dynamics.water_depth(VESSEL, depth[:2])
    squats = {}
    for guard in (shared, _squat_capped()):
        speed = np.full(2, 4.0)
        power = dynamics.power_for_acceleration(VESSEL, 0.0, speed, river)
        for _ in range(1500):  # settles behind the cap at full power asked
            sensed = _state(speed, power, 1e6, 10.0, depth[:2], area, stream[:2])
            asked = np.minimum(VESSEL.p_max_w, coast_guard_cap_w(guard, sensed))
            power = rate_limited_power_w(asked, power, 8000.0, 1.0, 8000.0)
            speed, _, _ = dynamics.step(VESSEL, power, speed, np.zeros(2), river, 1.0)
        weakened = (1.0 - share) * stream[:2]
        squats[guard.squat_stream_share] = dynamics.squat(VESSEL, speed - weakened, area, water)
    np.testing.assert_allclose(squats[share], 0.25, rtol=2e-3)  # at the cap's squat, not above
    assert (squats[0.0] > 0.3).all()  # without the share, above the 0.3 m the river keeps


def test_the_squat_caps_stream_fall_leaves_the_squats_speed_after_the_stream_falls() -> None:
    """Held behind a cap that allows for a fall of the stream, a follower squats no more than
    the cap after the stream falls by that much at once, whichever way it ran; without the
    allowance it squats more than the 0.3 m the river keeps."""
    fall = 0.8
    allowed = replace(_squat_capped(), squat_stream_fall_ms=fall)
    depth, area = np.full(3, 4.0), 900.0
    stream = np.array([1.0, 0.0, -0.5])  # with the follower, slack, against it
    river = dynamics.RiverGeometry(depth, np.full(3, area), stream)
    water = dynamics.water_depth(VESSEL, depth)
    limit = dynamics.squat_speed_ms(VESSEL, 0.25, area, water)
    state = _state(limit - fall + stream, 5e5, 1e6, 10.0, depth, area, stream)
    accel = dynamics.acceleration(
        VESSEL, coast_guard_squat_cap_w(allowed, state), state.speed_ms, state.river
    )
    np.testing.assert_allclose(accel, 0.0, atol=1e-9)  # holds the squat's speed less the fall
    squats = {}
    for guard in (allowed, _squat_capped()):
        speed = np.full(3, 3.0)
        power = dynamics.power_for_acceleration(VESSEL, 0.0, speed, river)
        for _ in range(1500):  # settles behind the cap at full power asked
            sensed = _state(speed, power, 1e6, 10.0, depth, area, stream)
            asked = np.minimum(VESSEL.p_max_w, coast_guard_cap_w(guard, sensed))
            power = rate_limited_power_w(asked, power, 8000.0, 1.0, 8000.0)
            speed, _, _ = dynamics.step(VESSEL, power, speed, np.zeros(3), river, 1.0)
        fallen = speed - (stream - fall)  # through the water once the stream has fallen
        squats[guard.squat_stream_fall_ms] = dynamics.squat(VESSEL, fallen, area, water)
    np.testing.assert_allclose(squats[fall], 0.25, rtol=2e-3)  # at the cap's squat, not above
    assert (squats[0.0] > 0.3).all()  # without the allowance, above the 0.3 m the river keeps


def test_the_squat_cap_is_validated_kept_in_the_policy_and_stated_in_onnx(tmp_path: Path) -> None:
    for bad in (-0.1, float("nan"), float("inf")):
        with pytest.raises(ConfigError, match="coast_guard_max_squat_m"):
            EnvConfig(coast_guard=True, coast_guard_max_squat_m=bad)
    with pytest.raises(ConfigError, match="coast_guard_squat_time_s"):
        EnvConfig(coast_guard=True, coast_guard_max_squat_m=0.2, coast_guard_squat_time_s=0.0)
    with pytest.raises(ConfigError, match="set coast_guard = true too"):
        EnvConfig(coast_guard_max_squat_m=0.2)
    with pytest.raises(ConfigError, match="both max_squat_m and squat_time_s"):
        CoastGuard(VESSEL, max_squat_m=0.2)
    for bad in (-0.1, 1.0, float("nan")):
        with pytest.raises(ConfigError, match="coast_guard_squat_stream_share must be"):
            EnvConfig(
                coast_guard=True, coast_guard_max_squat_m=0.2, coast_guard_squat_stream_share=bad
            )
    with pytest.raises(ConfigError, match="squat cap's: set coast_guard_max_squat_m"):
        EnvConfig(coast_guard=True, coast_guard_squat_stream_share=0.3)
    for bad in (-0.1, float("nan"), float("inf")):
        with pytest.raises(ConfigError, match="coast_guard_squat_stream_fall_ms must be"):
            EnvConfig(
                coast_guard=True, coast_guard_max_squat_m=0.2, coast_guard_squat_stream_fall_ms=bad
            )
    with pytest.raises(ConfigError, match="squat_stream_fall_ms is the squat cap's"):
        CoastGuard(VESSEL, squat_stream_fall_ms=0.5)
    with pytest.raises(ConfigError, match="set coast_guard = true too"):
        EnvConfig(coast_guard_squat_stream_fall_ms=0.5)
    assert EnvConfig(coast_guard=True).coast_guard_params().max_squat_m is None
    env = _guarded_env(
        tmp_path,
        "coast_guard_max_squat_m = 0.2\ncoast_guard_squat_stream_share = 0.35\n"
        "coast_guard_squat_stream_fall_ms = 0.6\n",
    )
    guard = env.coast_guard_params()
    assert (guard.max_squat_m, guard.squat_time_s) == (0.2, EnvConfig().coast_guard_squat_time_s)
    assert guard.squat_stream_share == 0.35
    assert guard.squat_stream_fall_ms == 0.6
    actor, loaded = _saved_guard(tmp_path, env)
    assert loaded == guard
    block = guard.to_json()
    old = {name: v for name, v in block.items() if "squat" not in name}
    assert CoastGuard.from_json(old) == replace(
        guard, max_squat_m=None, squat_time_s=None, squat_stream_share=0.0, squat_stream_fall_ms=0.0
    )
    no_share = {name: v for name, v in block.items() if name != "squat_stream_share"}
    assert CoastGuard.from_json(no_share) == replace(guard, squat_stream_share=0.0)
    no_fall = {name: v for name, v in block.items() if name != "squat_stream_fall_ms"}
    assert CoastGuard.from_json(no_fall) == replace(guard, squat_stream_fall_ms=0.0)
    with pytest.raises(ConfigError, match="squat_time_s"):
        CoastGuard.from_json({**old, "max_squat_m": 0.2})
    pytest.importorskip("onnx", reason="ONNX export needs the onnx extra")
    import onnx

    export_onnx(actor, tmp_path / "actor.onnx")
    doc = onnx.load(str(tmp_path / "actor.onnx")).doc_string
    assert "a 0.2 m Barrass squat over 30 s (the guard's squat cap" in doc
    assert "takes 0.35 of a stream running with the follower as gone" in doc
