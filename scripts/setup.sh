#!/usr/bin/env bash
# Sets up what cbl's tests and demo need beyond cargo, inside the clone:
#   .venv/   Python tools we did not write (mcap, mcap-ros2-support, rerun-sdk), for interop checks.
# Idempotent: a second run only checks. Needs python3 with venv and pip, and PyPI.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv="$root/.venv"
requirements="$root/tests/interop/requirements.txt"
stamp="$venv/.requirements.sha256"

want="$(sha256sum "$requirements" | cut -d' ' -f1)"
if [[ ! -x "$venv/bin/python" ]]; then
  echo "setup: creating $venv" >&2
  python3 -m venv "$venv"
fi
if [[ "$(cat "$stamp" 2>/dev/null)" != "$want" ]]; then
  echo "setup: installing Python interop tools (tests/interop/requirements.txt)" >&2
  "$venv/bin/python" -m pip install --quiet --disable-pip-version-check -r "$requirements"
  echo "$want" > "$stamp"
fi
