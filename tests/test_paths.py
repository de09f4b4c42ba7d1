"""Outputs that would overwrite an input or each other are refused before any work."""

from __future__ import annotations

from pathlib import Path

import pytest

from ais_follow.errors import InputError
from ais_follow.events.job import run_extract
from ais_follow.ingest.job import ingest
from ais_follow.paths import check_outputs
from ais_follow.reward.job import fit_reward

ROOT = Path(__file__).resolve().parents[1]
NMEA = ROOT / "sample_data" / "ais" / "demo_nmea.txt"


def test_ingest_out_on_its_input_is_refused_and_the_input_kept(tmp_path: Path) -> None:
    raw = tmp_path / "x.nmea"
    raw.write_bytes(NMEA.read_bytes())
    with pytest.raises(InputError, match="--out would overwrite the input"):
        ingest([raw], raw)
    assert raw.read_bytes() == NMEA.read_bytes()
    link = tmp_path / "link.parquet"
    link.symlink_to(raw)
    with pytest.raises(InputError, match="would overwrite the input"):
        ingest([raw], link)  # through a symlink too
    with pytest.raises(InputError, match="--report and --out name the same file"):
        ingest([raw], tmp_path / "t.parquet", report_path=tmp_path / "t.parquet")
    assert not (tmp_path / "t.parquet").exists()


def test_extract_and_fit_reward_refuse_overlapping_outputs(tmp_path: Path) -> None:
    tracks = tmp_path / "tracks.parquet"
    ingest([NMEA], tracks)
    before = tracks.read_bytes()
    with pytest.raises(InputError, match="--out would overwrite the input"):
        run_extract([tracks], tracks)
    with pytest.raises(InputError, match="--summary and --out name the same file"):
        run_extract([tracks], tmp_path / "e.parquet", summary_path=tmp_path / "e.parquet")
    assert tracks.read_bytes() == before
    events = ROOT / "sample_data" / "synthetic" / "events.parquet"
    with pytest.raises(InputError, match="--out would overwrite the input"):
        fit_reward([events], events)
    with pytest.raises(InputError, match="--plot and --out name the same file"):
        fit_reward([events], tmp_path / "r.toml", plot=tmp_path / "r.toml")


def test_a_folder_replaced_whole_may_not_hold_an_input(tmp_path: Path) -> None:
    inside = tmp_path / "out" / "a.csv"
    with pytest.raises(InputError, match="folder replaced whole"):
        check_outputs([inside], {"--out": tmp_path / "out"}, folders=["--out"])
    check_outputs([inside], {"--out": tmp_path / "out2"}, folders=["--out"])  # elsewhere: fine
