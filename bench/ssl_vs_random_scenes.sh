#!/usr/bin/env bash
# Does the SSL encoder earn its keep? BYOL (train-encoder's defaults) against the untrained
# encoder (`--algo random`, same architecture and preprocessing), each through the plain
# commands (ingest -> train-encoder -> build-index -> export -> sim eval), on one task, on clean
# or varied scenes (issue 30). Prints one line per encoder and object set: successes / episodes
# with the 95% Wilson interval, and the wall time of each stage.
#
#   bench/ssl_vs_random_scenes.sh TASK SCENE DEMO_SEED EVAL_SEED EPISODES OUT [DEMOS] [EXTRA...]
#   e.g. bench/ssl_vs_random_scenes.sh spin varied 5150 2000 20 runs/dev_spin_varied
#
# EXTRA is passed to `train-encoder --algo byol` (e.g. --steps 600). Unseen objects are scored
# on EVAL_SEED + 100. Development seeds are < 9000, report seeds >= 9000 (docs/results.md).
set -euo pipefail
task=$1 scene=$2 demo_seed=$3 eval_seed=$4 episodes=$5 out=$6 demos=${7:-30}
shift $(( $# < 7 ? $# : 7 ))
holodex="${HOLODEX:-holodex}"
mkdir -p "$out"
t() { local s=$SECONDS; "$@" >"$out/last.log" 2>&1 || { cat "$out/last.log"; exit 1; }; echo "$((SECONDS - s))"; }

echo "task $task, scene $scene, $demos demos (seed $demo_seed), eval seeds $eval_seed / $((eval_seed + 100)), $episodes episodes"
[ -d "$out/rec" ] || echo "record: $(t "$holodex" sim record --task "$task" --episodes "$demos" --seed "$demo_seed" --scene "$scene" --out "$out/rec") s"
[ -d "$out/ds" ] || echo "ingest: $(t "$holodex" ingest "$out/rec" --out "$out/ds") s"
[ -d "$out/enc_byol" ] || echo "train-encoder byol: $(t "$holodex" train-encoder "$out/ds" --algo byol --out "$out/enc_byol" "$@") s"
[ -d "$out/enc_random" ] || echo "train-encoder random: $(t "$holodex" train-encoder "$out/ds" --algo random --out "$out/enc_random") s"
for enc in byol random; do
    [ -d "$out/idx_$enc" ] || t "$holodex" build-index "$out/ds" --encoder "$out/enc_$enc" --out "$out/idx_$enc" >/dev/null
    [ -d "$out/pol_$enc" ] || t "$holodex" export "$out/idx_$enc" --out "$out/pol_$enc" >/dev/null
    for objects in train unseen; do
        seed=$eval_seed; [ "$objects" = unseen ] && seed=$((eval_seed + 100))
        res="$out/eval_${enc}_${objects}_${seed}.json"
        [ -f "$res" ] || "$holodex" sim eval "$out/pol_$enc" --task "$task" --episodes "$episodes" \
            --seed "$seed" --objects "$objects" --scene "$scene" --json >"$res" 2>"$out/last.log"
        python3 -c "import json,sys; r=json.load(open(sys.argv[1])); lo,hi=r['ci95']; print(f\"VINN ({sys.argv[2]}) {sys.argv[3]} objects: {r['successes']}/{r['episodes']} [{lo:.2f}-{hi:.2f}]\")" "$res" "$enc" "$objects"
    done
done
