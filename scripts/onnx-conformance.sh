#!/usr/bin/env bash
# The exact engine against ONNX's own backend test suite (the pinned onnx wheel's node cases and
# light model-zoo networks; tests/onnx-backend/generate.py writes them out).
#   scripts/onnx-conformance.sh           regenerates exact-onnx/CONFORMANCE.md (the report per
#                                         operator and per network) and exact-onnx/conformance.json
#   scripts/onnx-conformance.sh --check   fails when a fresh run differs from the committed report
# tests/interop/test_onnx_backend.py runs the same, and the cases again under emulated CPUs.
# Needs scripts/setup.sh (the .venv with onnx) and the release build of the workspace's examples.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
target="${CARGO_TARGET_DIR:-$root/target}"
runner="$target/release/examples/onnx_backend"
[[ -x "$runner" ]] || cargo build --release --workspace --all-targets
cases="$(mktemp -d)"
trap 'rm -rf "$cases"' EXIT
"$root/.venv/bin/python" "$root/tests/onnx-backend/generate.py" "$cases/data"
status=0
"$runner" "$cases/data" --markdown "$cases/CONFORMANCE.md" --json "$cases/cases.json" || status=$?
# The committed summary: each case's status and digest (times and errors left out).
"$root/.venv/bin/python" - "$cases/cases.json" "$cases/conformance.json" <<'PY'
import json, sys
cases = json.load(open(sys.argv[1]))
summary = {c["name"]: {"status": c["status"], "digest": c.get("digest", "")} for c in cases}
json.dump(summary, open(sys.argv[2], "w"), indent=0, sort_keys=True)
open(sys.argv[2], "a").write("\n")
PY
if [[ "${1:-}" == --check ]]; then
  diff -u "$root/exact-onnx/CONFORMANCE.md" "$cases/CONFORMANCE.md"
  diff -u "$root/exact-onnx/conformance.json" "$cases/conformance.json" > /dev/null \
    || { echo "onnx-conformance: exact-onnx/conformance.json differs from a fresh run" >&2; exit 1; }
  echo "onnx-conformance: the committed report holds" >&2
else
  cp "$cases/CONFORMANCE.md" "$cases/conformance.json" "$root/exact-onnx/"
  echo "onnx-conformance: wrote exact-onnx/CONFORMANCE.md and exact-onnx/conformance.json" >&2
fi
exit "$status"
