#!/usr/bin/env python3
"""The wire from cameras of two other DDS vendors to `cbl fly`, side by side: Eclipse Cyclone
DDS (tests/interop/ros2_peer.py and driver_peer.py, PyPI cyclonedds) and eProsima Fast DDS
(tests/interop/fastdds/fastdds_peer.cpp, Debian's 2.9, built here with g++), each publishing
N frames at 30 Hz best effort to `cbl fly --source ros2:…` flying them with its models, at three
sizes: a 320×180 JPEG CompressedImage, raw bgr8 Images of 640×360 (691 kB) and 960×720 (2 MB);
and the Fast DDS JPEG and 640×360 cameras again on a secured graph (SROS2: an enclave of a
`cbl security` keystore on each side, sros2's default governance, every payload encrypted), so
that secured and unsecured are measured side by side.

For every frame `cbl` recorded: the camera's stamp (taken just before it was written) to the
moment DDS handed it to cbl (its log time in the flight), and how many of those published were
taken. Run inside a network namespace (as scripts/bench.sh does): DDS stays on its loopback.

    ip netns exec NS python3 scripts/bench-wire-vendors.py target/release/cbl [FRAMES]
"""

import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PEERS = ROOT / "tests" / "interop"


def quantile(values, q):
    values = sorted(values)
    return values[min(len(values) - 1, int(q * (len(values) - 1) + 0.5))]


def latencies(flight: Path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    out = []
    with open(flight, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, _, message, decoded in reader.iter_decoded_messages(
                topics=["/camera/image/compressed"]):
            stamp = decoded.header.stamp.sec * 10**9 + decoded.header.stamp.nanosec
            out.append((message.log_time - stamp) / 1e6)
    return out


def run(cbl, peer_cmd, source, vehicle, work, env, fly_extra=()):
    out = work / "flight.mcap"
    out.unlink(missing_ok=True)
    pilot = subprocess.Popen(
        [cbl, "fly", "--source", source, "--vehicle", vehicle, "--wait", "30", "--duration", "120",
         "--no-publish-state", "-o", str(out), "--json", *fly_extra],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    peer = subprocess.run(peer_cmd, capture_output=True, text=True, timeout=300, env=env)
    stdout, stderr = pilot.communicate(timeout=120)
    if peer.returncode != 0 or not stdout.strip():
        raise SystemExit(f"bench-wire-vendors: {peer_cmd[0]} failed:\n{peer.stderr}\n{stderr}")
    published = json.loads(peer.stdout)["published"]
    published = published if isinstance(published, int) else len(published)
    return published, latencies(out), json.loads(stdout)["processed"]


def in_own_namespace() -> bool:
    """Whether this process runs in a named network namespace (`ip netns exec`)."""
    named = subprocess.run(["ip", "netns", "identify", str(os.getpid())],
                           capture_output=True, text=True)
    return named.returncode == 0 and named.stdout.strip() != ""


def main() -> int:
    if not in_own_namespace():
        print("bench-wire-vendors: run it inside a network namespace (`ip netns exec NS …`, as "
              "scripts/bench.sh does): DDS discovery must not leave the machine", file=sys.stderr)
        return 1
    cbl = sys.argv[1] if len(sys.argv) > 1 else str(ROOT / "target" / "release" / "cbl")
    frames = int(sys.argv[2]) if len(sys.argv) > 2 else 300
    py = sys.executable
    env = {k: v for k, v in os.environ.items() if k not in ("ROS_DOMAIN_ID", "RMW_IMPLEMENTATION")}
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        fastdds = work / "fastdds_peer"
        if shutil.which("g++") and Path("/usr/include/fastdds").exists():
            subprocess.run(["g++", "-std=c++17", "-O2", str(PEERS / "fastdds" / "fastdds_peer.cpp"),
                            "-o", str(fastdds), "-lfastrtps", "-lfastcdr"], check=True)
        else:
            fastdds = None
            print("bench-wire-vendors: no libfastrtps-dev/g++: Fast DDS left out", file=sys.stderr)
        from PIL import Image
        images = {}
        for w, h in ((320, 180), (640, 360), (960, 720)):
            jpg = work / f"f{w}.jpg"
            subprocess.run([cbl, "sim", "frame", "--width", str(w), "--height", str(h), "--y",
                            "0.2", "-o", str(jpg)], check=True, capture_output=True)
            image = Image.open(jpg).convert("RGB")
            r, g, b = image.split()
            bgr = work / f"f{w}.bgr"
            bgr.write_bytes(Image.merge("RGB", (b, g, r)).tobytes())
            images[w] = (jpg, bgr, w, h)
        cases = []
        jpg, _, _, _ = images[320]
        common = ["--frames", str(frames), "--fps", "30", "--listen", "5"]
        cases.append(("Cyclone DDS", "320×180 JPEG", "ros2:/camera/image_raw/compressed",
                      "generic", [py, str(PEERS / "ros2_peer.py"), str(jpg), *common,
                                  "--best-effort"]))
        if fastdds:
            cases.append(("Fast DDS", "320×180 JPEG", "ros2:/camera/image_raw/compressed",
                          "generic", [str(fastdds), "--image", str(jpg), *common,
                                      "--best-effort"]))
            ks = work / "keystore"
            for args in (["create-keystore", ks], ["create-enclave", ks, "/cbl/fly"],
                         ["create-enclave", ks, "/camera"]):
                subprocess.run([cbl, "security", *map(str, args)], check=True,
                               capture_output=True)
            cases.append(("Fast DDS", "320×180 JPEG, SROS2", "ros2:/camera/image_raw/compressed",
                          "generic", [str(fastdds), "--image", str(jpg), *common,
                                      "--best-effort", "--security", str(ks / "enclaves/camera")],
                          ["--keystore", str(ks), "--enclave", "/cbl/fly"]))
        for w in (640, 960):
            jpg, bgr, w, h = images[w]
            cases.append(("Cyclone DDS", f"{w}×{h} bgr8", "ros2", "tello",
                          [py, str(PEERS / "driver_peer.py"), "--vehicle", "tello", str(jpg),
                           *common, "--best-effort"]))
            if fastdds:
                cases.append(("Fast DDS", f"{w}×{h} bgr8", "ros2", "tello",
                              [str(fastdds), "--vehicle", "tello", "--image", str(bgr), "--raw",
                               str(w), str(h), *common, "--best-effort"]))
                if w == 640:
                    # Fragmented and encrypted (each fragment on its own).
                    cases.append(("Fast DDS", f"{w}×{h} bgr8, SROS2", "ros2", "tello",
                                  [str(fastdds), "--vehicle", "tello", "--image", str(bgr),
                                   "--raw", str(w), str(h), *common, "--best-effort",
                                   "--security", str(ks / "enclaves/camera")],
                                  ["--keystore", str(ks), "--enclave", "/cbl/fly"]))
        print(f"{frames} frames at 30 Hz to cbl fly (RustDDS, best effort); stamp → taken, ms")
        print(f"{'camera':12} {'frame':20} {'taken':>10} {'processed':>9} "
              f"{'p50':>7} {'p95':>7} {'max':>7}")
        for vendor, frame, source, vehicle, cmd, *fly_extra in cases:
            published, lat, processed = run(cbl, cmd, source, vehicle, work, env,
                                            *fly_extra)
            print(f"{vendor:12} {frame:20} {len(lat):>4} of {published:<3} {processed:>9} "
                  f"{statistics.median(lat):7.2f} {quantile(lat, 0.95):7.2f} {max(lat):7.2f}",
                  flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
