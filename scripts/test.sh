#!/usr/bin/env bash
# The test command (README): set up, build once in release, run every test.
#   1. scripts/setup.sh          Python interop tools into .venv
#   2. cargo test --release      unit, crash-safety and end-to-end tests of the cbl binary
#   3. pytest tests/interop      our files read by mcap, mcap-ros2-support and rerun; the HTML
#                                report rendered by headless Chromium (Debian's chromium); the
#                                determinism contract under emulated CPUs (Debian's qemu-user);
#                                two workers (pytest-xdist), the slowest tests first
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
"$root/scripts/setup.sh"
# Headless Chromium for the report test (Debian's package; needs root and the Debian mirror).
if ! command -v chromium > /dev/null; then
  echo "test: installing chromium (Debian) for the HTML report test" >&2
  if [[ $(id -u) -eq 0 ]]; then
    apt-get install -y --no-install-recommends chromium > /dev/null \
      || { apt-get update > /dev/null && apt-get install -y --no-install-recommends chromium > /dev/null; }
  else
    echo "test: not root; install chromium yourself (apt-get install chromium)" >&2
  fi
fi
# iproute2 for the live ROS 2 tests: each makes its own network namespace so DDS discovery
# cannot leave the machine (tests/cli/ros2.rs; they need root).
if ! command -v ip > /dev/null && [[ $(id -u) -eq 0 ]]; then
  echo "test: installing iproute2 (Debian) for the ROS 2 tests' network namespaces" >&2
  apt-get install -y --no-install-recommends iproute2 > /dev/null \
    || { apt-get update > /dev/null && apt-get install -y --no-install-recommends iproute2 > /dev/null; }
fi
# nftables for the lossy-link tests (tests/interop/test_ros2_peer.py drops datagrams at random,
# or all of them for a partition, inside the test's own network namespace).
if ! command -v nft > /dev/null && [[ $(id -u) -eq 0 ]]; then
  echo "test: installing nftables (Debian) for the lossy-link tests" >&2
  apt-get install -y --no-install-recommends nftables > /dev/null \
    || { apt-get update > /dev/null && apt-get install -y --no-install-recommends nftables > /dev/null; }
fi
# libfaketime for the expired-certificate test (tests/interop/test_sros2.py): a keystore made,
# and a Fast DDS camera run, on a clock set in the past.
if ! command -v faketime > /dev/null && [[ $(id -u) -eq 0 ]]; then
  echo "test: installing faketime (Debian) for the expired-certificate test" >&2
  apt-get install -y --no-install-recommends faketime > /dev/null \
    || { apt-get update > /dev/null && apt-get install -y --no-install-recommends faketime > /dev/null; }
fi
# Fast DDS (ROS 2's default middleware) for tests/interop/test_fastdds.py: the peer is built
# there from tests/interop/fastdds/fastdds_peer.cpp with g++ against Debian's libfastrtps-dev.
if [[ ! -f /usr/include/fastdds/dds/topic/TopicDataType.hpp ]] && [[ $(id -u) -eq 0 ]]; then
  echo "test: installing Fast DDS (Debian's libfastrtps-dev) for the Fast DDS peer" >&2
  fastdds=(libfastrtps-dev libfastcdr-dev g++)
  apt-get install -y --no-install-recommends "${fastdds[@]}" > /dev/null \
    || { apt-get update > /dev/null && apt-get install -y --no-install-recommends "${fastdds[@]}" > /dev/null; }
fi
# Emulated CPUs for the determinism contract (tests/interop/test_emulated_cpus.py): qemu-user's
# qemu-x86_64 runs the binary as an SSE-only CPU (-cpu Nehalem) and as AVX2 + FMA without
# AVX-512 (-cpu Haswell). Debian's package; root installs it.
if ! command -v qemu-x86_64 > /dev/null && [[ $(id -u) -eq 0 ]]; then
  echo "test: installing qemu-user (Debian) for the emulated-CPU tests" >&2
  apt-get install -y --no-install-recommends qemu-user > /dev/null \
    || { apt-get update > /dev/null && apt-get install -y --no-install-recommends qemu-user > /dev/null; }
fi
# A one-node Slurm for the batch-run test (tests/interop/test_slurm.py starts it inside a
# network namespace of its own; root needed).
if ! command -v slurmctld > /dev/null && [[ $(id -u) -eq 0 ]]; then
  echo "test: installing Slurm and munge (Debian) for the batch-run test" >&2
  slurm=(slurmctld slurmd slurm-client munge)
  apt-get install -y --no-install-recommends "${slurm[@]}" > /dev/null \
    || { apt-get update > /dev/null && apt-get install -y --no-install-recommends "${slurm[@]}" > /dev/null; }
fi
# Foxglove's own TypeScript decoders for tests/interop/test_foxglove.py: the versions pinned in
# tests/interop/foxglove/package-lock.json, from the npm registry (Node.js is on the machine).
if [[ ! -d "$root/tests/interop/foxglove/node_modules" ]]; then
  echo "test: installing Foxglove's decoders (npm ci in tests/interop/foxglove)" >&2
  (cd "$root/tests/interop/foxglove" && npm ci --no-audit --no-fund > /dev/null)
fi
target="${CARGO_TARGET_DIR:-$root/target}"

cargo build --release --workspace --all-targets
cargo test --release --workspace
# The interop tests run a copy of the binary: the demo's test builds cbl again (its first part
# without default features) in the same target directory while the other tests run.
tested="$(mktemp -d)"
trap 'rm -rf "$tested"' EXIT
cp "$target/release/cbl" "$tested/cbl"
CBL_BIN="$tested/cbl" "$root/.venv/bin/python" -m pytest tests/interop -q -n 2 --dist worksteal \
  --durations=20
