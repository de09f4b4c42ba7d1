"""The coast guard's cap under numpy: stacked and shared evaluations against separate ones.

Usage::

    .venv/bin/python benchmarks/guard.py [--batches 1,5,50,20000] [--seconds 2]

Two tables, each with its baseline run in the same process on the same states
(``tests/test_coast_guard.py`` checks that each pair gives the same values):

1. The fixed point: :func:`ais_follow.sim.simulator.coast_guard_cap_w` with
   ``fixed_point_cap`` takes the plain cap at the present power and one ``FIXED_POINT_STEP``
   above it. Under numpy it stacks the two states and evaluates once. The baseline is the
   same formula from two calls of the plain cap. Measured without the hold.
2. The shared resistance: the cap with its hold, as the shipped policy has it, evaluates the
   resistance at the follower's and the leader's speeds once and shares it between the
   fixed point's two states and the hold (:func:`ais_follow.sim.simulator.guard_resistance`).
   The baseline is the same cap with each of those three parts evaluating its own.

Prints, per batch size, the calls/s of each and their ratio. Small batches (one follower in
the sine or Rhine case, five in the platoon, 50 variants) are bound by the calls' Python
overhead; large AR(1) batches by the arithmetic.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np

from ais_follow.rl.policy import load_policy
from ais_follow.sim.observation import FollowerState
from ais_follow.sim.simulator import (
    FIXED_POINT_STEP,
    CoastGuard,
    coast_guard_cap_w,
    coast_guard_hold_w,
)

REPOSITORY = Path(__file__).resolve().parents[1]
KEPT_POLICY = REPOSITORY / "models" / "mix_closing_rate_m200_s15_b8_guard_coast_half"
"""The kept policy, whose guard (without its hold) is measured."""


def random_states(n: int, seed: int = 0) -> FollowerState:
    """``n`` follower states, many within the guard's band (SI units)."""
    rng = np.random.default_rng(seed)
    stream = rng.uniform(-1.0, 1.0, n)
    leader = stream + rng.uniform(2.0, 4.5, n)
    return FollowerState(
        speed_ms=leader + rng.uniform(-0.5, 1.0, n),
        power_w=rng.uniform(0.0, 1e6, n),
        gap_m=rng.uniform(150.0, 900.0, n),
        leader_speed_ms=leader,
        depth_below_keel_m=rng.uniform(1.0, 5.0, n),
        cross_section_m2=rng.uniform(800.0, 2500.0, n),
        stream_ms=stream,
        leader_accel_ms2=rng.normal(0.0, 0.05, n),
        leader_accel_filtered_ms2=rng.normal(0.0, 0.01, n),
    )


def two_calls_w(guard: CoastGuard, state: FollowerState) -> np.ndarray:
    """The fixed-point cap from two calls of the plain cap, W (the baseline)."""
    plain = replace(guard, fixed_point_cap=False)
    p_max = guard.vessel.p_max_w
    present = np.clip(state.power_w / p_max, 0.0, 1.0)
    share = coast_guard_cap_w(plain, state) / p_max
    above = replace(state, power_w=(present + FIXED_POINT_STEP) * p_max)
    slope = np.maximum((share - coast_guard_cap_w(plain, above) / p_max) / FIXED_POINT_STEP, 0.0)
    return np.minimum(share, np.clip(present + (share - present) / (1.0 + slope), 0.0, 1.0)) * p_max


def parts_apart_w(guard: CoastGuard, state: FollowerState) -> np.ndarray:
    """The fixed-point cap raised to the hold, each part evaluating its own resistance, W.

    The baseline of the shared resistance: the plain cap at the present power and one step
    above it (:func:`two_calls_w`, a call each) and the hold each evaluate the resistance at
    the follower's (and the cap the leader's) speed through the water themselves.
    """
    unheld = replace(guard, hold_speed_ms=None, hold_time_s=None)
    return np.maximum(two_calls_w(unheld, state), coast_guard_hold_w(guard, state))


def calls_per_second(call: Callable[[], object], seconds: float) -> float:
    """How often ``call`` runs per second, over at least ``seconds`` s (after one warm-up)."""
    call()
    count, started = 0, time.perf_counter()
    while (elapsed := time.perf_counter() - started) < seconds:
        call()
        count += 1
    return count / elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--batches", default="1,5,50,20000", help="batch sizes, comma-separated")
    parser.add_argument("--seconds", type=float, default=2.0, help="time per measurement, s")
    args = parser.parse_args()
    kept = load_policy(KEPT_POLICY).coast_guard
    if kept is None or not kept.fixed_point_cap:
        raise SystemExit(f"{KEPT_POLICY} has no fixed-point coast guard")
    if kept.hold_speed_ms is None:
        raise SystemExit(f"{KEPT_POLICY}'s coast guard has no hold")
    batches = [int(b) for b in args.batches.split(",")]
    # without its hold: the hold's floor comes after the fixed point and costs both the same
    unheld = replace(kept, hold_speed_ms=None, hold_time_s=None)
    table(
        "The fixed point, without the hold",
        ("two calls", "stacked"),
        (lambda s: two_calls_w(unheld, s), lambda s: coast_guard_cap_w(unheld, s)),
        batches,
        args.seconds,
    )
    table(
        "The shared resistance, the shipped policy's guard with its hold",
        ("parts apart", "shared"),
        (lambda s: parts_apart_w(kept, s), lambda s: coast_guard_cap_w(kept, s)),
        batches,
        args.seconds,
    )


def table(
    title: str,
    names: tuple[str, str],
    calls: tuple[Callable[[FollowerState], np.ndarray], Callable[[FollowerState], np.ndarray]],
    batches: list[int],
    seconds: float,
) -> None:
    """Print one table: per batch size, the calls/s of the baseline and the library's call."""
    print(f"\n{title}\n\nbatch | {names[0]} (calls/s) | {names[1]} (calls/s) | ratio")
    baseline_call, library_call = calls
    for n in batches:
        state = random_states(n)
        np.testing.assert_allclose(library_call(state), baseline_call(state), rtol=1e-9, atol=1e-6)
        baseline = calls_per_second(lambda s=state: baseline_call(s), seconds)
        library = calls_per_second(lambda s=state: library_call(s), seconds)
        print(f"{n} | {baseline:,.0f} | {library:,.0f} | {library / baseline:.2f}")


if __name__ == "__main__":
    main()
