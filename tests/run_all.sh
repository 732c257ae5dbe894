#!/bin/sh
# The whole test suite, as the README gives it: sets up the Python peers, then runs every test of the
# workspace inside a private network namespace (launch_scripts/netns.sh), so DDS tests can run and no
# DDS packet reaches a real network. Extra arguments go to `cargo test` (e.g. `-p rsu_msgs`).
set -eu
repo="$(cd "$(dirname "$0")/.." && pwd)"
cd "$repo"
tests/setup_env.sh
# The namespace has no network: fetch every crate the tests need (dev-dependencies too) first, so
# a fresh machine with an empty cargo cache runs this command alone.
cargo fetch --locked
export RSU_PYTHON="$repo/.venv/bin/python"
exec launch_scripts/netns.sh cargo test --workspace --offline "$@"
