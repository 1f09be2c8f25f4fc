#!/usr/bin/env bash
# Does the encoder's input stage help? For each `train-encoder --input-stage` (rgb, standardize,
# gray), the untrained encoder (--algo random) and BYOL through the plain commands (train-encoder
# -> build-index -> export -> sim eval), on one recorded sim dataset: the offline retrieval of
# every encoder against the privileged pose (bench/retrieval_offline.py), then closed-loop
# successes per eval seed with the 95% Wilson interval, and pooled over the seeds.
#
#   bench/input_stages.sh DATASET TASK "EVAL_SEEDS" EPISODES OUT [SCENE] [EXTRA...]
#   e.g. bench/input_stages.sh runs/quickstart/dataset spin "2000 2500" 30 runs/dev_stages clean --augment vinn
#
# EXTRA goes to `train-encoder --algo byol` (e.g. --augment vinn --camera cam_3). STAGES picks the
# input stages (default "rgb standardize gray"), OBJECTS the evaluation objects (train | unseen;
# default train). Development seeds are < 9000, report seeds >= 9000 (docs/results.md).
set -euo pipefail
ds=$1 task=$2 seeds=$3 episodes=$4 out=$5 scene=${6:-clean}
shift $(( $# < 6 ? $# : 6 ))
holodex="${HOLODEX:-holodex}"
here="$(cd "$(dirname "$0")" && pwd)"
stages=${STAGES:-rgb standardize gray} objects=${OBJECTS:-train}
mkdir -p "$out"
run() { "$@" >"$out/last.log" 2>&1 || { cat "$out/last.log"; exit 1; }; }

encoders=()
for stage in $stages; do
    for algo in random byol; do
        enc="$out/enc_${algo}_${stage}"
        if [ ! -d "$enc" ]; then
            s=$SECONDS
            if [ "$algo" = random ]; then
                # an untrained encoder takes only the input settings of the trained one: the cameras
                extra=(); prev=""
                for a in "$@"; do [ "$prev" = --camera ] && extra+=(--camera "$a"); prev=$a; done
                run "$holodex" train-encoder "$ds" --algo random --input-stage "$stage" --out "$enc" "${extra[@]}"
            else
                run "$holodex" train-encoder "$ds" --algo byol --input-stage "$stage" --out "$enc" "$@"
            fi
            echo "train-encoder $algo --input-stage $stage: $((SECONDS - s)) s"
        fi
        encoders+=("$enc")
    done
done

[ "$objects" = train ] && python "$here/retrieval_offline.py" "$ds" --task "$task" --queries 500 $(printf -- '--encoder %s ' "${encoders[@]}")

for enc in "${encoders[@]}"; do
    [ -d "$enc.idx" ] || run "$holodex" build-index "$ds" --encoder "$enc" --out "$enc.idx"
    [ -d "$enc.pol" ] || run "$holodex" export "$enc.idx" --out "$enc.pol"
    results=()
    for seed in $seeds; do
        res="$enc.eval_${objects}_${seed}.json"
        [ -f "$res" ] || "$holodex" sim eval "$enc.pol" --task "$task" --episodes "$episodes" \
            --seed "$seed" --scene "$scene" --objects "$objects" --json >"$res" 2>"$out/last.log" \
            || { cat "$out/last.log"; rm -f "$res"; exit 1; }
        results+=("$res")
    done
    python3 - "$enc" "$objects" "${results[@]}" <<'EOF'
import json, math, sys

def wilson(k, n, z=1.96):
    p, d = k / n, 1 + z * z / n
    c, h = (p + z * z / (2 * n)) / d, z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return max(0.0, c - h), min(1.0, c + h)

rows = [json.load(open(p)) for p in sys.argv[3:]]
per = ", ".join(f"seed {r['seed']} {r['successes']}/{r['episodes']}" for r in rows)
k, n = sum(r["successes"] for r in rows), sum(r["episodes"] for r in rows)
lo, hi = wilson(k, n)
print(f"{sys.argv[1].rsplit('/', 1)[-1]:<24} {sys.argv[2]} objects: {per}; pooled {k}/{n} [{lo:.2f}-{hi:.2f}]")
EOF
done
