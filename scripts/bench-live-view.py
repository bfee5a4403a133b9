#!/usr/bin/env python3
"""What the live Rerun view costs the flight loop: the same paced 30 fps simulator flight
(`cbl fly --realtime --time-mode measured`, v2 models) flown with the live view off, streaming
to a viewer (`rerun --serve-grpc --save` of the pinned rerun-sdk, on this machine) and
streaming to a viewer that is not there; R rounds, the three interleaved. For each: the loop's
CPU per frame (the main thread: simulator, pilot, recorder hand-off and the view's tap,
sampled from /proc every 20 ms), the pilot's measured time per processed frame (decode to
decision, from `cbl analyze`), the end-to-end latency p50 (it includes the simulated link's
delay), the frames processed, and the live view's own thread. Prints each against the run
without the view.

    bench-live-view.py CBL_BIN SECONDS ROUNDS
"""

import json
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
TICK = os.sysconf("SC_CLK_TCK")
RERUN = Path(__import__("rerun_cli").__file__).parent / "rerun"  # the binary, not its wrapper
ENV = dict(os.environ, CI="1", RERUN_ANALYTICS="0")


def threads(pid: int) -> dict:
    out = {}
    try:
        tids = os.listdir(f"/proc/{pid}/task")
    except FileNotFoundError:
        return out
    for tid in tids:
        try:
            stat = Path(f"/proc/{pid}/task/{tid}/stat").read_text()
        except (FileNotFoundError, ProcessLookupError):
            continue
        name = stat[stat.index("(") + 1:stat.rindex(")")]
        fields = stat[stat.rindex(")") + 2:].split()
        out[tid] = (name, (int(fields[11]) + int(fields[12])) / TICK)
    return out


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def fly(cbl: str, seconds: float, out: Path, extra: list) -> dict:
    args = [cbl, "fly", "--realtime", "--time-mode", "measured", "--duration", str(seconds),
            "--angle-model", str(ROOT / "samples/models/angle_v2.onnx"),
            "--distance-model", str(ROOT / "samples/models/distance_v2.onnx"),
            "--config", str(ROOT / "samples/configs/smooth.toml"), "--wind", "0.3",
            "--corridor", "5", "--corridor-family", "7", "--seed", "5",
            "-o", str(out), "--json", *extra]
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    main_tid = str(proc.pid)
    last = {}
    while proc.poll() is None:
        seen = threads(proc.pid)
        if seen:
            last.update(seen)
        time.sleep(0.02)
    stdout, stderr = proc.communicate()
    if proc.returncode not in (0, 3):
        raise SystemExit(f"cbl fly failed: {stderr}")
    summary = json.loads(stdout)
    analysis = json.loads(subprocess.run([cbl, "analyze", str(out), "--json"], check=True,
                                         capture_output=True, text=True).stdout)["flights"][0]
    latency = analysis["latency"]
    # The pilot's time per processed frame, decode to decision (means add up).
    pilot = sum(latency[s]["mean_ms"] for s in ("decode", "preprocess", "angle", "distance",
                                                "control") if s in latency)
    e2e = latency["end_to_end"]
    loop = last.get(main_tid, ("", 0.0))[1]
    view = sum(cpu for name, cpu in last.values() if name == "cbl-live-view")
    frames = summary["frames"]
    return {
        "frames": frames,
        "processed": summary["processed"],
        "loop_ms": 1e3 * loop / max(frames, 1),
        "view_ms": 1e3 * view / max(frames, 1),
        "pilot": pilot,
        "p50": e2e["p50_ms"],
        "p95": e2e["p95_ms"],
        "live": summary.get("live_view"),
    }


def main() -> int:
    cbl, seconds, rounds = sys.argv[1], float(sys.argv[2]), int(sys.argv[3])
    results = {"off": [], "viewer": [], "no viewer": []}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for r in range(rounds):
            for way in results:
                extra = []
                viewer = None
                if way == "viewer":
                    port = free_port()
                    viewer = subprocess.Popen(
                        [RERUN, "--serve-grpc", "--bind", "127.0.0.1", "--port", str(port),
                         "--save", str(tmp / f"got{r}.rrd")],
                        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=ENV)
                    time.sleep(2.0)
                    extra = ["--rerun-connect", f"rerun+http://127.0.0.1:{port}/proxy"]
                elif way == "no viewer":
                    extra = ["--rerun-connect", f"rerun+http://127.0.0.1:{free_port()}/proxy"]
                try:
                    results[way].append(fly(cbl, seconds, tmp / f"{way}-{r}.mcap", extra))
                finally:
                    if viewer:
                        viewer.terminate()
                        viewer.wait(timeout=20)
    base = results["off"]
    med = lambda rows, key: statistics.median(row[key] for row in rows)  # noqa: E731
    print(f"paced 30 fps flight, {seconds:.0f} s, v2 models, {rounds} rounds interleaved "
          f"(medians)")
    print(f"{'live view':<11} {'frames':>6} {'processed':>9} {'loop CPU ms/frame':>17} "
          f"{'× off':>6} {'pilot ms/frame':>14} {'× off':>6} {'e2e p50 ms':>10} "
          f"{'view CPU ms/frame':>17} {'dropped for viewer':>18}")
    for way, rows in results.items():
        dropped = "-" if way == "off" else str(max(row["live"]["dropped"] for row in rows))
        print(f"{way:<11} {med(rows, 'frames'):6.0f} {med(rows, 'processed'):9.0f} "
              f"{med(rows, 'loop_ms'):17.3f} {med(rows, 'loop_ms') / med(base, 'loop_ms'):6.3f} "
              f"{med(rows, 'pilot'):14.3f} {med(rows, 'pilot') / med(base, 'pilot'):6.3f} "
              f"{med(rows, 'p50'):10.2f} {med(rows, 'view_ms'):17.3f} {dropped:>18}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
