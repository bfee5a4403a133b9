#!/usr/bin/env bash
# Screenshots of a Rerun recording in Rerun's own viewer, headless, on Mesa's software Vulkan
# (lavapipe): scripts/rerun-screenshot.sh IN.rrd OUT.png [WIDTHxHEIGHT]
# Needs scripts/setup.sh (the pinned rerun-sdk in .venv) and, once, as root:
#   apt-get install -y --no-install-recommends mesa-vulkan-drivers libvulkan1
# The viewer plays the recording back after loading; shots are taken 4 s apart until two in a
# row are identical (about 20 s each on 2 cores).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
in="$(realpath "$1")"; out="$(realpath -m "$2")"; size="${3:-1600x1000}"
py="$root/.venv/bin/python"
viewer="$("$py" -c 'import rerun_cli, os; print(os.path.join(os.path.dirname(rerun_cli.__file__), "rerun"))' 2>/dev/null \
  || "$py" -c 'import rerun_sdk, os; print(os.path.join(os.path.dirname(rerun_sdk.__file__), "rerun_cli", "rerun"))')"
port="$("$py" -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')"
XDG_DATA_HOME="$(mktemp -d)" CI=1 WGPU_BACKEND=vulkan RUST_LOG=warn "$viewer" "$in" --headless --window-size "$size" \
  --bind 127.0.0.1 --port "$port" > /tmp/rerun-viewer.log 2>&1 &
pid=$!
trap 'kill $pid 2>/dev/null || true' EXIT
"$py" - "$port" "$out" <<'PY'
import hashlib, sys, time
from rerun.experimental import ViewerClient
port, out = sys.argv[1], sys.argv[2]
deadline = time.time() + 240
client = None
while client is None:
    try:
        client = ViewerClient.connect(f"rerun+http://127.0.0.1:{port}/proxy")
    except Exception:
        if time.time() > deadline:
            raise
        time.sleep(1)
last = None
while True:
    client.save_screenshot(out)
    digest = hashlib.sha256(open(out, "rb").read()).hexdigest()
    if digest == last or time.time() > deadline:
        break
    last = digest
    time.sleep(4)
print(out)
PY
