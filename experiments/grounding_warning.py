r"""Could the AR(1) groundings be avoided with warning? Cut the engine W seconds before each.

``aisfollow validate`` counts an AR(1) episode as ``unavoidable`` when the follower grounds or
collides even at zero power from the start. That leaves out what a controller could do with
some warning. This script runs a policy over the AR(1) episodes as it is, finds the episodes
it grounds in and when, then runs the same episodes again with the engine cut to 0 W at once
``W`` seconds before each grounding (the policy drives until then; an instant cut, no rate
bound: the most a follower can do with that much warning). The processes of the world do
not depend on the follower, so each episode's leader, depth, cross-section and stream are
the same as before. Per warning it prints how many of the groundings are still groundings::

    python experiments/grounding_warning.py models/mix_closing_rate_m200_s15_b8_guard_coast_half \
        --warnings 10,30,60,120 --seed 2100000 --episodes 20000 --out reports/grounding_warning

Each run is a full batch of ``--episodes`` (the draws depend on the batch), about two to three
minutes for 20 000. Pick a screening seed, not one to report. Writes ``warning.csv``.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from ais_follow.atomic import atomic_path
from ais_follow.reward.function import RewardConfig
from ais_follow.sim.observation import FollowerState
from ais_follow.validation.controllers import (
    Controller,
    GuardTrace,
    guard_trace,
    reset_controller,
)
from ais_follow.validation.job import run_ar1
from ais_follow.validation.scenarios import validation_world
from ais_follow.validation.selection import policy_controller


@dataclass
class CutAt:
    """``inner`` until each episode's step ``cut_step``, then 0 W (``inf``: never cut).

    Parameters
    ----------
    inner
        The controller that drives until the cut.
    cut_step
        Per episode, the step (0-based, one call a step) from which the engine is at 0 W.
    """

    inner: Controller
    cut_step: np.ndarray
    name: str = "cut"
    _calls: int = field(default=0, init=False)

    def reset(self) -> None:
        """Start a run afresh (and the inner controller with it)."""
        self._calls = 0
        reset_controller(self.inner)

    @property
    def last_guard_trace(self) -> GuardTrace | None:
        """The inner controller's trace of its last call (what it asked for before any cut)."""
        return guard_trace(self.inner)

    def __call__(self, state: FollowerState) -> np.ndarray:
        """The inner controller's power, 0 W in the episodes already cut."""
        power = np.asarray(self.inner(state), float)
        cut = self._calls >= self.cut_step
        self._calls += 1
        return np.where(cut, 0.0, power)


def grounding_steps(steps: pd.DataFrame, episodes: int, dt_s: float) -> np.ndarray:
    """Per episode the 0-based step whose end grounds the follower (``inf``: none)."""
    grounded = steps[steps["grounded"].astype(bool)]
    first = grounded.groupby("episode")["time_s"].min()
    out = np.full(episodes, np.inf)
    out[first.index.to_numpy()] = np.round(first.to_numpy() / dt_s) - 1
    return out


def main(argv: list[str]) -> None:
    """Run the policy, then the cuts, and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("policy", type=Path)
    parser.add_argument("--warnings", default="10,30,60,120", help="comma-separated, s")
    parser.add_argument("--seed", type=int, required=True, help="a screening seed")
    parser.add_argument("--episodes", type=int, default=20000)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    warnings_s = [float(w) for w in args.warnings.split(",") if w]
    config = validation_world(RewardConfig())
    steps = run_ar1(config, policy_controller(args.policy), args.episodes, args.seed)
    ground = grounding_steps(steps, args.episodes, config.dt_s)
    grounded = np.flatnonzero(np.isfinite(ground))
    rows = [{"warning_s": np.nan, "groundings": len(grounded), "episodes": "as is"}]
    for warning in warnings_s:
        cut = np.maximum(ground - warning / config.dt_s, 0.0)
        run = run_ar1(config, CutAt(policy_controller(args.policy), cut), args.episodes, args.seed)
        still = np.flatnonzero(np.isfinite(grounding_steps(run, args.episodes, config.dt_s)))
        left = sorted(set(still.tolist()) & set(grounded.tolist()))
        rows.append({"warning_s": warning, "groundings": len(left), "episodes": left})
        print(f"cut {warning:g} s before: {len(left)} of {len(grounded)} still ground {left}")
    table = pd.DataFrame(rows)
    args.out.mkdir(parents=True, exist_ok=True)
    with atomic_path(args.out / "warning.csv") as tmp:
        table.to_csv(tmp, index=False)
    print(table.to_string(index=False))


if __name__ == "__main__":
    main(sys.argv[1:])
