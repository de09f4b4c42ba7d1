"""Write the small demo AIS files in ``sample_data/ais/`` (deterministic).

Run from the project root::

    .venv/bin/python sample_data/make_demo_ais.py

Four vessels and a base station near Bingen on the Rhine for one hour, as real ``!AIVDM``
sentences with tag-block times (encoded with pyais), and two more vessels as a Danish Maritime
Authority style CSV. Both files carry the defects cleaning must count: 'not available'
sentinels, duplicates, out-of-order receptions, a position spike, junk lines, a broken
checksum, an orphan fragment, a CSV row with a missing field and one with an unreadable value.

This is a stand-in until the synthetic traffic generator (``aisfollow synth``) provides the
sample day; the coordinates follow the river only roughly.
"""

from __future__ import annotations

import csv
import functools
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
from pyais.encode import encode_dict

from ais_follow.ingest.readers.formats import DMA_COLUMNS
from ais_follow.river.axis import load_axis

OUT = Path(__file__).resolve().parent / "ais"
START = datetime(2024, 5, 1, 8, 0, tzinfo=UTC).timestamp()
KNOT = 1852.0 / 3600.0
AXIS = load_axis(Path(__file__).resolve().parent / "middle_rhine" / "axis.geojson")
KM_START = 528.0


def _position(distance_m: float, offset_m: float) -> tuple[float, float]:
    """Lat, lon at ``distance_m`` downstream of Rhine-km 528 and ``offset_m`` off the axis."""
    x, y = AXIS.xy_at(np.array([KM_START + distance_m / 1000.0]), np.array([offset_m]))
    lon, lat = AXIS.to_lonlat(x, y)
    return float(lat[0]), float(lon[0])


def _course(distance_m: float, speed_ms: float) -> float:
    """Course over ground along the axis, deg (upstream: against the axis direction)."""
    bearing = float(AXIS.bearing_at(np.array([KM_START + distance_m / 1000.0]))[0])
    return round((bearing + (0.0 if speed_ms > 0 else 180.0)) % 360.0, 1)


def _tag(sentence: str, unix_s: float) -> str:
    body = f"s:demo,c:{int(unix_s)}"
    checksum = functools.reduce(lambda a, b: a ^ b, body.encode(), 0)
    return f"\\{body}*{checksum:02X}\\{sentence}"


def _position_lines(
    mmsi: int, t: float, lat: float, lon: float, sog_kn: float, cog: float, msg_type: int = 1
) -> list[str]:
    data = {
        "type": msg_type,
        "mmsi": mmsi,
        "lat": lat,
        "lon": lon,
        "speed": sog_kn,
        "course": cog,
        "heading": int(cog) % 360,
        "second": int(t) % 60,
    }
    return [
        _tag(s, t)
        for s in encode_dict(data, talker_id="AI", sentence_type="VDM", radio_channel="A")
    ]


def _static_lines(
    mmsi: int, t: float, bow: int, stern: int, port: int, starboard: int, draught: float
) -> list[str]:
    data = {
        "type": 5,
        "mmsi": mmsi,
        "shipname": f"DEMO {mmsi % 1000}",
        "ship_type": 79,
        "to_bow": bow,
        "to_stern": stern,
        "to_port": port,
        "to_starboard": starboard,
        "draught": draught,
        "destination": "KOBLENZ",
    }
    sentences = encode_dict(data, talker_id="AI", sentence_type="VDM", radio_channel="B", seq_id=1)
    return [_tag(sentences[0], t), *sentences[1:]]


def _inland_lines(
    mmsi: int, t: float, length_m: float, beam_m: float, draught_m: float
) -> list[str]:
    data = {
        "type": 8,
        "mmsi": mmsi,
        "dac": 200,
        "fid": 10,
        "vin": "04800001",
        "length": length_m,
        "beam": beam_m,
        "shiptype": 8010,
        "draught": draught_m,
        "loaded": 1,
    }
    return [
        _tag(s, t)
        for s in encode_dict(data, talker_id="AI", sentence_type="VDM", radio_channel="B")
    ]


VESSELS = [
    # mmsi, start distance m, speed over ground m/s (negative: upstream), offset m, msg type
    (211000001, 0.0, 4.2, -30.0, 1),
    (211000002, 700.0, 4.1, -30.0, 1),
    (244000003, 9000.0, -3.0, 40.0, 1),
    (211000004, 2000.0, 5.0, 15.0, 18),
]


def write_nmea(path: Path) -> None:
    """Write the demo NMEA file (tag-block times, with deliberate defects)."""
    lines: list[tuple[float, list[str]]] = []
    for mmsi, d0, speed, offset, msg_type in VESSELS:
        step = 30 if msg_type == 18 else 10
        for k, t in enumerate(np.arange(START, START + 3600, step)):
            lat, lon = _position(d0 + speed * (t - START), offset)
            cog = _course(d0 + speed * (t - START), speed)
            if mmsi == 211000002 and k == 40:
                lat += 0.02  # a spike: 2 km off for one report
            if mmsi == 244000003 and k == 17:
                lat = 91.0  # latitude not available
            sog = abs(speed) / KNOT if not (mmsi == 211000001 and k == 5) else 102.3
            lines.append((t, _position_lines(mmsi, t, lat, lon, round(sog, 1), cog, msg_type)))
        if msg_type == 1:
            lines.append((START + 60, _static_lines(mmsi, START + 60, 80, 30, 6, 5, 2.6)))
            lines.append((START + 120, _inland_lines(mmsi, START + 120, 110.0, 11.4, 2.8)))
    base = {
        "type": 4,
        "mmsi": 2110047,
        "year": 2024,
        "month": 5,
        "day": 1,
        "hour": 8,
        "lat": 49.97,
        "lon": 7.90,
    }
    base_sentence = encode_dict(base, talker_id="AI", sentence_type="VDM")[0]
    lines.append((START + 5, [_tag(base_sentence, START + 5)]))
    lines.sort(key=lambda item: item[0])
    flat = [line for _, group in lines for line in group]
    flat.insert(50, flat[49])  # a duplicate reception
    flat[300], flat[301] = flat[301], flat[300]  # out of order
    flat[310], flat[330] = flat[330], flat[310]
    flat.insert(100, "# receiver restarted")
    flat.insert(200, "$GPGGA,080100.00,4958.350,N,00754.048,E,1,08,1.0,80.0,M,47.0,M,,*6A")
    flat.insert(400, "garbage from a serial line")
    flat.insert(500, flat[500][:-2] + "00")  # broken checksum
    orphan = _static_lines(211000009, START, 80, 30, 6, 5, 2.6)[1]
    flat.insert(600, orphan)  # a second fragment whose first never came
    path.write_text("\n".join(flat) + "\n", encoding="ascii")


DMA_HEADER = list(DMA_COLUMNS)


def write_dma(path: Path) -> None:
    """Write the demo DMA-style CSV (with deliberate defects)."""
    rows: list[list[str]] = []
    for mmsi, d0, speed, offset in (
        (219000005, 4000.0, 3.8, -20.0),
        (219000006, 12000.0, -2.8, 35.0),
    ):
        for k, t in enumerate(np.arange(START, START + 1800, 10)):
            lat, lon = _position(d0 + speed * (t - START), offset)
            stamp = datetime.fromtimestamp(t, tz=UTC).strftime("%d/%m/%Y %H:%M:%S")
            heading = "511" if k % 7 == 0 else "300"
            rows.append(
                [
                    stamp,
                    "Class A",
                    str(mmsi),
                    f"{lat:.6f}",
                    f"{lon:.6f}",
                    "Under way using engine",
                    "0.0",
                    f"{abs(speed) / KNOT:.1f}",
                    f"{_course(d0 + speed * (t - START), speed):.1f}",
                    heading,
                    "Unknown",
                    "DEMO",
                    f"DEMO {mmsi % 1000}",
                    "Cargo",
                    "",
                    "11.4",
                    "110",
                    "GPS",
                    "2.8",
                    "KOBLENZ",
                    "",
                    "AIS",
                    "80",
                    "30",
                    "6",
                    "5",
                ]
            )
    rows.append(
        [
            rows[0][0],
            "Base Station",
            "2190047",
            "49.98",
            "7.90",
            "Unknown value",
            "",
            "",
            "",
            "",
            "",
            "",
            "",
            "Undefined",
            "",
            "",
            "",
            "Surveyed",
            "",
            "",
            "",
            "AIS",
            "",
            "",
            "",
            "",
        ]
    )
    rows.insert(30, rows[29])  # duplicate
    rows[60] = rows[60][:5]  # a row cut short
    rows[70][7] = "fast"  # an unreadable SOG
    with path.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.writer(handle)
        writer.writerow(DMA_HEADER)
        writer.writerows(rows)


if __name__ == "__main__":
    OUT.mkdir(parents=True, exist_ok=True)
    write_nmea(OUT / "demo_nmea.txt")
    write_dma(OUT / "demo_dma.csv")
    print(f"wrote {OUT / 'demo_nmea.txt'} and {OUT / 'demo_dma.csv'}")
