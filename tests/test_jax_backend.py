"""One physics for numpy and JAX: the same pure step, rollout and episodes on both paths.

Tolerance: float64 on both paths; every quantity agrees to 1e-9 relative to the larger of its
magnitude and its scale (:data:`SCALES`; 1 in its SI unit unless listed), so quantities that
pass through zero (an acceleration at equilibrium) are compared at their natural size.
Booleans agree exactly.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from ais_follow.errors import ConfigError
from ais_follow.rl.policy import NumpyActor
from ais_follow.sim import dynamics
from ais_follow.sim.env import VesselFollowingEnv, resolve_backend
from ais_follow.sim.observation import ObservationSpec
from ais_follow.sim.processes import AR1, ProcessState
from ais_follow.sim.rollout import evaluate_rollout, numpy_draws
from ais_follow.sim.simulator import (
    STEP_INFO,
    BatchState,
    EnvConfig,
    follower_state,
    step_batch,
)

jax = pytest.importorskip("jax", reason="the JAX backend needs the 'jax' extra")
jnp = pytest.importorskip("jax.numpy")
jb = pytest.importorskip("ais_follow.sim.jax_backend")

RELATIVE = 1e-9
SCALES = {
    "acceleration_ms2": 1e-2,
    "safety": 1e-3,
    "reward": 1e-3,
    "comfort": 1e-3,
    "squat_m": 1e-2,
}
"""Natural size of quantities much smaller than 1 in their unit."""


def assert_same(name: str, numpy_value: np.ndarray, jax_value: np.ndarray) -> None:
    """Assert one quantity agrees (see the module docstring)."""
    x, y = np.asarray(numpy_value), np.asarray(jax_value)
    assert x.shape == y.shape, name
    if x.dtype == bool:
        mismatched = np.flatnonzero(x != y)
        assert mismatched.size == 0, f"{name} differs at {mismatched[:10]}"
        return
    x, y = x.astype(float), y.astype(float)
    assert np.array_equal(np.isfinite(x), np.isfinite(y)), f"{name}: finite at other places"
    finite = np.isfinite(x)
    allowed = RELATIVE * np.maximum(np.abs(x[finite]), SCALES.get(name, 1.0))
    excess = np.abs(x[finite] - y[finite]) / allowed
    assert excess.max(initial=0.0) <= 1.0, (
        f"{name}: worst {excess.max():.3g} x the tolerance at "
        f"{np.flatnonzero(finite)[excess.argmax()]}"
    )


POWER_SHARE = AR1(0.45 * (1 - 0.99), 0.99, 0.2**2 * (1 - 0.99**2))
"""A powered leader's power share: mean 0.45, std 0.2, correlation time 100 s."""


def random_states(n: int, seed: int) -> tuple[BatchState, np.ndarray, np.ndarray]:
    """``n`` random states over the training world's ranges and beyond, with edge cases.

    Returns the state, the actions and the process innovations of one step.
    """
    rng = np.random.default_rng(seed)
    vessel = dynamics.VesselParams()
    depth = rng.uniform(0.0, 8.0, n)
    area = rng.uniform(250.0, 4000.0, n)
    stream = rng.uniform(-2.5, 2.5, n)
    v_lim = dynamics.limit_speed(vessel, area, dynamics.water_depth(vessel, depth))
    through_water = rng.uniform(-0.5, 1.0, n) * v_lim
    action = rng.uniform(0.0, 1.0, n)
    gap = rng.uniform(-5.0, 2000.0, n)
    edges = {
        # near, at and above the limit speed (semi-implicit step and barrier)
        "near_limit": lambda i: (0.84 + 0.15 * rng.random(i.size)) * v_lim[i],
        # zero power
        "zero_power": None,
        # full power from standstill through the water, and over ground
        "standstill": lambda i: np.zeros(i.size),
        # strong stream both ways
        "strong_stream": None,
        # grounding: no water below the keel at speed
        "grounding": None,
        # collision: a gap at or just below zero
        "collision": None,
    }
    groups = np.array_split(np.arange(min(n, 3000)), len(edges))
    for (name, speed_of), index in zip(edges.items(), groups, strict=True):
        if speed_of is not None:
            through_water[index] = speed_of(index)
        if name == "zero_power":
            action[index] = 0.0
        elif name == "standstill":
            action[index] = 1.0
            stream[index[::2]] = 0.0  # standstill over ground as well
        elif name == "strong_stream":
            stream[index] = np.where(index % 2 == 0, 3.0, -3.0)
        elif name == "grounding":
            depth[index] = rng.uniform(0.0, 0.05, index.size)
            through_water[index] = rng.uniform(2.0, 4.0, index.size)
        elif name == "collision":
            gap[index] = rng.uniform(-0.5, 0.5, index.size)
    speed = through_water + stream
    state = BatchState(
        speed_ms=speed,
        power_w=rng.uniform(0.0, 1.0, n) * vessel.p_max_w,
        gap_m=gap,
        follower_position_m=rng.uniform(0.0, 1e4, n),
        leader_position_m=rng.uniform(0.0, 1e4, n),
        river=ProcessState(
            leader_speed_ms=stream + rng.uniform(2.0, 6.0, n),
            depth_below_keel_m=depth,
            cross_section_m2=area,
            stream_ms=stream,
        ),
        steps=rng.integers(0, 500, n),
        done=np.zeros(n, bool),
    )
    return state, action, rng.standard_normal((4, n))


def to_jax(tree: object) -> object:
    """The same pytree as JAX arrays."""
    return jax.tree_util.tree_map(jnp.asarray, tree)


@pytest.mark.parametrize("time_gap", [False, True])
def test_numpy_and_jitted_steps_agree_on_10000_random_states(time_gap: bool) -> None:
    # with the time gap, the coast gap too (the observation that integrates the dynamics)
    config = EnvConfig(time_gap_observation=time_gap, coast_gap_observation=time_gap)
    state, action, normals = random_states(10_000, seed=1 + time_gap)
    copies = BatchState(*(np.copy(a) if isinstance(a, np.ndarray) else a for a in state))
    numpy_state, numpy_info = step_batch(config, state, action, normals)
    jax_state, jax_info = jb.step(config, to_jax(state), jnp.asarray(action), jnp.asarray(normals))
    # the numpy step is pure: its input is unchanged
    leaves = zip(jax.tree_util.tree_leaves(copies), jax.tree_util.tree_leaves(state), strict=True)
    for before, after in leaves:
        np.testing.assert_array_equal(before, after)
    assert set(numpy_info) == set(jax_info) == set(STEP_INFO)
    for key in STEP_INFO:
        assert_same(key, numpy_info[key], jax_info[key])
    for field in BatchState._fields:
        if field == "river":
            for name in ProcessState._fields:
                assert_same(name, getattr(numpy_state.river, name), getattr(jax_state.river, name))
        else:
            assert_same(field, getattr(numpy_state, field), getattr(jax_state, field))
    spec = ObservationSpec.from_env(config)
    numpy_obs = spec.build(follower_state(numpy_state))
    jax_obs = np.asarray(spec.build(follower_state(jax_state)))
    assert jax_obs.dtype == numpy_obs.dtype == np.float32
    np.testing.assert_allclose(jax_obs, numpy_obs, rtol=1e-6, atol=1e-6)  # float32 outputs
    # the edge cases were reached: semi-implicit (stiff) steps, collisions, groundings
    vessel = config.vessel
    depth = dynamics.water_depth(vessel, state.river.depth_below_keel_m)
    v_lim = dynamics.limit_speed(vessel, state.river.cross_section_m2, depth)
    assert (np.abs(state.speed_ms - state.river.stream_ms) > 0.85 * v_lim).sum() > 400
    assert numpy_info["collision"].sum() > 100
    assert numpy_info["grounding"].sum() > 100


def _random_action_episode(config: EnvConfig, backend: str) -> list[dict]:
    """A 500-step episode at seed 11 with uniform random actions: per step the info and obs."""
    env = VesselFollowingEnv(config, backend=backend)
    assert env.backend == backend
    obs, _ = env.reset(seed=11)
    actions = np.random.default_rng(3)
    rows = []
    for _ in range(500):
        action = actions.random(1)
        obs, _, terminated, truncated, info = env.step(action)
        rows.append({key: info[key] for key in STEP_INFO} | {"obs": obs, "action": action[0]})
        if terminated or truncated:
            break
    return rows


CASES = {
    "study": {},
    # a leader driven by an AR(1) engine power share, its acceleration observed
    "powered": {"leader_accel_observation": True},
    "power_rate_bound": {"power_rate_limit_w_s": 8000.0},  # bounded at 8 kW/s
    # up by at most 8 kW/s, down by at most 20 kW/s
    "faster_cut": {"power_rate_limit_w_s": 8000.0, "power_cut_rate_limit_w_s": 2e4},
    # a guard that binds from the start (600 m: 2/3 P_max)
    "coast_guard": {
        "coast_guard": True,
        "coast_guard_min_gap_m": 400.0,
        "coast_guard_band_m": 300.0,
    },
}
CASES["coast_guard_hold"] = CASES["coast_guard"] | {  # and a hold that binds below 3 m/s
    "coast_guard_hold": True,
    "coast_guard_hold_speed_ms": 3.0,
}
CASES["coast_guard_time_gap"] = CASES["coast_guard"] | {  # the margin 100 m + 60 s x the speed
    "coast_guard_min_gap_m": 100.0,
    "coast_guard_time_gap_s": 60.0,
}
CASES["coast_guard_leader_slowdown"] = CASES["coast_guard"] | {  # behind a leader 1 m/s slower
    "coast_guard_min_gap_m": 100.0,
    "coast_guard_leader_slowdown_ms": 1.0,
}
CASES["coast_guard_leader_filter"] = CASES["coast_guard_leader_slowdown"] | {  # read over 30 s
    "coast_guard_leader_decel_filter_s": 30.0,
    "coast_guard_leader_decel_horizon_s": 100.0,
}
CASES["coast_guard_leader_coasts"] = CASES["coast_guard"] | {  # behind a leader that may coast
    "coast_guard_min_gap_m": 100.0,
    "power_rate_limit_w_s": 8000.0,
    "coast_guard_leader_coast_floor_ms": 2.0,
}
CASES["coast_guard_fixed_point"] = CASES["coast_guard_leader_coasts"] | {  # and its fixed point
    "coast_guard_fixed_point_cap": True,
}
# and a leader that coasts over the second half of the follower's cut only
CASES["coast_guard_ramp_share"] = CASES["coast_guard_leader_coasts"] | {
    "coast_guard_leader_coast_ramp_share": 0.5,
}
# and a squat cap that binds (0.1 m: about 3 m/s through the water in 950 m^2)
CASES["coast_guard_squat_cap"] = CASES["coast_guard"] | {"coast_guard_max_squat_m": 0.1}
# and half of a stream with the follower taken as gone, below a 0.05 m squat cap (the 0.1 m
# cap does not bind where this episode's stream runs with the follower)
CASES["coast_guard_squat_stream_share"] = CASES["coast_guard"] | {
    "coast_guard_max_squat_m": 0.05,
    "coast_guard_squat_stream_share": 0.5,
}
# and a 1 m/s fall of the stream allowed for below a 0.1 m squat cap
CASES["coast_guard_squat_stream_fall"] = CASES["coast_guard"] | {
    "coast_guard_max_squat_m": 0.1,
    "coast_guard_squat_stream_fall_ms": 1.0,
}
WITHOUT = {
    # the guard's additions against the guard without them, and which way the power first
    # differs: the hold lets more through, the headway and the slowdown less
    "coast_guard_hold": ({"coast_guard_hold": False}, 1.0),
    "coast_guard_time_gap": ({"coast_guard_time_gap_s": 0.0}, -1.0),
    "coast_guard_leader_slowdown": ({"coast_guard_leader_slowdown_ms": 0.0}, -1.0),
    # the slowdown read from the filter is at most the fixed one's: more power gets through
    "coast_guard_leader_filter": ({"coast_guard_leader_decel_filter_s": 0.0}, 1.0),
    "coast_guard_leader_coasts": ({"coast_guard_leader_coast_floor_ms": 0.0}, -1.0),
    # below the cap's fixed point (the power rising to it), the fixed point lets less through
    "coast_guard_fixed_point": ({"coast_guard_fixed_point_cap": False}, -1.0),
    # a leader coasting over less of the cut sheds less speed over it: more power gets through
    "coast_guard_ramp_share": ({"coast_guard_leader_coast_ramp_share": 1.0}, 1.0),
    "coast_guard_squat_cap": ({"coast_guard_max_squat_m": 0.0}, -1.0),
    # a following stream taken as weaker is a faster speed through the water: less power
    "coast_guard_squat_stream_share": ({"coast_guard_squat_stream_share": 0.0}, -1.0),
    # a stream taken as falling is a faster speed through the water: less power
    "coast_guard_squat_stream_fall": ({"coast_guard_squat_stream_fall_ms": 0.0}, -1.0),
}


def _case_config(case: str) -> EnvConfig:
    """The environment of one case of the two-backend episode (500 steps)."""
    config = replace(EnvConfig(time_gap_observation=True), episode_steps=500, **CASES[case])
    if case == "powered":
        config = replace(
            config, processes=replace(config.processes, leader_power_share=POWER_SHARE)
        )
    return config


@pytest.mark.parametrize("case", list(CASES))
def test_a_500_step_episode_is_the_same_on_both_backends(case: str) -> None:
    config = _case_config(case)
    numpy_rows = _random_action_episode(config, "numpy")
    jax_rows = _random_action_episode(config, "jax")
    assert len(numpy_rows) == len(jax_rows) > 50
    for key in STEP_INFO:
        assert_same(key, [r[key] for r in numpy_rows], [r[key] for r in jax_rows])
    np.testing.assert_allclose(
        np.array([r["obs"] for r in numpy_rows]),
        np.array([r["obs"] for r in jax_rows]),
        rtol=1e-6,
        atol=1e-6,
    )
    if case in ("power_rate_bound", "faster_cut"):  # random actions: the bound binds
        rates = np.array([r["power_rate_w_s"] for r in numpy_rows])
        assert rates.max() == pytest.approx(8000.0)  # and is never exceeded
        assert -rates.min() == pytest.approx(8000.0 if case == "power_rate_bound" else 2e4)
    if case == "coast_guard":  # the guard binds, and only lowers the power asked for
        asked = np.array([r["action"] for r in numpy_rows]) * config.vessel.p_max_w
        power = np.array([r["power_w"] for r in numpy_rows])
        assert (power < asked - 1.0).mean() > 0.2
        assert (power <= asked + 1e-6).all()
        unguarded = _random_action_episode(replace(config, coast_guard=False), "numpy")
        unguarded_power = np.array([r["power_w"] for r in unguarded])
        np.testing.assert_allclose(unguarded_power, asked[: len(unguarded)])
    if case in WITHOUT:  # the addition binds: the power first differs the way it should
        change, sign = WITHOUT[case]
        without = _random_action_episode(replace(config, **change), "numpy")
        steps = min(len(without), len(numpy_rows))
        with_power = np.array([r["power_w"] for r in numpy_rows[:steps]])
        without_power = np.array([r["power_w"] for r in without[:steps]])
        first = np.flatnonzero(~np.isclose(with_power, without_power))
        assert first.size > 0
        assert sign * (with_power[first[0]] - without_power[first[0]]) > 0


def test_the_compiled_rollout_evaluates_as_the_numpy_rollout() -> None:
    config = replace(EnvConfig(), episode_steps=300, initial_gap_m=250.0)
    rng = np.random.default_rng(0)
    actor = NumpyActor(
        weights=(rng.normal(0, 0.5, (16, 7)), rng.normal(0, 0.5, (1, 16))),
        biases=(rng.normal(0, 0.1, 16), np.array([0.3])),
    )
    spec = ObservationSpec.from_env(config)

    def act(state: object) -> object:
        return actor(spec.build(state))

    numpy_figures = evaluate_rollout(config, act, episodes=64, seed=5)
    summary = jb.rollout_summary(config, act, 64, draws=numpy_draws(config, 64, seed=5))
    from ais_follow.sim.rollout import summarise

    jax_figures = summarise(summary)
    assert set(jax_figures) == set(numpy_figures)
    for key, value in numpy_figures.items():
        assert jax_figures[key] == pytest.approx(value, rel=1e-7), key
    # the batch mixes ended and running episodes, so the alive mask is exercised
    assert 0 < numpy_figures["collisions"] + numpy_figures["groundings"] < 64
    # with JAX keys instead of numpy draws the same program runs other episodes
    other = summarise(jb.rollout_summary(config, act, 64, key=jax.random.key(0)))
    assert other["mean_return"] != pytest.approx(numpy_figures["mean_return"], rel=1e-6)


def test_backend_choice() -> None:
    assert resolve_backend("auto") == "jax"  # installed here
    assert resolve_backend("numpy") == "numpy"
    with pytest.raises(ConfigError, match="backend must be one of"):
        resolve_backend("torch")
    assert VesselFollowingEnv(backend="numpy").backend == "numpy"
