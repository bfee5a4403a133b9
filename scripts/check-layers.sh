#!/usr/bin/env bash
# Checks the layer rules of ARCHITECTURE.md with `cargo metadata` and `cargo tree` (no build):
#   flightlog depends on no workspace crate; recorder on flightlog alone (embeddable without
#   ONNX Runtime or the simulator); replay never on analysis or timeline; analysis and timeline
#   never on sim, pilot or flightloop; polars only in analysis, batch and mining (tables), the Rerun
#   SDK (re_sdk) only in timeline; ort only
#   in pilot; ros2-client (DDS) only in ros2link, which nothing but the cbl binary depends on;
#   exact-onnx on no workspace crate and not on ort.
# cbl without default features (the recorder and pilot alone) depends on neither polars nor rerun.
# And the rules of the command line (src/): a command module (src/commands/*.rs) never imports
# another (no `crate::commands`, no top-level `use super::`); what they share is src/shared/; and
# people's output goes through the terminal escaping of src/shared/terminal.rs (no println!,
# eprintln!, print!, eprint! or stdout() outside src/shared/terminal.rs and output.rs).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
fail=0
# The crate rules, gathered and then checked at once against one `cargo metadata` (the resolved
# graph of the workspace for this host; a `cargo tree` per rule took 19 s).
rules="$(mktemp)"
meta="$(mktemp)"
trap 'rm -f "$rules" "$meta"' EXIT
forbid() { # crate, forbidden dependency, reason, [all: transitive, else direct]
  printf '%s\t%s\t%s\t%s\n' "$1" "$2" "$3" "${4:-}" >> "$rules"
}
for crate in pilot sim recorder flightloop replay analysis timeline; do forbid flightlog "$crate" "flightlog depends on no workspace crate"; done
for crate in flightlog pilot sim recorder flightloop replay analysis timeline ort; do forbid exact-onnx "$crate" "the exact engine stands alone: it depends on no workspace crate and not on ONNX Runtime" all; done
for dep in pilot sim flightloop ort polars re_sdk; do forbid recorder "$dep" "the recorder library needs flightlog alone" all; done
for dep in analysis timeline polars re_sdk; do forbid replay "$dep" "replay does not analyse" all; done
for crate in analysis timeline; do
  for dep in sim pilot flightloop replay ort; do forbid "$crate" "$dep" "analysis reads flight logs, it does not fly" all; done
done
for crate in flightlog pilot sim recorder flightloop replay timeline cbl; do forbid "$crate" polars "polars only in analysis, batch and mining"; done
for crate in flightlog pilot sim recorder flightloop replay analysis cbl; do forbid "$crate" re_sdk "the Rerun SDK only in timeline"; done
for crate in flightlog sim recorder flightloop replay analysis timeline; do forbid "$crate" ort "ort only in pilot"; done
for crate in flightlog pilot sim recorder flightloop replay analysis timeline cbl; do
  forbid "$crate" ros2-client "ros2-client only in ros2link"
done
for crate in flightlog pilot sim recorder flightloop replay analysis timeline fuzz; do
  forbid "$crate" ros2link "only the cbl binary goes on the ROS 2 wire" all
done
host="$(rustc -vV | sed -n 's/^host: //p')"
cargo metadata --offline --format-version 1 --filter-platform "$host" > "$meta"
python3 - "$meta" "$rules" <<'EOF' || fail=1
import json, sys

meta = json.load(open(sys.argv[1]))
names = {p["id"]: p["name"] for p in meta["packages"]}
members = {names[i]: i for i in meta["workspace_members"]}
normal = {  # package id -> ids of its normal (not build, not dev) dependencies
    n["id"]: [d["pkg"] for d in n["deps"] if any(k["kind"] is None for k in d["dep_kinds"])]
    for n in meta["resolve"]["nodes"]
}


def deps(crate, transitive):
    seen, todo = set(), list(normal[members[crate]])
    while todo:
        pkg = todo.pop()
        if pkg not in seen:
            seen.add(pkg)
            if transitive:
                todo.extend(normal[pkg])
    return {names[p] for p in seen}


broken = 0
for line in open(sys.argv[2]):
    crate, dep, reason, scope = line.rstrip("\n").split("\t")
    if dep in deps(crate, scope == "all"):
        print(f"layer rule broken: {crate} depends on {dep} ({reason})", file=sys.stderr)
        broken = 1
sys.exit(broken)
EOF
if cargo tree --offline -q -p cbl --no-default-features -e normal --prefix none | awk '{print $1}' \
  | grep -qxE 'polars|polars-core|re_sdk|arrow'; then
  echo "layer rule broken: cbl --no-default-features depends on polars or rerun" >&2
  fail=1
fi
# The command line.
if grep -nE 'crate::commands|^use super::|super::super::' src/commands/*.rs >&2; then
  echo "layer rule broken: a command module imports another (share it through src/shared/)" >&2
  fail=1
fi
if grep -nE '\b(e?println|e?print)!|std::io::stdout|std::io::stderr' src/commands/*.rs \
  $(ls src/shared/*.rs | grep -vE '/(terminal|output)\.rs$') >&2; then
  echo "layer rule broken: print for people with outln!/errln! (src/shared/terminal.rs), which escape untrusted text" >&2
  fail=1
fi
if [[ $fail -eq 0 ]]; then echo "layer rules hold"; fi
exit $fail
