"""Shared fixtures: paths to the shared real AIS data and small file writers."""

from __future__ import annotations

import functools
from pathlib import Path

import pytest
from pyais.encode import encode_dict

SHARED_REAL_AIS = Path(__file__).resolve().parents[2] / "shared" / "data" / "real_ais"
SAMPLE_AIS = Path(__file__).resolve().parents[1] / "sample_data" / "ais"


@pytest.fixture
def real_ais() -> Path:
    """Folder of real AIS sentences from ../shared (skips where absent; CI always has it)."""
    if not SHARED_REAL_AIS.is_dir():
        pytest.skip(f"shared real AIS data not found at {SHARED_REAL_AIS}")
    return SHARED_REAL_AIS


def tag(sentence: str, unix_s: float) -> str:
    """Prefix a sentence with a tag block carrying receiver time ``c``."""
    body = f"s:test,c:{int(unix_s)}"
    checksum = functools.reduce(lambda a, b: a ^ b, body.encode(), 0)
    return f"\\{body}*{checksum:02X}\\{sentence}"


def position_sentences(
    mmsi: int, lat: float, lon: float, sog_kn: float = 8.0, **extra
) -> list[str]:
    """Encode a type 1 position report with pyais."""
    data = {"type": 1, "mmsi": mmsi, "lat": lat, "lon": lon, "speed": sog_kn, "course": 90.0}
    data.update(extra)
    return encode_dict(data, talker_id="AI", sentence_type="VDM")
