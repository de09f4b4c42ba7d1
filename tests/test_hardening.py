"""Hostile or careless input ends in a clear error (exit 2), never a traceback.

The reader cases (truncated compressed files, huge fields, times beyond 2262, float time
columns, binary ids, blank lines before NMEA) are in ``test_real_world_files.py``; output
paths in ``test_paths.py``; the env's refusals in ``test_env.py``.
"""

from __future__ import annotations

import errno
import os
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from aisfollow_cli import main as cli

from ais_follow.errors import AisFollowWarning, ConfigError, InputError
from ais_follow.ingest.job import ingest
from ais_follow.reward.config import load_time_gap_law
from ais_follow.reward.fit import FitError
from ais_follow.reward.function import RewardConfig
from ais_follow.reward.job import fit_reward
from ais_follow.synth.config import TrafficConfig

ROOT = Path(__file__).resolve().parents[1]
NMEA = ROOT / "sample_data" / "ais" / "demo_nmea.txt"
EVENTS = ROOT / "sample_data" / "synthetic" / "events.parquet"


def test_unexpected_errors_are_one_line_and_debug_shows_the_traceback(
    monkeypatch, capsys, tmp_path: Path
) -> None:
    def broken(*args, **kwargs):
        raise RuntimeError("boom [/x] [link=http://e.com]click[/link]")

    monkeypatch.setattr("ais_follow.ingest.job.ingest", broken)
    monkeypatch.setitem(cli._DEBUG, "on", False)
    with pytest.raises(SystemExit) as exit_:
        cli.run(["ingest", str(NMEA), "--out", str(tmp_path / "t.parquet"), "--quiet"])
    assert exit_.value.code == 1
    err = capsys.readouterr().err
    assert "unexpected RuntimeError: boom [/x] [link=http://e.com]click[/link]" in err
    assert "--debug" in err
    assert "Traceback" not in err
    with pytest.raises(RuntimeError, match="boom"):
        cli.run(["--debug", "ingest", str(NMEA), "--out", str(tmp_path / "t.parquet")])
    monkeypatch.setitem(cli._DEBUG, "on", False)


def test_data_text_is_never_read_as_markup(tmp_path: Path, capsys) -> None:
    bad = tmp_path / "h.csv"
    bad.write_text("a,[/x]\n1,2\n")
    with pytest.raises(SystemExit) as exit_:
        cli.run(["ingest", str(bad), "--out", str(tmp_path / "t.parquet")])
    assert exit_.value.code == 2
    assert "['a', '[/x]']" in capsys.readouterr().err
    named = tmp_path / "[bold]x[link=http:].csv"
    named.write_text("vessel_id,time,lat,lon\n1,2024-05-01T00:00:00Z,50.0,7.0\n")
    with pytest.raises(SystemExit) as exit_:
        cli.run(["ingest", str(named), "--out", str(tmp_path / "[red]o.parquet")])
    assert exit_.value.code == 0
    assert "[red]o.parquet" in capsys.readouterr().err


def test_a_message_naming_a_long_path_is_never_broken_across_lines(tmp_path: Path, capsys) -> None:
    # a path wider than the console (80 columns where standard error is not a terminal)
    # is printed whole, so that it can be copied; the same for an error naming it
    deep = tmp_path / ("long_folder_name_" * 6) / "tracks.parquet"
    deep.parent.mkdir()
    with pytest.raises(SystemExit) as exit_:
        cli.run(["ingest", str(NMEA), "--out", str(deep)])
    assert exit_.value.code == 0
    assert f"written to {deep}\n" in capsys.readouterr().err
    missing = deep.parent / "missing.csv"
    with pytest.raises(SystemExit) as exit_:
        cli.run(["ingest", str(missing), "--out", str(deep)])
    assert exit_.value.code == 2
    assert str(missing) in capsys.readouterr().err


def test_an_output_that_is_a_folder_or_cannot_be_written(tmp_path: Path, monkeypatch) -> None:
    folder = tmp_path / "out"
    folder.mkdir()
    with pytest.raises(InputError, match="is a folder; give the path of a file"):
        ingest([NMEA], folder)
    with pytest.raises(InputError, match="is a folder"):
        fit_reward([EVENTS], folder)

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "replace", full)
    with pytest.raises(InputError, match=r"t\.parquet: cannot write: No space left on device"):
        ingest([NMEA], tmp_path / "t.parquet")
    assert not list(tmp_path.glob(".t.parquet.*"))  # the temporary file is gone


def test_binary_toml_and_impossible_reward_laws(tmp_path: Path) -> None:
    binary = tmp_path / "bin.toml"
    binary.write_bytes(b"\x00\xff\xfe[env]\x89PNG")
    with pytest.raises(ConfigError, match="not a UTF-8 text file"):
        load_time_gap_law(binary)
    for text, message in (
        ("[time_gap]\nmu = 800.0\nsigma = 1.0\n", "mu must be in"),
        ("[time_gap]\nmu = 5.0\nsigma = 1e308\n", "sigma must be in"),
        ('[time_gap]\nmu = "5.41"\nsigma = 1.0\n', "mu"),
        ("[time_gap]\nmu = 5.41\nsigma = true\n", "sigma"),
    ):
        path = tmp_path / "reward.toml"
        path.write_text(text)
        with pytest.raises(ConfigError, match=message):
            load_time_gap_law(path)
    with pytest.raises(ConfigError, match="mu must be in"):
        RewardConfig(mu=710.0)


def test_fit_reward_on_text_or_constant_time_gaps(tmp_path: Path) -> None:
    events = pd.read_parquet(EVENTS).drop(columns="geometry")
    text = events.assign(time_gap_s="abc")
    text.to_parquet(tmp_path / "text.parquet")
    with pytest.raises(InputError, match="time_gap_s must be numbers"):
        fit_reward([tmp_path / "text.parquet"], tmp_path / "r.toml")
    events.assign(time_gap_s=100.0).to_parquet(tmp_path / "const.parquet")
    with pytest.raises(FitError, match="time gaps are equal"):
        fit_reward([tmp_path / "const.parquet"], tmp_path / "r.toml")
    assert not (tmp_path / "r.toml").exists()


def test_extract_on_empty_tracks_warns_and_writes_no_samples(tmp_path: Path) -> None:
    from ais_follow.events.job import run_extract

    tracks = pd.read_parquet(ROOT / "sample_data" / "synthetic" / "ais.parquet").iloc[:0]
    tracks.to_parquet(tmp_path / "empty.parquet")
    with pytest.warns(AisFollowWarning, match="no position reports"):
        result = run_extract([tmp_path / "empty.parquet"], tmp_path / "e.parquet")
    assert len(result.samples) == 0
    assert result.counts.reports_in == 0
    assert len(pd.read_parquet(tmp_path / "e.parquet")) == 0


@pytest.mark.parametrize("hours", [np.inf, np.nan, 0.0, 745.0])
def test_synth_hours_are_bounded(hours: float) -> None:
    with pytest.raises(ConfigError, match="hours must be in"):
        TrafficConfig(hours=hours)


def _copy_policy(tmp_path: Path) -> Path:
    import shutil

    from ais_follow.resources import SHIPPED_POLICY, bundled

    folder = tmp_path / "policy"
    shutil.copytree(bundled(SHIPPED_POLICY), folder)
    return folder


def test_policy_files_are_validated_whole_before_use(tmp_path: Path) -> None:
    import json

    from safetensors.numpy import load_file, save_file

    from ais_follow.rl.policy import load_policy

    folder = _copy_policy(tmp_path)
    assert len(load_policy(folder).weights) == 3
    description = json.loads((folder / "policy.json").read_text())
    weights = load_file(str(folder / "policy.safetensors"))

    one_layer = {**description, "layers": description["layers"][:1]}
    (folder / "policy.json").write_text(json.dumps(one_layer))
    with pytest.raises(ConfigError, match="lists 1 layer"):
        load_policy(folder)
    (folder / "policy.json").write_text(json.dumps({**description, "layers": "three"}))
    with pytest.raises(ConfigError, match="'layers' must list"):
        load_policy(folder)
    (folder / "policy.json").write_text("[1, 2]")
    with pytest.raises(ConfigError, match="not an aisfollow-policy-v1 file"):
        load_policy(folder)
    (folder / "policy.json").write_text(json.dumps(description))

    for tamper, message in (
        ({"layers.1.bias": np.zeros(5, np.float32)}, "layer 1: weight .* and bias \\[5\\]"),
        ({"layers.0.weight": np.full_like(weights["layers.0.weight"], np.nan)}, "non-finite"),
    ):
        save_file({**weights, **tamper}, str(folder / "policy.safetensors"))
        with pytest.raises(ConfigError, match=message) as error:
            load_policy(folder)
        assert "policy.safetensors" in str(error.value)
    save_file(weights, str(folder / "policy.safetensors"))
    (folder / "policy.json").write_text(
        json.dumps({**description, "action": {"low": 1.0, "high": 0.0}})
    )
    with pytest.raises(ConfigError, match=r"policy\.json: action range"):
        load_policy(folder)


def test_a_policy_whose_training_has_not_ended_is_loaded_with_a_warning(tmp_path: Path) -> None:
    import warnings

    from ais_follow.errors import AisFollowWarning
    from ais_follow.rl.policy import load_policy

    folder = _copy_policy(tmp_path)
    (folder / "summary.json").unlink()  # what a run folder holds before its training ends
    with pytest.warns(AisFollowWarning, match="training has not ended here"):
        load_policy(folder)
    (folder / "summary.json").write_text("{}")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        load_policy(folder)  # ended: no warning
    (folder / "progress.csv").unlink()
    (folder / "summary.json").unlink()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        load_policy(folder)  # a bare policy folder (save_policy's), not a run: no warning


def test_export_onnx_refuses_a_broken_policy(tmp_path: Path, capsys) -> None:
    from safetensors.numpy import load_file, save_file

    folder = _copy_policy(tmp_path)
    weights = load_file(str(folder / "policy.safetensors"))
    weights["layers.2.weight"] = np.full_like(weights["layers.2.weight"], np.inf)
    save_file(weights, str(folder / "policy.safetensors"))
    with pytest.raises(SystemExit) as exit_:
        cli.run(["export-onnx", str(folder), "--out", str(tmp_path / "p.onnx")])
    assert exit_.value.code == 2
    assert "non-finite" in capsys.readouterr().err
    assert not (tmp_path / "p.onnx").exists()


def test_size_parameters_are_bounded_by_the_memory_budget(monkeypatch) -> None:
    from ais_follow.budget import BUDGET_VARIABLE
    from ais_follow.ingest.config import IngestOptions
    from ais_follow.rl.config import AlgorithmConfig, RunConfig
    from ais_follow.scale.config import DaskOptions
    from ais_follow.validation.config import ValidateConfig

    with pytest.raises(ConfigError, match="buffer_size = 100000000000 needs about"):
        AlgorithmConfig(buffer_size=10**11)
    with pytest.raises(ConfigError, match="hidden must have at most"):
        AlgorithmConfig(hidden=(10**8, 32))
    with pytest.raises(ConfigError, match="learning_starts must be >= 0"):
        AlgorithmConfig(learning_starts=-10)
    with pytest.raises(ConfigError, match="eval_episodes = 1000000000"):
        RunConfig(eval_episodes=10**9)
    with pytest.raises(ConfigError, match="episodes = 1000000000"):
        ValidateConfig(episodes=10**9)
    with pytest.raises(ConfigError, match="workers must be in"):
        DaskOptions(workers=10**6)
    with pytest.raises(ConfigError, match="max_bad_fraction"):
        IngestOptions(max_bad_fraction=float("nan"))
    monkeypatch.setenv(BUDGET_VARIABLE, "0.001")  # a small machine: the study's buffer is over
    with pytest.raises(ConfigError, match=r"memory budget of 0\.001 GiB"):
        AlgorithmConfig()
    monkeypatch.setenv(BUDGET_VARIABLE, "lots")
    with pytest.raises(ConfigError, match="not a number of GiB"):
        AlgorithmConfig()


def _axis_file(tmp_path: Path, **properties) -> Path:
    import json

    line = {
        "type": "Feature",
        "properties": properties,
        "geometry": {"type": "LineString", "coordinates": [[7.60, 50.30], [7.61, 50.31]]},
    }
    path = tmp_path / "axis.geojson"
    path.write_text(json.dumps({"type": "FeatureCollection", "features": [line]}))
    return path


@pytest.mark.parametrize(
    ("properties", "message"),
    [
        ({"km_start": "abc"}, "km_start must be a number"),
        ({"km_start": 590.0, "km_increases_downstream": "false"}, "must be true or false"),
        ({"km_start": 590.0, "metric_crs": "EPSG:999999"}, "unknown CRS"),
        ({}, "no 'km_start' property"),
    ],
)
def test_axis_properties_are_checked(tmp_path: Path, properties: dict, message: str) -> None:
    from ais_follow.river.axis import load_axis

    with pytest.raises(InputError, match=message) as error:
        load_axis(_axis_file(tmp_path, **properties))
    assert "axis.geojson" in str(error.value)


def test_axis_booleans_are_read_as_booleans(tmp_path: Path) -> None:
    from ais_follow.river.axis import load_axis

    axis = load_axis(_axis_file(tmp_path, km_start=590.0, km_increases_downstream=False))
    assert axis.downstream_sign == -1.0


def test_axis_with_a_nan_vertex_is_refused(tmp_path: Path) -> None:
    import json
    import warnings

    from ais_follow.river.axis import load_axis

    line = {
        "type": "Feature",
        "properties": {"km_start": 590.0},
        "geometry": {
            "type": "LineString",
            "coordinates": [[7.6, 50.3], [np.nan, 50.3], [7.61, 50.31]],
        },
    }
    path = tmp_path / "nan.geojson"
    path.write_text(json.dumps({"type": "FeatureCollection", "features": [line]}))  # NaN token
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # shapely, reading the NaN
        with pytest.raises(InputError, match="non-finite"):
            load_axis(path)


def test_a_compressed_file_is_sized_by_what_it_unpacks_to(tmp_path: Path, monkeypatch) -> None:
    import gzip

    from ais_follow.ingest import job
    from ais_follow.ingest.readers import tabular

    rows = "".join(
        f"21100000{i % 7},2024-05-01T08:{(i // 60) % 60:02d}:{i % 60:02d}Z,50.1,7.6\n"
        for i in range(20_000)
    )
    data = ("vessel_id,time,lat,lon\n" + rows).encode()
    path = tmp_path / "many.csv.gz"
    path.write_bytes(gzip.compress(data))
    assert path.stat().st_size < len(data) / 10  # a good ratio: the bytes on disk say little
    assert job.estimate_reports(path) == 20_001
    read_whole = []
    original = tabular.pa_csv.read_csv
    monkeypatch.setattr(
        tabular.pa_csv, "read_csv", lambda *a, **k: read_whole.append(1) or original(*a, **k)
    )
    report = ingest([path], tmp_path / "t.parquet", options=job.IngestOptions(bucket_reports=5_000))
    assert read_whole == []  # streamed, never read whole into memory
    assert report.rows_in == 20_000
    assert job.bucket_count([path], job.IngestOptions(bucket_reports=5_000)) == 5


def test_markup_in_headers_and_in_our_own_messages_prints_as_written(
    tmp_path: Path, capsys
) -> None:
    linked = tmp_path / "link.csv"
    linked.write_text("[link=http://example.com]click[/link],b\n1,2\n")
    with pytest.raises(SystemExit):
        cli.run(["ingest", str(linked), "--out", str(tmp_path / "t.parquet")])
    err = capsys.readouterr().err
    assert "[link=http://example.com]click[/link]" in err
    reward = tmp_path / "reward.toml"
    reward.write_text("[reward]\nbeta = 1.0\n")
    with pytest.raises(SystemExit) as exit_:
        cli.run(["train", "--reward", str(reward), "--out", str(tmp_path / "r"), "-q"])
    assert exit_.value.code == 2
    assert "needs a [time_gap] table" in capsys.readouterr().err


def test_a_bad_second_output_leaves_the_first_untouched(tmp_path: Path) -> None:
    from ais_follow.events.job import run_extract

    tracks, report_dir = tmp_path / "tracks.parquet", tmp_path / "report"
    ingest([NMEA], tracks)
    before = tracks.read_bytes()
    report_dir.mkdir()
    with pytest.raises(InputError, match="report: is a folder"):
        ingest([NMEA], tracks, report_path=report_dir)  # tracks would be replaced first
    assert tracks.read_bytes() == before
    run_extract([tracks], tmp_path / "events.parquet")
    events = (tmp_path / "events.parquet").read_bytes()
    with pytest.raises(InputError, match="is a folder"):
        run_extract([tracks], tmp_path / "events.parquet", report_path=report_dir)
    assert (tmp_path / "events.parquet").read_bytes() == events
    fit_reward([EVENTS], tmp_path / "reward.toml")
    toml = (tmp_path / "reward.toml").read_text()
    with pytest.raises(InputError, match="is a folder"):
        fit_reward([EVENTS], tmp_path / "reward.toml", plot=report_dir)
    assert (tmp_path / "reward.toml").read_text() == toml


def test_grid_coarser_than_the_gap_bridged_is_refused() -> None:
    from ais_follow.events.config import ExtractConfig

    with pytest.raises(ConfigError, match=r"grid_s .* must not exceed max_interp_gap_s"):
        ExtractConfig(grid_s=1e9)


def test_fit_reward_counts_non_positive_time_gaps(tmp_path: Path) -> None:
    events = pd.read_parquet(EVENTS).drop(columns="geometry")
    events.loc[events.index[:25], "time_gap_s"] = -3.0
    events.loc[events.index[25:30], "time_gap_s"] = 0.0
    events.to_parquet(tmp_path / "e.parquet")
    content = fit_reward([tmp_path / "e.parquet"], tmp_path / "r.toml")
    assert content["time_gap"]["n_non_positive"] == 30
    assert load_time_gap_law(tmp_path / "r.toml").mu == content["time_gap"]["mu"]


def test_extract_on_tracks_with_a_missing_time_and_an_outlier_year(tmp_path: Path) -> None:
    from ais_follow.events.job import run_extract

    tracks = tmp_path / "tracks.parquet"
    ingest([ROOT / "sample_data" / "synthetic" / "ais.parquet"], tracks)
    frame = pd.read_parquet(tracks).iloc[:20_000].copy()
    reference = run_extract([tracks], tmp_path / "ref.parquet").counts
    frame.loc[frame.index[5], "time"] = pd.NaT
    frame.loc[frame.index[6], "time"] = pd.Timestamp("1970-01-02", tz="UTC")
    frame.to_parquet(tracks)
    result = run_extract([tracks], tmp_path / "e.parquet")
    assert result.counts.reports_dropped["report_without_time"] == 1
    # the grid follows reported time: the 1970 report adds one lone sample, not 54 years
    assert result.counts.grid_samples < reference.grid_samples + 10


@pytest.mark.parametrize(
    ("text", "key"),
    [
        ("[algorithm]\nou_sigma = nan\n", "ou_sigma"),
        ("[algorithm]\nlearning_rate = inf\n", "learning_rate"),
        ("[env]\ndt_s = nan\n", "dt_s"),
        ("[algorithm]\nlearning_starts = -10\n", "learning_starts"),
    ],
)
def test_non_finite_and_negative_training_settings_are_refused(
    tmp_path: Path, text: str, key: str
) -> None:
    from ais_follow.rl.config import load_train_config

    path = tmp_path / "train.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=key):
        load_train_config(path)


def test_validate_with_zero_episodes_is_a_clear_error(tmp_path: Path, capsys) -> None:
    with pytest.raises(SystemExit) as exit_:
        cli.run(["validate", "--out", str(tmp_path / "v"), "--episodes", "0", "-q"])
    assert exit_.value.code == 2
    assert "episodes must be at least 1" in capsys.readouterr().err
