#!/usr/bin/env bash
# Sets up what cbl's tests and demo need beyond cargo: cmake and nasm (Debian packages, to build
# libjpeg-turbo), libssl-dev and pkg-config (the keystore crate), and inside the clone:
#   .venv/   Python tools we did not write (mcap, mcap-ros2-support, rerun-sdk, onnx), for
#            interop checks and test fixtures
#   .ort/    the ONNX Runtime library (libonnxruntime.so) from the onnxruntime wheel on PyPI,
#            at the version matching ort's API level; the cbl binary finds it here by itself
# Idempotent: a second run only checks. Needs python3 with venv and pip, and PyPI.
# `scripts/setup.sh --build-tools` stops after those (what `cargo build` needs), so
# the demo can build while the Python tools install.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv="$root/.venv"

# Build tools of the simulator's JPEG encoder: libjpeg-turbo is compiled from the sources the
# turbojpeg crate bundles, with cmake, and nasm for its SIMD code (without nasm it builds its
# portable code: the same bytes, about 5x slower). Debian packages; root installs them.
missing=()
for tool in cmake nasm; do command -v "$tool" > /dev/null || missing+=("$tool"); done
if ((${#missing[@]})); then
  if [[ $(id -u) -eq 0 ]] && command -v apt-get > /dev/null; then
    echo "setup: installing ${missing[*]} (Debian) to build libjpeg-turbo" >&2
    apt-get install -y --no-install-recommends "${missing[@]}" > /dev/null \
      || { apt-get update > /dev/null && apt-get install -y --no-install-recommends "${missing[@]}" > /dev/null; }
  else
    echo "setup: ${missing[*]} missing: install them (the build compiles libjpeg-turbo with cmake, and nasm for its SIMD code)" >&2
    command -v cmake > /dev/null || exit 1
  fi
fi
# OpenSSL's headers for the keystore crate (`cbl security`: keys, certificates, S/MIME through
# the system's OpenSSL, found with pkg-config). Debian packages; root installs them.
if ! { command -v pkg-config > /dev/null && pkg-config --exists openssl; }; then
  if [[ $(id -u) -eq 0 ]] && command -v apt-get > /dev/null; then
    echo "setup: installing libssl-dev and pkg-config (Debian) for cbl security" >&2
    apt-get install -y --no-install-recommends libssl-dev pkg-config > /dev/null \
      || { apt-get update > /dev/null && apt-get install -y --no-install-recommends libssl-dev pkg-config > /dev/null; }
  else
    echo "setup: OpenSSL's headers missing: install libssl-dev and pkg-config" >&2
    exit 1
  fi
fi
if [[ "${1:-}" == --build-tools ]]; then exit 0; fi
requirements="$root/tests/interop/requirements.txt"
stamp="$venv/.requirements.sha256"

want="$(sha256sum "$requirements" | cut -d' ' -f1)"
if [[ ! -x "$venv/bin/python" ]]; then
  echo "setup: creating $venv" >&2
  # At its real path (.venv may be a link, as in .ci/run): the scripts' #! lines name it.
  python3 -m venv "$(realpath -m "$venv")"
fi
if [[ "$(cat "$stamp" 2>/dev/null)" != "$want" ]]; then
  echo "setup: installing Python interop tools (tests/interop/requirements.txt)" >&2
  "$venv/bin/python" -m pip install --quiet --disable-pip-version-check -r "$requirements"
  echo "$want" > "$stamp"
fi

# ONNX Runtime: ort 2.0.0-rc.15 is built for API level 31, so onnxruntime 1.31.x.
ort_version="1.31.1"
ort_lib_dir="$root/.ort/lib"
if [[ ! -f "$ort_lib_dir/libonnxruntime.so.$ort_version" ]]; then
  echo "setup: fetching onnxruntime==$ort_version from PyPI into .ort/" >&2
  wheel_dir="$(mktemp -d)"
  trap 'rm -rf "$wheel_dir"' EXIT
  "$venv/bin/python" -m pip download --quiet --disable-pip-version-check --no-deps \
    --only-binary=:all: "onnxruntime==$ort_version" -d "$wheel_dir"
  mkdir -p "$ort_lib_dir"
  "$venv/bin/python" - "$wheel_dir" "$ort_lib_dir" <<'PY'
import pathlib, sys, zipfile
wheel = next(pathlib.Path(sys.argv[1]).glob("onnxruntime-*.whl"))
out = pathlib.Path(sys.argv[2])
with zipfile.ZipFile(wheel) as z:
    libs = [n for n in z.namelist() if "/capi/libonnxruntime.so" in n]
    if not libs:
        sys.exit(f"{wheel.name}: no libonnxruntime.so inside")
    for name in libs:
        (out / pathlib.Path(name).name).write_bytes(z.read(name))
PY
  ln -sf "libonnxruntime.so.$ort_version" "$ort_lib_dir/libonnxruntime.so"
fi
