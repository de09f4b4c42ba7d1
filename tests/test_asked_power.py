"""The asked-power experiment's table and full-power copy (experiments/asked_power.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from ais_follow.rl.policy import NumpyActor, load_policy, save_policy
from ais_follow.sim.observation import ObservationSpec
from ais_follow.sim.simulator import EnvConfig
from tests.conftest import experiment


def test_the_table_counts_each_gap_bins_bound_full_and_idle_steps() -> None:
    module = experiment("asked_power")
    frame = pd.DataFrame(
        {
            "gap_m": [100.0, 120.0, 500.0, 500.0, 700.0, 2000.0, 50.0],
            "asked_power_w": [1e6, 0.0, 1e6, 5e5, 1e6, 1e6, np.nan],
            "guard_cap_w": [2e5, 0.0, 1e6, 1e5, 3e5, np.inf, 0.0],
        }
    )
    table = module.asked_table(frame, 1e6).set_index("gap_bin")
    first = table.loc["-inf to 150"]
    assert first["steps"] == 2  # the untraced step is left out
    assert first["guard_bound"] == pytest.approx(0.5)
    assert (first["asked_full"], first["asked_none"]) == (0.5, 0.5)
    middle = table.loc["400 to 600"]
    assert middle["guard_bound"] == pytest.approx(0.5)  # a cap equal to the asked power is no bind
    assert middle["asked_mean"] == pytest.approx(0.75)
    assert table.loc["all", "steps"] == 6
    assert table.loc["all", "guard_bound"] == pytest.approx(3 / 6)
    assert "300 to 400" not in table.index  # empty bins are left out
    assert module.markdown(table.reset_index()).count("\n") == len(table) + 1


def test_the_full_power_copy_keeps_the_guard_and_asks_for_everything(tmp_path: Path) -> None:
    module = experiment("asked_power")
    env = EnvConfig(power_rate_limit_w_s=8000.0, coast_guard=True, coast_guard_hold=True)
    spec = ObservationSpec.from_env(env)
    rng = np.random.default_rng(1)
    actor = NumpyActor(
        weights=(rng.normal(size=(4, spec.size)), rng.normal(size=(1, 4))),
        biases=(np.zeros(4), np.array([-3.0])),
    ).with_environment(env)
    save_policy(tmp_path / "policy", actor, spec, {"training": {"seed": 5}})
    module.full_power_copy(tmp_path / "policy", tmp_path / "full")
    full = load_policy(tmp_path / "full")
    assert full.coast_guard == actor.coast_guard
    assert full.power_rate_limit_w_s == 8000.0
    assert full.meta["training"] == {"seed": 5}
    observations = rng.normal(size=(64, spec.size))
    assert actor(observations).min() < 0.5  # the trained actor asks for less somewhere
    np.testing.assert_allclose(full(observations), 1.0, atol=1e-8)
    save_policy(tmp_path / "plain", NumpyActor(actor.weights, actor.biases), spec, {})
    with pytest.raises(SystemExit, match="no coast guard"):
        module.full_power_copy(tmp_path / "plain", tmp_path / "other")
