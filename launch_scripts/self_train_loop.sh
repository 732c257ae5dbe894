#!/bin/sh
# The whole label-efficient loop on simulated recordings (issue 19), with its tables:
#
#   launch_scripts/self_train_loop.sh [--out DIR] [--rounds R] [--epochs E] [--frames N]
#                                     [--mixed M] [--quick]
#
# 1. simulate two training crossings (seeds 1 and 3, 20 s) and a held-out one (seed 2, 10 s);
# 2. `rsu label` (the default method) on each training bag: the discovered labels;
# 3. `rsu self-train`: R rounds of E epochs, each round's detector evaluated on the held-out
#    recording, its pseudo-labels against the training recordings' ground truth (rounds table);
# 4. the reference: the same network trained on every ground-truth frame of the training bags
#    for the same number of optimizer steps as round 1 plus fine-tuning;
# 5. `rsu fine-tune` from the last round with N ground-truth frames: plain and mixed (x M),
#    frames chosen at random and least-confident first; each evaluated on the held-out recording
#    (fine-tuning table, NDS as a share of the reference's).
# Every step is skipped when its output exists, so a second run resumes. Release binaries are
# built first. --quick: a tiny grid and few steps (a smoke test of the script, minutes).
set -eu
repo="$(cd "$(dirname "$0")/.." && pwd)"
out="$repo/target/self_train_loop" rounds=3 epochs=5 frames=100 mixed=2 quick=0
while [ "$#" -gt 0 ]; do
    case "$1" in
        --out) out="$2"; shift 2 ;;
        --rounds) rounds="$2"; shift 2 ;;
        --epochs) epochs="$2"; shift 2 ;;
        --frames) frames="$2"; shift 2 ;;
        --mixed) mixed="$2"; shift 2 ;;
        --quick) quick=1; shift ;;
        *) echo "usage: $0 [--out DIR] [--rounds R] [--epochs E] [--frames N] [--mixed M] [--quick]" >&2
           exit 2 ;;
    esac
done
duration=20 held_out_s=10 net="" eval_range=50
if [ "$quick" = 1 ]; then
    duration=6 held_out_s=4 epochs=2 rounds=2 frames=10
    net="--range-m 25.6 --width 8 --out-stride 1" eval_range=24
fi
(cd "$repo" && cargo build --release -q -p rsu_cli)
rsu="$repo/target/release/rsu"
mkdir -p "$out"
cd "$out"

for s in 1 3; do
    [ -f "train$s/gt.json" ] || "$rsu" simulate --seed "$s" --duration-s "$duration" --out "train$s"
    [ -f "train$s/labels/labels.json" ] || "$rsu" label --bag "train$s/bag" --out "train$s/labels" --quiet
done
[ -f held_out/gt.json ] || "$rsu" simulate --seed 2 --duration-s "$held_out_s" --out held_out
bags=train1/bag,train3/bag
gts=train1/gt.json,train3/gt.json

# 3. Self-training rounds.
# shellcheck disable=SC2086 # $net is a list of options
"$rsu" self-train --bags "$bags" --labels train1/labels/labels.json,train3/labels/labels.json \
    --gt "$gts" --eval-bag held_out/bag --eval-gt held_out/gt.json --eval-range-m "$eval_range" \
    --rounds "$rounds" --epochs "$epochs" --out self_train --quiet $net
last="self_train/round-$rounds"

# Optimizer steps of a checkpoint.
steps() { python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["steps_done"])' "$1/checkpoint.json"; }
evaluate() { # NAME CHECKPOINT: rsu eval --json of the checkpoint on the held-out recording
    [ -f "eval/$1/labels.json" ] || "$rsu" infer --bag held_out/bag --checkpoint "$2" --out "eval/$1" --quiet >/dev/null
    "$rsu" eval --gt held_out/gt.json --pred "eval/$1/labels.json" --range-m "$eval_range" --json
}

# 5. Fine-tuning with N ground-truth frames, 4 ways, each about as many frame visits as one epoch
# over both bags (plain: N frames per epoch; mixed: M x N + the other frames per epoch).
total=$(python3 -c 'import json,sys; print(sum(len(json.load(open(p))["results"]) for p in sys.argv[1:]))' train1/gt.json train3/gt.json)
plain_epochs=$(( (total + frames - 1) / frames ))
mixed_epochs=1
for sel in random least-confident; do
    [ -f "ft_plain_$sel/checkpoint/checkpoint.json" ] ||
        "$rsu" fine-tune --checkpoint "$last/checkpoint" --bags "$bags" --manual "$gts" \
            --labels "$last/labels/0.json,$last/labels/1.json" --frames "$frames" --select "$sel" \
            --epochs "$plain_epochs" --out "ft_plain_$sel" --quiet
    [ -f "ft_mixed_$sel/checkpoint/checkpoint.json" ] ||
        "$rsu" fine-tune --checkpoint "$last/checkpoint" --bags "$bags" --manual "$gts" \
            --labels "$last/labels/0.json,$last/labels/1.json" --frames "$frames" --select "$sel" \
            --mixed "$mixed" --epochs "$mixed_epochs" --out "ft_mixed_$sel" --quiet
done

# 4. The reference: every ground-truth frame, as many optimizer steps as every self-training
# round plus the longest fine-tuning took (rounded up to whole epochs).
budget=0
for r in $(seq 1 "$rounds"); do budget=$((budget + $(steps "self_train/round-$r/checkpoint"))); done
ft_max=0
for d in ft_plain_random ft_plain_least-confident ft_mixed_random ft_mixed_least-confident; do
    n=$(steps "$d/checkpoint")
    [ "$n" -gt "$ft_max" ] && ft_max=$n
done
budget=$((budget + ft_max))
per_epoch=$(( (total * 9 / 10 + 1) / 2 ))
gt_epochs=$(( (budget + per_epoch - 1) / per_epoch ))
# shellcheck disable=SC2086
[ -f supervised/checkpoint.json ] ||
    "$rsu" train --bags "$bags" --labels "$gts" --epochs "$gt_epochs" --out supervised --quiet $net

for d in supervised ft_plain_random ft_plain_least-confident ft_mixed_random ft_mixed_least-confident; do
    ck="$d/checkpoint"; [ "$d" = supervised ] && ck=supervised
    evaluate "$d" "$ck" > "eval_$d.json"
done
python3 - "$frames" "$mixed" <<'EOF' > fine_tune.md
import json, sys
frames, mixed = sys.argv[1], sys.argv[2]
def load(name):
    return json.load(open(f"eval_{name}.json"))
def steps(ckpt):
    return json.load(open(f"{ckpt}/checkpoint.json"))["steps_done"]
ref = load("supervised")
rows = [("all ground truth (supervised)", "supervised", "supervised")]
for kind, label in (("plain", f"{frames} GT frames"), ("mixed", f"mixed x{mixed}, {frames} GT frames")):
    for sel in ("random", "least-confident"):
        rows.append((f"{label}, {sel}", f"ft_{kind}_{sel}", f"ft_{kind}_{sel}/checkpoint"))
print("| detector | mAP | NDS | NDS / supervised | steps (fine-tuning: after the rounds) |")
print("|---|---|---|---|---|")
for title, name, ckpt in rows:
    r = load(name)
    print(f"| {title} | {100 * r['mAP']:.2f} | {100 * r['NDS']:.2f} | {100 * r['NDS'] / ref['NDS']:.1f}% | {steps(ckpt)} |")
EOF
echo "Self-training rounds (held-out recording for the detector, training recordings for the labels):"
cat self_train/rounds.md
echo
echo "Fine-tuning from round $rounds (held-out recording):"
cat fine_tune.md
