"""A command's outputs are committed as a set: a kill at any rename leaves all old or all new.

Each case kills a real ingest process (``os._exit``, no clean-up runs) just before its k-th
rename, then lets the next run's recovery look at the folder.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pandas as pd
import pytest

from ais_follow.atomic import JOURNAL_PREFIX, TEMP_MARK, recover
from ais_follow.ingest.job import ingest

ROOT = Path(__file__).resolve().parents[1]
OLD = ROOT / "sample_data" / "ais" / "demo_dma.csv"
NEW = ROOT / "sample_data" / "ais" / "demo_nmea.txt"

KILLED_INGEST = """
import os, sys
from pathlib import Path
from ais_follow.ingest.job import ingest
real_replace, calls = os.replace, [0]
def replace(src, dst):
    calls[0] += 1
    if calls[0] == int(sys.argv[1]):
        os._exit(9)  # a kill: nothing after this runs, no finally, no clean-up
    real_replace(src, dst)
os.replace = replace
folder = Path(sys.argv[2])
ingest([sys.argv[3]], folder / "tracks.parquet", report_path=folder / "cleaning.json")
"""


def _run_killed(code: str, kill_at: int, folder: Path, source: Path) -> None:
    """Run ``code`` in a fresh process that is killed before its ``kill_at``-th rename."""
    run = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code), str(kill_at), str(folder), str(source)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 9, run.stderr  # it was killed, not finished or failed


def _state(folder: Path) -> tuple[int, int]:
    tracks = len(pd.read_parquet(folder / "tracks.parquet"))
    report = json.loads((folder / "cleaning.json").read_text())["rows_out"]
    return tracks, report


@pytest.mark.parametrize("kill_at", [1, 2, 3])
def test_a_kill_at_any_rename_leaves_all_old_or_all_new(tmp_path: Path, kill_at: int) -> None:
    ingest([OLD], tmp_path / "tracks.parquet", report_path=tmp_path / "cleaning.json")
    old = _state(tmp_path)
    _run_killed(KILLED_INGEST, kill_at, tmp_path, NEW)
    lines = recover([tmp_path])  # what the next command does first
    tracks, report = _state(tmp_path)
    assert tracks == report  # never new tracks beside an old report, or the reverse
    if kill_at == 1:  # before the journal existed: the old set, temporaries removed
        assert (tracks, report) == old
        assert any("removed" in line for line in lines)
    else:  # the journal was written: rolled forward to the new set
        assert (tracks, report) != old
        assert any("completed the interrupted write" in line for line in lines)
    assert not list(tmp_path.glob(f"{JOURNAL_PREFIX}*"))
    assert not list(tmp_path.glob(f".*{TEMP_MARK}*"))


def test_recovery_runs_before_the_next_command(tmp_path: Path) -> None:
    leftover = tmp_path / f".tracks.parquet{TEMP_MARK}999999999.abc"
    leftover.write_text("partial")
    scratch = tmp_path / f".ingest{TEMP_MARK}999999999.xyz"
    scratch.mkdir()
    with pytest.warns(Warning, match="left by an interrupted run"):
        ingest([OLD], tmp_path / "tracks.parquet")
    assert not leftover.exists()
    assert not scratch.exists()


def test_a_live_runs_files_are_left_alone(tmp_path: Path) -> None:
    import os

    mine = tmp_path / f".tracks.parquet{TEMP_MARK}{os.getppid()}.abc"  # a live process
    mine.write_text("in progress")
    assert recover([tmp_path]) == []
    assert mine.exists()


KILLED_EXTRACT = """
import os, sys
from pathlib import Path
from ais_follow.events.job import run_extract
real_replace, calls = os.replace, [0]
def replace(src, dst):
    calls[0] += 1
    if calls[0] == int(sys.argv[1]):
        os._exit(9)
    real_replace(src, dst)
os.replace = replace
folder = Path(sys.argv[2])
run_extract([sys.argv[3]], folder / "events.parquet", summary_path=folder / "events.csv",
            report_path=folder / "extract.json")
"""


@pytest.mark.parametrize("kill_at", [1, 2, 3, 4])
def test_a_killed_extract_leaves_its_three_outputs_consistent(tmp_path: Path, kill_at: int) -> None:
    """Tracks files as input (no ingest inside): the renames are the journal's and the three
    outputs'."""
    from ais_follow.events.job import run_extract

    tracks = tmp_path / "tracks.parquet"
    ingest([ROOT / "sample_data" / "synthetic" / "ais.parquet"], tracks)
    frame = pd.read_parquet(tracks)
    first = tmp_path / "first.parquet"
    frame[frame["time"] < frame["time"].min() + pd.Timedelta("1h")].to_parquet(first)

    def state(folder: Path) -> tuple[int, int, int]:
        samples = len(pd.read_parquet(folder / "events.parquet"))
        events = len(pd.read_csv(folder / "events.csv"))
        report = json.loads((folder / "extract.json").read_text())
        assert report["following_samples"] == samples  # the report and samples agree
        return samples, events, report["events"]

    def extract(source: Path, folder: Path) -> None:
        folder.mkdir(exist_ok=True)
        run_extract(
            [source],
            folder / "events.parquet",
            summary_path=folder / "events.csv",
            report_path=folder / "extract.json",
        )

    extract(tracks, tmp_path / "new")
    new = state(tmp_path / "new")
    out = tmp_path / "out"
    extract(first, out)
    old = state(out)
    assert old != new
    _run_killed(KILLED_EXTRACT, kill_at, out, tracks)
    recover([out])
    assert state(out) == (old if kill_at == 1 else new)
