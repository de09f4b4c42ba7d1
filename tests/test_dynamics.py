"""Vessel dynamics: each term against hand-computed values, sanity ranges, properties."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ais_follow.sim import dynamics as dyn

VESSEL = dyn.VesselParams()


def river(keel_m: float, area_m2: float, stream_ms: float = 0.0) -> dyn.RiverGeometry:
    return dyn.RiverGeometry(np.array([keel_m]), np.array([area_m2]), np.array([stream_ms]))


DEEP, MEAN, SHALLOW = river(50.0, 20_000.0), river(5.3, 1664.0), river(2.0, 1000.0)


def test_vessel_defaults_are_the_study_vessel() -> None:
    assert (VESSEL.mass_kg, VESSEL.length_m, VESSEL.beam_m, VESSEL.draught_m) == (
        3_174_000.0,
        110.0,
        11.4,
        2.8,
    )
    assert VESSEL.p_max_w == 1e6
    assert VESSEL.block_coefficient == pytest.approx(0.904, abs=1e-3)


def test_thrust_actuator_disk_by_hand() -> None:
    # bollard pull at 1 MW: u^3 = eta_q eta_tr P / (2 rho A_p), T_eff = (1 - t) 2 rho A_p u^2
    area = math.pi * 1.7**2 / 4
    u = (0.6 * 0.94 * 1e6 / (2 * 1000 * area)) ** (1 / 3)
    bollard = 0.8 * 2 * 1000 * area * u * u
    assert dyn.thrust(VESSEL, np.array([1e6]), np.array([0.0]))[0] == pytest.approx(
        bollard, rel=1e-9
    )
    assert bollard == pytest.approx(90_000, rel=0.02)  # the reference's check value
    assert dyn.thrust(VESSEL, np.array([0.0]), np.array([3.0]))[0] == 0.0
    # the slipstream speed solves the actuator-disk cubic at speed too
    v_a = 4.8 * 0.6
    k = 0.6 * 0.94 * 1e6 / (2 * 1000 * area)
    t_eff = dyn.thrust(VESSEL, np.array([1e6]), np.array([4.8]))[0]
    u_at = np.roots([1.0, -v_a, 0.0, -k]).real.max()
    assert t_eff == pytest.approx(0.8 * 2 * 1000 * area * u_at * (u_at - v_a), rel=1e-9)
    speeds = np.linspace(0, 7, 50)
    assert np.all(np.diff(dyn.thrust(VESSEL, np.full(50, 1e6), speeds)) < 0)


def test_return_current_satisfies_schijf() -> None:
    depth = dyn.water_depth(VESSEL, np.array([2.0]))
    area = np.array([1000.0])
    v_r = np.array([3.5])
    u_b = dyn.return_current(VESSEL, v_r, area, depth)
    width = area / depth
    dh = ((v_r + u_b) ** 2 - v_r**2) / (2 * 9.81)
    continuity = (v_r + u_b) * (area - VESSEL.midship_area_m2 - width * dh) - v_r * area
    assert abs(continuity[0]) < 1e-6
    assert u_b[0] > v_r[0] * VESSEL.midship_area_m2 / (
        area[0] - VESSEL.midship_area_m2
    )  # > 1D estimate
    assert dyn.return_current(VESSEL, -v_r, area, depth)[0] == pytest.approx(-u_b[0])


def test_limit_speed_by_hand() -> None:
    h = 2.8 + 2.0
    blockage = 0.998 * 11.4 * 2.8 / 1000.0
    by_hand = math.sqrt(9.81 * h) * (2 * math.sin(math.asin(1 - blockage) / 3)) ** 1.5
    got = dyn.limit_speed(VESSEL, np.array([1000.0]), np.array([h]))[0]
    assert got == pytest.approx(by_hand, rel=1e-12)
    assert got == pytest.approx(5.4, abs=0.05)  # the reference's check value
    # no blockage: the shallow-water wave speed sqrt(g h)
    assert dyn.limit_speed(VESSEL, np.array([1e9]), np.array([h]))[0] == pytest.approx(
        math.sqrt(9.81 * h), rel=1e-3
    )


def test_friction_coefficient_by_hand() -> None:
    v, keel = 4.0, 5.3
    lg = math.log10(v * 110 / 1e-6)
    c_f0 = 0.075 / (lg - 2) ** 2
    c_fsh = 0.08169 / (lg - 1.717) ** 2 * (1 + 0.003998 / (lg - 4.393) * (keel / 110) ** -1.083)
    c_fk = 0.0066577 / (lg - 4.3762) ** (0.042612 * lg + 0.56725)
    h_over_t = (2.8 + keel) / 2.8  # 2.89 < 3.5: no blending
    vb = 0.4277 * math.exp(h_over_t**-0.07625)
    by_hand = c_f0 + (c_fsh - c_fk) * (110 * 11.4 / 1610) * vb**2
    got = dyn.friction_coefficient(VESSEL, np.array([v]), np.array([keel]), np.array([2.8 + keel]))[
        0
    ]
    assert got == pytest.approx(by_hand, rel=1e-12)
    assert c_f0 == pytest.approx(1.69e-3, rel=0.01)  # ITTC-1957 at Re 4.4e8
    resistance = dyn.viscous_resistance(
        VESSEL, np.array([v]), np.array([keel]), np.array([2.8 + keel])
    )[0]
    assert resistance == pytest.approx(
        0.5 * 1000 * v * v * (1610 * got * 1.2 + 80.5 * 2.5 * got + 1610 * 5.9e-4)
    )


def test_holtrop_mennen_wave_resistance_by_hand() -> None:
    # deep water (h/T >= 2.75 and F_h <= 0.4: Karpov alpha = 1), v = 4.8 m/s
    length, beam, draught, c_b, c_m = 110.0, 11.4, 2.8, 0.85, 0.998
    c_p = c_b / c_m
    volume = c_b * length * beam * draught
    l_r = length * (1 - c_p)
    i_e = 1 + 89 * math.exp(
        -((length / beam) ** 0.80856)
        * 0.1**0.30484
        * (1 - c_p) ** 0.6367
        * (l_r / beam) ** 0.34574
        * (100 * volume / length**3) ** 0.16302
    )
    c7 = 0.229577 * (beam / length) ** 0.33333
    c1 = 2223105 * c7**3.78613 * (draught / beam) ** 1.07961 * (90 - i_e) ** -1.37565
    m1 = (
        0.0140407 * length / draught
        - 1.75254 * volume ** (1 / 3) / length
        - 4.79323 * beam / length
        - (1.73014 - 0.7067 * c_p)
    )
    fn = 4.8 / math.sqrt(9.81 * length)
    m4 = 0.4 * -1.69385 * math.exp(-0.034 * fn**-3.29)
    lam = 1.446 * c_p - 0.03 * length / beam
    by_hand = c1 * volume * 1000 * 9.81 * math.exp(m1 * fn**-0.9 + m4 * math.cos(lam * fn**-2))
    assert 35 < i_e < 45  # a blunt inland bow
    got = dyn.wave_resistance(VESSEL, np.array([4.8]), np.array([100.0]))[0]
    assert got == pytest.approx(by_hand, rel=1e-9)
    assert 5_000 < got < 15_000


def test_karpov_table_matches_the_polynomials() -> None:
    rng = np.random.default_rng(0)
    froude, ratio = rng.uniform(0, 0.9, 20_000), rng.uniform(1, 12, 20_000)
    diff = np.abs(dyn.karpov_alpha(froude, ratio) - dyn.karpov_alpha_exact(froude, ratio))
    assert diff.max() < 0.006
    assert np.all(dyn.karpov_alpha(np.array([0.1, 0.3]), np.array([6.0, 6.0])) == 1.0)
    assert dyn.karpov_alpha(np.array([0.7]), np.array([2.0]))[0] < 0.9  # shallow: faster waves


def test_surface_slope_and_squat_by_hand() -> None:
    depth, area = 8.1, 1664.0
    width = area / depth
    r_h = area / (width + 2 * depth)
    slope = 1.5 * 1.5 / (35**2 * r_h ** (4 / 3))
    force = dyn.surface_slope_force(VESSEL, np.array([1.5]), np.array([area]), np.array([depth]))[0]
    assert force == pytest.approx(-3_174_000 * 9.81 * slope, rel=1e-12)
    assert 2_000 < -force < 6_000  # "a few kN at 1.5 m/s"
    squat = dyn.squat(VESSEL, np.array([4.0]), np.array([area]), np.array([depth]))[0]
    by_hand = (
        VESSEL.block_coefficient
        * (VESSEL.midship_area_m2 / area) ** 0.81
        * (1.94 * 4.0) ** 2.08
        / 20
    )
    assert squat == pytest.approx(by_hand, rel=1e-12)


def test_the_squat_speed_is_the_speed_through_the_water_of_a_squat() -> None:
    rng = np.random.default_rng(4)
    speed = rng.uniform(0.2, 7.0, 200)
    area = rng.uniform(250.0, 4000.0, 200)  # below 2 beams x depth too: the guarded width
    depth = dyn.water_depth(VESSEL, rng.uniform(0.0, 6.0, 200))
    squat = dyn.squat(VESSEL, speed, area, depth)
    np.testing.assert_allclose(dyn.squat_speed_ms(VESSEL, squat, area, depth), speed, rtol=1e-12)
    # more squat allowed, more speed; none allowed, none
    assert (dyn.squat_speed_ms(VESSEL, 1.1 * squat, area, depth) > speed).all()
    assert (dyn.squat_speed_ms(VESSEL, np.zeros(200), area, depth) == 0.0).all()


@pytest.mark.parametrize(
    ("name", "geometry", "expected"),
    [
        ("deep", DEEP, (3.3, 4.2, 5.1)),
        ("training mean", MEAN, (3.2, 4.1, 4.8)),
        ("shallow and narrow", SHALLOW, (3.1, 3.7, 4.1)),
    ],
)
def test_steady_speeds_in_the_reference_ranges(
    name: str, geometry: dyn.RiverGeometry, expected: tuple
) -> None:
    # tolerance 0.2 m/s: the reference's figures come from one evaluation of the same relations
    # with other choices for the details (hull form coefficients, envelope, iterations)
    for power, target in zip((0.25e6, 0.5e6, 1e6), expected, strict=True):
        assert dyn.steady_speed(VESSEL, power, geometry)[0] == pytest.approx(target, abs=0.2), (
            name,
            power,
        )


def _integrate(power: float, speed: float, geometry: dyn.RiverGeometry, seconds: int) -> np.ndarray:
    v, x = np.array([speed]), np.array([0.0])
    speeds = []
    for _ in range(seconds):
        v, x, _ = dyn.step(VESSEL, np.array([power]), v, x, geometry, 1.0)
        speeds.append(v[0])
    return np.array(speeds)


def test_coasting_and_acceleration() -> None:
    still = river(50.0, 20_000.0)
    assert dyn.acceleration(VESSEL, 0.0, np.array([5.0]), still)[0] == pytest.approx(
        -0.02, abs=0.005
    )
    coast = _integrate(0.0, 5.0, still, 120)
    assert 40 <= np.argmax(coast <= 4.0) + 1 <= 80  # 5 to 4 m/s in about 60 s
    assert dyn.acceleration(VESSEL, 1e6, np.array([2.0]), MEAN)[0] == pytest.approx(0.02, abs=0.005)


def test_a_given_resistance_enters_the_acceleration_and_its_inverse_as_evaluated() -> None:
    # callers that have the resistance at the speed through the water pass it in; it must
    # be the one term it replaces, in both directions
    rng = np.random.default_rng(4)
    n = 40
    stream = rng.uniform(-1.5, 1.5, n)
    geometry = dyn.RiverGeometry(rng.uniform(0.5, 5.0, n), rng.uniform(600.0, 3000.0, n), stream)
    speed = stream + rng.uniform(0.5, 5.0, n)
    power = rng.uniform(0.0, 1e6, n)
    total = dyn.resistance(VESSEL, speed - stream, geometry)["total"]
    plain = dyn.acceleration(VESSEL, power, speed, geometry)
    np.testing.assert_array_equal(
        dyn.acceleration(VESSEL, power, speed, geometry, resistance_n=total), plain
    )
    extra_n = 5000.0
    np.testing.assert_allclose(
        dyn.acceleration(VESSEL, power, speed, geometry, resistance_n=total + extra_n),
        plain - extra_n / VESSEL.effective_mass_kg,
        rtol=0,
        atol=1e-12,
    )
    wanted = np.full(n, -0.004)
    held = dyn.power_for_acceleration(VESSEL, wanted, speed, geometry)
    np.testing.assert_array_equal(
        dyn.power_for_acceleration(VESSEL, wanted, speed, geometry, resistance_n=total), held
    )
    more = 0.003  # m/s^2: a resistance larger by m_eff * more asks for that acceleration more
    np.testing.assert_allclose(
        dyn.power_for_acceleration(
            VESSEL, wanted, speed, geometry, resistance_n=total + VESSEL.effective_mass_kg * more
        ),
        dyn.power_for_acceleration(VESSEL, wanted + more, speed, geometry),
        rtol=1e-12,
        atol=1e-6,
    )
    assert (held > 0).sum() > 10  # not all clipped
    assert (held < VESSEL.p_max_w).sum() > 10


def test_limit_speed_barrier_and_grounding_stay_finite() -> None:
    v_lim = dyn.limit_speed(
        VESSEL, SHALLOW.area_m2, dyn.water_depth(VESSEL, SHALLOW.depth_below_keel_m)
    )[0]
    speeds = np.array([0.9, 0.97, 1.0, 1.2, 2.0]) * v_lim
    terms = dyn.resistance(
        VESSEL,
        speeds,
        dyn.RiverGeometry(
            *(
                np.full(5, a[0])
                for a in (SHALLOW.depth_below_keel_m, SHALLOW.area_m2, SHALLOW.stream_ms)
            )
        ),
    )
    assert np.all(np.isfinite(terms["total"]))
    assert terms["barrier"][0] == 0.0
    assert terms["barrier"][-1] > 0
    fast = _integrate(1e6, 1.2 * v_lim, SHALLOW, 60)
    assert np.all(np.isfinite(fast))
    assert fast[-1] < v_lim  # pushed back below the limit
    zero_keel = river(0.0, 600.0)
    assert np.isfinite(dyn.acceleration(VESSEL, 1e6, np.array([3.0]), zero_keel)[0])


training_state = st.tuples(
    st.floats(0.0, 1.0),  # action
    st.floats(-2.0, 8.0),  # ground speed, m/s
    st.floats(0.0, 12.0),  # depth below keel, m
    st.floats(300.0, 3000.0),  # cross-section, m^2
    st.floats(-4.0, 4.0),  # stream, m/s
)


@settings(max_examples=300, deadline=None)
@given(training_state)
def test_state_stays_finite_over_the_training_ranges(state: tuple) -> None:
    action, speed, keel, area, stream = state
    geometry = river(keel, area, stream)
    v, x = np.array([speed]), np.array([0.0])
    for _ in range(20):
        v, x, accel = dyn.step(VESSEL, np.array([action * 1e6]), v, x, geometry, 1.0)
        assert np.all(np.isfinite(np.r_[v, x, accel]))


@settings(max_examples=300, deadline=None)
@given(st.floats(0.0, 12.0), st.floats(300.0, 3000.0), st.floats(0.0, 7.0), st.floats(0.01, 2.0))
def test_resistance_grows_with_speed(keel: float, area: float, speed: float, more: float) -> None:
    geometry = dyn.RiverGeometry(np.full(2, keel), np.full(2, area), np.zeros(2))
    total = dyn.resistance(VESSEL, np.array([speed, speed + more]), geometry)["total"]
    assert total[1] >= total[0]
