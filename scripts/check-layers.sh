#!/usr/bin/env bash
# Checks the layer rules of ARCHITECTURE.md with `cargo tree` (no build needed):
#   flightlog depends on no workspace crate; analysis never on sim;
#   polars only in analysis, rerun only in timeline; ort only in pilot.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
fail=0
# Direct normal dependencies of a crate; with "all", every transitive one.
deps() {
  local depth=(--depth 1)
  [[ "${2:-}" == all ]] && depth=()
  cargo tree --offline -q -p "$1" -e normal --prefix none "${depth[@]}" | awk '{print $1}' | sort -u
}
forbid() { # crate, forbidden dependency, reason, [all]
  if deps "$1" "${4:-}" | grep -qx "$2"; then echo "layer rule broken: $1 depends on $2 ($3)" >&2; fail=1; fi
}
for crate in pilot sim recorder replay analysis timeline; do forbid flightlog "$crate" "flightlog depends on no workspace crate"; done
forbid analysis sim "analysis never depends on sim" all
forbid timeline sim "timeline never depends on sim" all
for crate in flightlog pilot sim recorder replay timeline cbl; do forbid "$crate" polars "polars only in analysis"; done
for crate in flightlog pilot sim recorder replay analysis cbl; do forbid "$crate" rerun "rerun only in timeline"; done
for crate in flightlog sim recorder analysis timeline; do forbid "$crate" ort "ort only in pilot"; done
if [[ $fail -eq 0 ]]; then echo "layer rules hold"; fi
exit $fail
