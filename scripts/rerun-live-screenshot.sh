#!/usr/bin/env bash
# A screenshot of Rerun's own viewer in the middle of a live flight: a headless viewer (Mesa's
# software Vulkan) receives `cbl fly --realtime --rerun-connect` and is photographed AT seconds
# into the flight: scripts/rerun-live-screenshot.sh OUT.png [AT] [WIDTHxHEIGHT]
# Needs scripts/setup.sh, a release build, and once, as root:
#   apt-get install -y --no-install-recommends mesa-vulkan-drivers libvulkan1
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
out="$(realpath -m "$1")"; at="${2:-15}"; size="${3:-1600x1000}"
py="$root/.venv/bin/python"
cbl="${CARGO_TARGET_DIR:-$root/target}/release/cbl"
viewer="$("$py" -c 'import rerun_cli, os; print(os.path.join(os.path.dirname(rerun_cli.__file__), "rerun"))' 2>/dev/null \
  || "$py" -c 'import rerun_sdk, os; print(os.path.join(os.path.dirname(rerun_sdk.__file__), "rerun_cli", "rerun"))')"
port="$("$py" -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')"
work="$(mktemp -d)"
XDG_DATA_HOME="$work" CI=1 WGPU_BACKEND=vulkan RUST_LOG=warn "$viewer" --headless --window-size "$size" \
  --bind 127.0.0.1 --port "$port" > "$work/viewer.log" 2>&1 &
viewer_pid=$!
trap 'kill $viewer_pid 2>/dev/null || true; rm -rf "$work"' EXIT
"$py" - "$port" <<'PY'
import socket, sys, time
deadline = time.time() + 120
while socket.socket().connect_ex(("127.0.0.1", int(sys.argv[1]))) != 0:
    if time.time() > deadline:
        sys.exit("the headless viewer did not start")
    time.sleep(0.5)
PY
"$cbl" fly --realtime --duration $((at + 10)) --wind 0.3 --corridor 5 --corridor-family 7 --seed 5 \
  --angle-model "$root/samples/models/angle_v2.onnx" --distance-model "$root/samples/models/distance_v2.onnx" \
  --config "$root/samples/configs/smooth.toml" \
  --rerun-connect "rerun+http://127.0.0.1:$port/proxy" -o "$work/live.mcap" > "$work/fly.out" &
fly_pid=$!
"$py" - "$port" "$out" "$at" <<'PY'
import sys, time
from rerun.experimental import ViewerClient
port, out, at = sys.argv[1], sys.argv[2], float(sys.argv[3])
start = time.time()
client = None
while client is None:
    try:
        client = ViewerClient.connect(f"rerun+http://127.0.0.1:{port}/proxy")
    except Exception:
        if time.time() - start > 60:
            raise
        time.sleep(0.5)
time.sleep(max(0.0, at - (time.time() - start)))
client.save_screenshot(out)
print(f"{out}: {time.time() - start:.1f} s into the flight")
PY
wait "$fly_pid"
cat "$work/fly.out"
