#!/bin/sh
# Layering check (issue 14, item 6): which crate may depend on which, and which module of
# rsu_perception may use which. Fast (cargo tree --offline plus a text scan), no network.
# Prints every violation as file:line (crates: the Cargo.toml) and exits non-zero if there is any.
#
# Module references are `crate::<module>` in code (comments are skipped), including the names of a
# grouped `use crate::{a::X, b}` on one line. A module may always use itself. Not followed:
# `super::` chains that climb out of a top-level module (write `crate::<module>` instead).

# Allow-list of rsu_perception's top-level modules: "<module>: <modules it may use>".
# Base modules (no dependencies) first; every module of perception/src needs a line.
ALLOWED='
cloud:
labels:
openlabel:
transform:
sync:
stats:
params:
geom:         labels
io:           cloud
render:       cloud geom labels
cluster:      cloud params
boxfit:       cloud geom params
ground:       cloud params stats
flow:         cloud cluster geom params
discovery:    boxfit cloud cluster flow geom ground params stats sync transform
track:        boxfit discovery geom labels params
eval:         geom labels
export:       labels openlabel
dataset:      labels openlabel
refine:       boxfit discovery geom ground labels params stats track
sim:          cloud labels sync transform
sim_pipeline: discovery labels refine sim sync track
'

set -eu
cd "$(dirname "$0")/.."
src=perception/src
fail=0

# --- Crates ------------------------------------------------------------------------------------
# deps CRATE: the crate names in CRATE's normal dependency tree, without CRATE itself.
deps() {
    cargo tree --offline -q -p "$1" -e normal --prefix none | sed 1d | cut -d' ' -f1 | sort -u
}
# rsu_msgs and rsu_perception depend on no project crate; rsu_perception, the detector
# (rsu_detector: rsu_perception only) and the pipeline cores (rsu_pipeline) on no DDS or async
# runtime.
for krate in rsu_msgs rsu_perception rsu_detector rsu_pipeline; do
    case $krate in
        rsu_msgs) forbidden='^rsu_' ;;
        rsu_perception) forbidden='^(rsu_|ros2-client$|rustdds$|tokio$)' ;;
        rsu_detector) forbidden='^(rsu_(msgs|pipeline|bag|node)|ros2-client|rustdds|tokio)$' ;;
        *) forbidden='^(ros2-client|rustdds|tokio|rsu_node)$' ;;
    esac
    list=$(deps "$krate") || { echo "layering: cargo tree -p $krate failed" >&2; exit 2; }
    for dep in $(printf '%s\n' "$list" | grep -E "$forbidden" || true); do
        case $krate in
            rsu_msgs) manifest=msgs/Cargo.toml ;;
            rsu_perception) manifest=perception/Cargo.toml ;;
            rsu_detector) manifest=perception/detector/Cargo.toml ;;
            *) manifest=nodes/$krate/Cargo.toml ;;
        esac
        line=$(grep -n "^$dep[ .=]" "$manifest" | cut -d: -f1 | head -n 1)
        echo "$manifest:${line:-1}: crate $krate must not depend on $dep (found in cargo tree -e normal)"
        fail=1
    done
done

# --- Modules of rsu_perception -----------------------------------------------------------------
modules=$(cd "$src" && ls | sed -n 's/\.rs$//p; /\./!p' | grep -vx lib | sort -u)
for m in $modules; do
    if ! printf '%s\n' "$ALLOWED" | grep -q "^$m:"; then
        echo "$src/$m: module $m has no line in the allow-list of .ci/layering.sh"
        fail=1
    fi
done

refs=$(find "$src" -name '*.rs' ! -path "$src/lib.rs" | sort | while read -r f; do
    rel=${f#"$src"/}
    mod=${rel%%/*}
    mod=${mod%.rs}
    # One "file:line: mod used" per reference, comments removed.
    awk -v f="$f" -v mod="$mod" '
        {
            line = $0
            sub(/\/\/.*/, "", line)
            while (match(line, /crate::(\{[^}]*\}|[A-Za-z_][A-Za-z0-9_]*)/)) {
                tok = substr(line, RSTART + 7, RLENGTH - 7)
                line = substr(line, RSTART + RLENGTH)
                if (substr(tok, 1, 1) == "{") {
                    # Grouped: the first path segment of every item (nested braces not expanded).
                    inner = substr(tok, 2, length(tok) - 2)
                    n = split(inner, items, ",")
                    for (i = 1; i <= n; i++) {
                        item = items[i]
                        gsub(/^[ \t]+/, "", item)
                        if (match(item, /^[A-Za-z_][A-Za-z0-9_]*/)) {
                            print f ":" FNR ": " mod " " substr(item, 1, RLENGTH)
                        }
                    }
                } else {
                    print f ":" FNR ": " mod " " tok
                }
            }
        }' "$f"
done)

violations=$(printf '%s\n' "$refs" | awk -v allowed="$ALLOWED" '
    BEGIN {
        n = split(allowed, rows, "\n")
        for (i = 1; i <= n; i++) {
            if (split(rows[i], kv, ":") < 2) continue
            m = kv[1]
            gsub(/[ \t]/, "", m)
            list[m] = " " kv[2] " "
            gsub(/[ \t]+/, " ", list[m])
        }
    }
    NF == 3 {
        loc = $1; mod = $2; used = $3
        if (used == mod || used == "self" || used == "super") next
        if (!(mod in list)) next
        if (index(list[mod], " " used " ") == 0) {
            allowed_list = list[mod]
            gsub(/^ +| +$/, "", allowed_list)
            if (allowed_list == "") allowed_list = "nothing"
            printf "%s %s may not use crate::%s (allowed: %s)\n", loc, mod, used, allowed_list
        }
    }')
if [ -n "$violations" ]; then
    printf '%s\n' "$violations"
    fail=1
fi

if [ "$fail" -ne 0 ]; then
    echo "layering: violations found (allow-list at the top of .ci/layering.sh)" >&2
    exit 1
fi
echo "layering: ok"
