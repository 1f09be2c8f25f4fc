#!/usr/bin/env bash
# Re-create data_samples/sim_spin: 30 scripted-teacher demonstrations of the "spin" task,
# recorded by the simulated Allegro rig exactly as committed (same seed -> identical files).
#   usage: data_samples/regenerate.sh            (from anywhere; needs the `sim` extra)
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
holodex="${HOLODEX:-holodex}"
"$holodex" sim record --task spin --episodes 30 --seed 0 --objects train \
    --size 64 --cameras cam_2,cam_3 --camera-hz 10 --joint-state-hz 50 --command-hz 25 \
    --no-depth --jpeg-quality 80 \
    --out "$here/sim_spin" --overwrite
du -sh "$here/sim_spin"
