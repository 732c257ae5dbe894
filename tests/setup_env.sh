#!/bin/sh
# Prepares what the test suite needs beyond the Rust toolchain, idempotently:
#   - rustfmt and clippy (for .ci/run),
#   - a Python venv at .venv with the pinned independent peers (rosbags, cyclonedds, numpy,
#     jsonschema) from tests/python/requirements.txt and, without their dependencies, the packages
#     of tests/python/nodeps-requirements.txt (vcd for the OpenLABEL schema, nuscenes-devkit's
#     result loaders), used by the interop
#     tests.
# Re-running is cheap: the venv is reused when its requirements stamp matches.
set -eu
repo="$(cd "$(dirname "$0")/.." && pwd)"
venv="$repo/.venv"
req="$repo/tests/python/requirements.txt"

if ! command -v ip >/dev/null 2>&1 || ! command -v unshare >/dev/null 2>&1; then
    echo "setup_env: installing iproute2 and util-linux (needed by launch_scripts/netns.sh)" >&2
    if [ "$(id -u)" = "0" ]; then apt-get update -qq && apt-get install -y -qq iproute2 util-linux; \
    else sudo apt-get update -qq && sudo apt-get install -y -qq iproute2 util-linux; fi
fi

if command -v rustup >/dev/null 2>&1; then
    rustup component list --installed 2>/dev/null | grep -q '^rustfmt' || rustup component add rustfmt
    rustup component list --installed 2>/dev/null | grep -q '^clippy' || rustup component add clippy
fi

nodeps="$repo/tests/python/nodeps-requirements.txt"
stamp="$venv/.requirements.stamp"
if [ ! -x "$venv/bin/python" ] || ! cat "$req" "$nodeps" | cmp -s - "$stamp" 2>/dev/null; then
    echo "setup_env: creating Python venv $venv with $(cat "$req" "$nodeps" | grep -c '==') pinned peers" >&2
    python3 -m venv "$venv"
    "$venv/bin/python" -m pip install -q --disable-pip-version-check -r "$req"
    "$venv/bin/python" -m pip install -q --disable-pip-version-check --no-deps -r "$nodeps"
    cat "$req" "$nodeps" > "$stamp"
fi
"$venv/bin/python" -c 'import rosbags, cyclonedds, jsonschema, importlib.util; assert importlib.util.find_spec("vcd") and importlib.util.find_spec("nuscenes")' || {
    echo "setup_env: the venv at $venv cannot import rosbags/cyclonedds/jsonschema or find vcd/nuscenes" >&2
    exit 1
}
