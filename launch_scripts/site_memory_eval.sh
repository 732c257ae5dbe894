#!/bin/sh
# Site memory across recordings of one site (issue 16, static structure), with its table:
#
#   launch_scripts/site_memory_eval.sh [--out DIR] [--scenario YAML] [--learn "S1 S2 S3"]
#                                      [--test "S4 S5"] [--duration-s D]
#
# 1. simulate the scenario once per seed (default config/scenarios/parked_both_ways.yaml: its
#    shelters stand in every recording, each parking bay is taken in 3 recordings of 4 and parked
#    a little differently each time); 45 s each by default, longer than the signal cycle (40 s),
#    since a recording shorter than a red phase cannot tell a car waiting at the stop line from
#    structure;
# 2. learn: `rsu label` the learning seeds in turn, each starting from the site memory the one
#    before wrote (DIR/learnS/site_memory.json);
# 3. test: `rsu label` each test seed without and with the learned memory, `rsu eval` both;
# 4. print one row per test recording and run (precision and recall at BEV IoU 0.3, parked
#    recall, false boxes per frame, mAP, NDS, objects the memory dropped).
# Steps whose output exists are skipped, so a second run resumes. Release binaries are built first.
set -eu
repo="$(cd "$(dirname "$0")/.." && pwd)"
out="$repo/target/site_memory_eval"
scenario="$repo/config/scenarios/parked_both_ways.yaml"
learn="11 12 13" test="14 15" duration=45
while [ "$#" -gt 0 ]; do
    case "$1" in
        --out) out="$2"; shift 2 ;;
        --scenario) scenario="$2"; shift 2 ;;
        --learn) learn="$2"; shift 2 ;;
        --test) test="$2"; shift 2 ;;
        --duration-s) duration="$2"; shift 2 ;;
        *) echo "usage: $0 [--out DIR] [--scenario YAML] [--learn \"S ...\"] [--test \"S ...\"] [--duration-s D]" >&2
           exit 2 ;;
    esac
done
(cd "$repo" && cargo build --release -q -p rsu_cli)
rsu="$repo/target/release/rsu"
mkdir -p "$out"
cd "$out"

for s in $learn $test; do
    [ -f "sim$s/gt.json" ] || "$rsu" simulate --scenario "$scenario" --seed "$s" \
        --duration-s "$duration" --out "sim$s"
done

memory=""
for s in $learn; do
    if [ ! -f "learn$s/site_memory.json" ]; then
        # shellcheck disable=SC2086 # $memory is empty or one option with its value
        "$rsu" label --bag "sim$s/bag" --out "learn$s" --quiet $memory
    fi
    memory="--site-memory learn$s/site_memory.json"
done

row() { # SEED RUN DIR
    "$rsu" eval --gt "sim$1/gt.json" --pred "$3/labels.json" --json > "$3/eval.json"
    python3 - "$1" "$2" "$3" <<'EOF'
import json, sys
seed, run, d = sys.argv[1:4]
r = json.load(open(f"{d}/eval.json"))
labels = json.load(open(f"{d}/labels.json"))
dropped = labels.get("meta", {}).get("site_memory", {}).get("structure_dropped", "-")
parked = r["recall_bev_iou03_by_attribute"].get("vehicle.parked", {"recall": float("nan")})
print(f"| {seed} | {run} | {100 * r['precision_bev_iou03']:.2f} | {100 * r['recall_bev_iou03']:.2f} "
      f"| {100 * parked['recall']:.2f} | {r['false_boxes_bev_iou03_per_frame']:.2f} "
      f"| {100 * r['mAP']:.2f} | {100 * r['NDS']:.2f} | {dropped} |")
EOF
}

echo "| seed | run | precision BEV 0.3 % | recall BEV 0.3 % | parked recall % | false boxes / frame | mAP % | NDS % | dropped as structure |"
echo "|---|---|---|---|---|---|---|---|---|"
for s in $test; do
    [ -f "plain$s/labels.json" ] || "$rsu" label --bag "sim$s/bag" --out "plain$s" --quiet
    row "$s" "no memory" "plain$s"
    if [ -n "$memory" ]; then
        # shellcheck disable=SC2086
        [ -f "memory$s/labels.json" ] || "$rsu" label --bag "sim$s/bag" --out "memory$s" --quiet $memory
        row "$s" "memory of $(echo $learn | wc -w)" "memory$s"
    fi
done
