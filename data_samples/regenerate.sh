#!/usr/bin/env bash
# Re-create data_samples/sim_touch: 24 scripted-teacher demonstrations of the "touch" task,
# recorded by the simulated Allegro rig exactly as committed (same seed -> identical files).
#   usage: data_samples/regenerate.sh            (from anywhere; needs the `sim` extra)
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
holodex="${HOLODEX:-holodex}"
"$holodex" sim record --task touch --episodes 24 --seed 0 --objects train \
    --size 96 --cameras cam_1,cam_2 --depth --jpeg-quality 85 \
    --out "$here/sim_touch" --overwrite
du -sh "$here/sim_touch"
