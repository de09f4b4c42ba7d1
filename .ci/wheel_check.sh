#!/usr/bin/env bash
# A plain wheel install, as a user without the repository has it: build the wheel, install it
# into a fresh venv (torch first and pinned, as in the Makefile), then run synth, extract and
# validate with their defaults from a temporary folder, `python -m ais_follow --help`, and the
# env registration by `import ais_follow`.
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON="${PYTHON:-python3}"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
.venv/bin/python -m pip wheel -q --no-deps -w "$work/dist" . 2>&1 | grep -v "^WARNING: Location" || true
"$PYTHON" -m venv "$work/venv"
"$work/venv/bin/python" -m pip install -q torch==2.13.0 2>&1 | grep -v "^WARNING: Location" || true
"$work/venv/bin/python" -m pip install -q "$work"/dist/aisfollow-*.whl 2>&1 | grep -v "^WARNING: Location" || true
mkdir "$work/run"
cd "$work/run"
bin="$work/venv/bin"
"$bin/python" -m ais_follow --help > /dev/null
"$bin/python" -c "
import sys, gymnasium, ais_follow
assert 'ais_follow.sim.simulator' not in sys.modules
env = gymnasium.make('aisfollow/VesselFollowing-v0')
obs, _ = env.reset(seed=0)
assert obs.shape == (7,), obs.shape
import aisfollow_cli, ais_follow.resources as r
assert '_bundled' in str(r.bundled(r.SHIPPED_POLICY)), r.bundled(r.SHIPPED_POLICY)
print('wheel: env registered by import; bundled data at', r.bundled(r.CONFIGS))
"
"$bin/aisfollow" synth --out synth --hours 2 --quiet
"$bin/aisfollow" extract synth/ais.parquet --out events.parquet --report extract.json --quiet
"$bin/aisfollow" validate --out validation --episodes 50 --quiet
test -s validation/metrics.csv
"$bin/python" -c "
import json, pandas as pd
counts = json.load(open('extract.json'))
metrics = pd.read_csv('validation/metrics.csv')
assert counts['following_samples'] > 0, counts
assert set(metrics['scenario']) == {'ar1', 'sine', 'rhine', 'platoon', 'replay'}
print(f\"wheel: synth + extract ({counts['following_samples']} following samples) + validate \"
      f'({len(metrics)} metric rows) with defaults from {__import__(\"os\").getcwd()}')
"
echo "wheel check passed"
