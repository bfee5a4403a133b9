#!/usr/bin/env bash
# The test command (README): set up, build once in release, run every test.
#   1. scripts/setup.sh          Python interop tools into .venv
#   2. cargo test --release      unit, crash-safety and end-to-end tests of the cbl binary
#   3. pytest tests/interop      our files read by mcap, mcap-ros2-support and rerun
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
"$root/scripts/setup.sh"
target="${CARGO_TARGET_DIR:-$root/target}"

cargo build --release --workspace --all-targets
cargo test --release --workspace
CBL_BIN="$target/release/cbl" "$root/.venv/bin/python" -m pytest tests/interop -q
