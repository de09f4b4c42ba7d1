"""The asked-power experiment's table and full-power copy (experiments/asked_power.py)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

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
