"""Build the illustrative Middle Rhine axis and profile (deterministic).

Run from the project root::

    .venv/bin/python sample_data/middle_rhine/make_middle_rhine.py

Writes ``axis.geojson`` (a LineString from Bingen, Rhine-km 528, to Koblenz, km 591.5, plus
the kilometre points it is calibrated on) and ``profile.csv`` (depth, width, cross-section and
stream per kilometre and lateral offset), from the public figures collected in the project's
shared reference notes (landmark kilometres and coordinates, channel depths, widths, flow
speeds and the mean discharge at Kaub). See ``README.md`` beside this script.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.interpolate import PchipInterpolator

HERE = Path(__file__).resolve().parent

# (Rhine-km, lat, lon) of points on the river. Landmarks from public figures; the points marked
# "shape" are plausible intermediate points added so that the line follows the bends (Binger
# Loch, the Loreley, the Boppard loop) instead of cutting corners. Illustrative only.
AXIS_POINTS = [
    (528.0, 49.9725, 7.9008, "Bingen-Ruedesheim ferry"),
    (530.8, 49.9744, 7.8725, "Binger Loch"),
    (533.0, 49.9870, 7.8610, "shape: Assmannshausen"),
    (536.0, 50.0100, 7.8470, "shape: Trechtingshausen"),
    (539.5, 50.0400, 7.8080, "shape: Lorch"),
    (543.0, 50.0600, 7.7760, "Bacharach (river, not town)"),
    (546.2, 50.0856, 7.7650, "Kaub gauge"),
    (550.6, 50.1110, 7.7220, "Oberwesel"),
    (554.6, 50.1410, 7.7280, "Loreley"),
    (556.0, 50.1500, 7.7170, "St. Goar"),
    (560.0, 50.1760, 7.6820, "shape: Hirzenach"),
    (564.0, 50.2040, 7.6350, "shape: Bad Salzig"),
    (567.0, 50.2220, 7.6210, "shape: Kamp-Bornhofen"),
    (570.8, 50.2350, 7.5930, "Boppard (river, not town)"),
    (574.0, 50.2470, 7.6120, "shape: Osterspai"),
    (577.0, 50.2600, 7.6400, "shape: Spay"),
    (580.0, 50.2740, 7.6420, "Braubach (river, not town)"),
    (583.0, 50.2820, 7.6180, "shape: Rhens"),
    (585.7, 50.3100, 7.5990, "Lahn mouth, Lahnstein"),
    (588.5, 50.3330, 7.5980, "shape: Oberwerth"),
    (591.5, 50.3586, 7.6046, "Koblenz gauge"),
]
KM_POINTS = [p for p in AXIS_POINTS if not p[3].startswith("shape")]

MEAN_DISCHARGE_M3S = 1640.0  # Kaub, mean
# (km, width m, mean depth m, fairway depth at mean water m); public figures and interpolation
CROSS_SECTIONS = [
    (528.0, 600.0, 2.5, 4.0),
    (530.0, 300.0, 3.5, 4.0),
    (530.8, 140.0, 4.8, 4.2),
    (532.0, 300.0, 3.6, 4.0),
    (540.0, 320.0, 3.4, 4.0),
    (546.2, 300.0, 3.5, 3.9),
    (552.0, 260.0, 3.8, 4.2),
    (554.6, 140.0, 5.5, 8.0),
    (556.0, 250.0, 4.0, 4.4),
    (557.0, 260.0, 4.0, 4.5),
    (570.0, 300.0, 3.7, 4.5),
    (580.0, 320.0, 3.5, 4.5),
    (591.5, 350.0, 3.4, 4.5),
]
OFFSETS_M = np.array([-150.0, -100.0, -50.0, 0.0, 50.0, 100.0, 150.0])


def axis_feature_collection() -> dict:
    """The axis LineString (densified every 100 m of km) and the kilometre points."""
    km, lat, lon = (np.array([p[i] for p in AXIS_POINTS]) for i in range(3))
    dense_km = np.arange(km[0], km[-1] + 1e-9, 0.1)
    dense_lat = PchipInterpolator(km, lat)(dense_km)
    dense_lon = PchipInterpolator(km, lon)(dense_km)
    line = {
        "type": "Feature",
        "properties": {
            "name": "Middle Rhine axis, Bingen to Koblenz (illustrative, not an official fairway)",
            "metric_crs": "EPSG:25832",
            "km_increases_downstream": True,
        },
        "geometry": {
            "type": "LineString",
            "coordinates": [
                [round(x, 6), round(y, 6)] for x, y in zip(dense_lon, dense_lat, strict=True)
            ],
        },
    }
    points = [
        {
            "type": "Feature",
            "properties": {"km": k, "name": name},
            "geometry": {"type": "Point", "coordinates": [lo, la]},
        }
        for k, la, lo, name in KM_POINTS
    ]
    return {"type": "FeatureCollection", "features": [line, *points]}


def profile_table() -> pd.DataFrame:
    """Depth, width, area and stream per km (0.5 km steps) and lateral offset."""
    anchors = np.array(CROSS_SECTIONS)
    kms = np.arange(528.0, 591.5 + 1e-9, 0.5)
    width = np.interp(kms, anchors[:, 0], anchors[:, 1])
    mean_depth = np.interp(kms, anchors[:, 0], anchors[:, 2])
    fairway = np.interp(kms, anchors[:, 0], anchors[:, 3])
    area = width * mean_depth
    mean_stream = np.clip(MEAN_DISCHARGE_M3S / area, 1.0, 2.4)
    rows = []
    for k, w, a, d, v in zip(kms, width, area, fairway, mean_stream, strict=True):
        half = w / 2.0
        for offset in OFFSETS_M:
            across = min(abs(offset) / half, 1.0) ** 2
            rows.append(
                {
                    "km": round(float(k), 3),
                    "offset_m": float(offset),
                    "depth_m": round(float(d * (1.0 - 0.45 * across)), 3),
                    "width_m": round(float(w), 1),
                    "area_m2": round(float(a), 1),
                    "stream_ms": round(float(v * (1.15 - 0.35 * across)), 3),
                }
            )
    return pd.DataFrame(rows)


if __name__ == "__main__":
    (HERE / "axis.geojson").write_text(json.dumps(axis_feature_collection(), indent=1) + "\n")
    profile_table().to_csv(HERE / "profile.csv", index=False)
    print(f"wrote {HERE / 'axis.geojson'} and {HERE / 'profile.csv'}")
