"""Extraction end to end from raw NMEA, against a construction made without the library.

A leader and a follower are placed on the bundled (curved) Middle Rhine axis with shapely and
pyproj alone, the follower's centre-to-centre distance swinging slowly, and encoded with pyais
as a receiver log: every AIS sentence timed by a Gatehouse ``$PGHP`` sentence before it,
the follower a Class B vessel (type 18 positions, type 24 static, its dimensions in part B)
or Class A (types 1 and 5), its reports 3 s off the leader's. ``aisfollow ingest`` then
``aisfollow extract`` must find every grid sample and give the bow-to-stern gap of the
construction.
"""

from __future__ import annotations

import functools
import json
import math
from datetime import UTC, datetime, timedelta
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from pyais.encode import encode_dict
from pyproj import Transformer
from shapely.geometry import LineString

from ais_follow.events.config import ExtractConfig
from ais_follow.events.job import run_extract
from ais_follow.ingest.job import ingest
from ais_follow.resources import SAMPLE_AXIS, bundled

KNOT_MS = 1852.0 / 3600.0
START = datetime(2024, 6, 3, 9, 0, 0, tzinfo=UTC)
DURATION_S = 1800
REPORT_S = 10
LEADER = {"mmsi": 211000001, "to_bow": 70, "to_stern": 40, "to_port": 5, "to_starboard": 6}
FOLLOWER = {"mmsi": 211000002, "to_bow": 90, "to_stern": 20, "to_port": 6, "to_starboard": 5}


class Axis:
    """The bundled axis line in its metric CRS, read from the GeoJSON with shapely/pyproj."""

    def __init__(self) -> None:
        collection = json.loads(bundled(SAMPLE_AXIS).read_text())
        line = next(f for f in collection["features"] if f["geometry"]["type"] == "LineString")
        crs = line["properties"]["metric_crs"]
        self.to_metric = Transformer.from_crs("EPSG:4326", crs, always_xy=True)
        self.to_lonlat = Transformer.from_crs(crs, "EPSG:4326", always_xy=True)
        coordinates = line["geometry"]["coordinates"]
        self.line = LineString([self.to_metric.transform(*c) for c in coordinates])

    def place(self, chainage_m: float, offset_m: float) -> tuple[float, float, float]:
        """Longitude, latitude (deg) and downstream bearing (deg) at a chainage and offset (m)."""
        centre = self.line.interpolate(chainage_m)
        ahead = self.line.interpolate(min(chainage_m + 5.0, self.line.length))
        behind = self.line.interpolate(max(chainage_m - 5.0, 0.0))
        dx, dy = ahead.x - behind.x, ahead.y - behind.y
        norm = math.hypot(dx, dy)
        dx, dy = dx / norm, dy / norm
        lon, lat = self.to_lonlat.transform(centre.x - dy * offset_m, centre.y + dx * offset_m)
        return lon, lat, math.degrees(math.atan2(dx, dy)) % 360.0


def gatehouse(time: datetime) -> str:
    """The ``$PGHP`` sentence that times the AIS sentence after it."""
    body = (
        f"PGHP,1,{time.year},{time.month},{time.day},{time.hour},{time.minute},{time.second},"
        f"{time.microsecond // 1000},338,2,,1,09"
    )
    checksum = functools.reduce(lambda a, b: a ^ b, body.encode(), 0)
    return f"${body}*{checksum:02X}"


def encoded(message: dict, channel: str = "A") -> list[str]:
    return encode_dict(message, talker_id="AI", sentence_type="VDM", radio_channel=channel)


def static_messages(class_b_follower: bool) -> list[tuple[dict, str]]:
    leader = {"type": 5, "mmsi": LEADER["mmsi"], "shipname": "LEADER", "ship_type": 70}
    leader.update({k: v for k, v in LEADER.items() if k != "mmsi"})
    messages = [(leader | {"draught": 2.5, "callsign": "LEAD"}, "A")]
    dimensions = {k: v for k, v in FOLLOWER.items() if k != "mmsi"}
    if class_b_follower:
        messages.append(({"type": 24, "mmsi": FOLLOWER["mmsi"], "partno": 0, "shipname": "F"}, "B"))
        part_b = {"type": 24, "mmsi": FOLLOWER["mmsi"], "partno": 1, "ship_type": 79}
        messages.append((part_b | dimensions, "B"))
    else:
        follower = {"type": 5, "mmsi": FOLLOWER["mmsi"], "shipname": "FOLLOWER", "ship_type": 79}
        messages.append((follower | dimensions | {"draught": 2.6}, "A"))
    return messages


def write_log(path: Path, seed: int, upstream: bool, class_b_follower: bool) -> pd.DataFrame:
    """Write the receiver log; return the constructed gap (m) at each follower report."""
    rng = np.random.default_rng(seed)
    axis = Axis()
    sign = -1.0 if upstream else 1.0  # chainage grows downstream
    speed_ms = rng.uniform(2.0, 3.5) if upstream else rng.uniform(2.5, 4.5)
    leader_start_m = rng.uniform(0.4, 0.6) * axis.line.length
    distance_m, swing_m, period_s = rng.uniform(300, 700), rng.uniform(5, 15), rng.uniform(600, 900)
    offset_m = rng.uniform(-30, 30)
    lines: list[str] = []
    truth = []
    for k in range(DURATION_S // REPORT_S + 1):
        for vessel, late_s in ((LEADER, 0.0), (FOLLOWER, 3.0)):
            t_s = k * REPORT_S + late_s
            phase = 2 * math.pi * t_s / period_s
            leader_m = leader_start_m + sign * speed_ms * t_s
            if vessel is LEADER:
                chainage_m, sog_ms = leader_m, speed_ms
            else:
                behind_m = distance_m + swing_m * math.sin(phase)
                chainage_m = leader_m - sign * behind_m
                sog_ms = speed_ms - swing_m * 2 * math.pi / period_s * math.cos(phase)
                truth.append((START + timedelta(seconds=t_s), behind_m - 90.0 - 40.0))
            lon, lat, downstream_deg = axis.place(chainage_m, offset_m)
            course = (downstream_deg + (180.0 if upstream else 0.0)) % 360.0
            kind = 18 if (vessel is FOLLOWER and class_b_follower) else 1
            message = {"type": kind, "mmsi": vessel["mmsi"], "lon": lon, "lat": lat}
            message |= {"speed": round(sog_ms / KNOT_MS, 1), "course": round(course, 1)}
            message |= {"heading": round(course) % 360, "accuracy": 1}
            when = START + timedelta(seconds=t_s)
            for sentence in encoded(message):
                lines += [gatehouse(when), sentence]
        if k % 18 == 0:  # static data every 3 minutes
            when = START + timedelta(seconds=k * REPORT_S + 1)
            for message, channel in static_messages(class_b_follower):
                for sentence in encoded(message, channel):
                    lines += [gatehouse(when), sentence]
    path.write_text("\n".join(lines) + "\n")
    return pd.DataFrame(truth, columns=["time", "gap_m"])


@pytest.mark.parametrize(
    ("seed", "upstream", "class_b_follower"),
    [(1, True, True), (2, False, True), (3, True, False), (4, False, False)],
)
def test_extract_from_nmea_gives_the_constructed_gap_at_every_grid_sample(
    tmp_path: Path, seed: int, upstream: bool, class_b_follower: bool
) -> None:
    log = tmp_path / "receiver.nmea"
    truth = write_log(log, seed, upstream, class_b_follower)
    tracks = tmp_path / "tracks.parquet"
    cleaning = ingest([log], tracks)
    assert cleaning.dropped == {}
    assert cleaning.altered == {"static_from_later_report": 1}  # the leader's first position
    entry = cleaning.inputs[0]
    assert entry["bad_lines"] == 0
    assert entry["time_sources"] == {"gatehouse_pghp": entry["records"] + entry["static_records"]}
    result = run_extract([tracks], tmp_path / "events.parquet")
    samples = result.samples
    # every 10 s grid step from the follower's first report (3 s in) to the last
    assert len(samples) == DURATION_S // REPORT_S
    assert set(samples["follower_id"]) == {str(FOLLOWER["mmsi"])}
    assert set(samples["leader_id"]) == {str(LEADER["mmsi"])}
    assert (samples[["follower_length_m", "leader_length_m"]] == 110.0).all().all()  # exact
    assert not samples["antenna_assumed"].any()
    seconds = (pd.to_datetime(samples["time"], utc=True) - START).dt.total_seconds()
    constructed = np.interp(seconds, (truth["time"] - START).dt.total_seconds(), truth["gap_m"])
    np.testing.assert_allclose(samples["gap_m"], constructed, atol=0.3)
    # T is the gap over the speed through the water: over ground plus the stream upstream
    stream = samples["stream_ms"] * (1.0 if upstream else -1.0)
    through_water = samples["follower_speed_through_water_ms"]
    np.testing.assert_allclose(through_water, samples["follower_speed_ms"] + stream, atol=1e-9)
    slow = through_water < ExtractConfig().min_speed_through_water_ms
    assert samples["time_gap_s"][slow].isna().all()  # not computed, and flagged so
    assert result.report["flagged"]["time_gap_not_computed_slow_through_water"] == slow.sum()
    fast = ~slow
    assert fast.sum() > len(samples) / 2
    expected = samples["gap_m"][fast] / through_water[fast]
    np.testing.assert_allclose(samples["time_gap_s"][fast], expected)
    assert (samples["stream_ms"] > 0.5).all()  # the bundled profile's stream runs downstream
