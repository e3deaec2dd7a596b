#!/usr/bin/env bash
# Regenerates the golden replay: the committed recording (the first 30 s of
# the simulated phone stairs, seed 3, IMU at 50 Hz, sensor rows only) and the
# expected estimates `altifuse replay` makes of it. Run it from the
# repository root after an intended numerical change, and review the diff.
set -euo pipefail
cd "$(dirname "$0")/../.."
cargo build --release --quiet --bin altifuse
bin=target/release/altifuse
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
"$bin" simulate --scenario stairs --sensor phone --seed 3 --imu-rate-hz 50 --out "$tmp/full.csv"
awk -F, '/^#/ || (($1 == "imu" || $1 == "baro" || $1 == "refbaro") && $2 < 30.0)' \
  "$tmp/full.csv" > tests/golden/stairs_phone_30s.csv
"$bin" replay tests/golden/stairs_phone_30s.csv --out tests/golden/stairs_phone_30s.expected.csv --quiet
"$bin" replay tests/golden/stairs_phone_30s.csv --out tests/golden/stairs_phone_30s.events.csv \
  --events tests/golden/stairs_phone_30s.expected-events.csv --quiet
rm tests/golden/stairs_phone_30s.events.csv
wc -l tests/golden/stairs_phone_30s*.csv
