#!/usr/bin/env python3
"""The recorder's CPU share of a live flight: `cbl sim serve` flown by
`cbl fly --source ros2:…` (tuned controller) for S seconds, the flying process's threads sampled
from /proc every 20 ms; prints the CPU time of each thread family and the recorder's share of
the process, and the recorder's CPU per frame. Then the same flight with the navigator's state
published on the graph (the default) and without (`--no-publish-state`), side by side: what
publishing costs the loop and the process. Run it inside a network namespace (bench.sh
does): DDS discovery must not leave the machine.

    bench-live-cpu.py CBL_BIN SECONDS
"""

import json
import os
import subprocess
import sys
import time
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
TICK = os.sysconf("SC_CLK_TCK")


def threads(pid: int) -> dict:
    """CPU seconds of each thread of `pid`, by thread id: (name, seconds)."""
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


def family(name: str) -> str:
    if name == "cbl-recorder":
        return "recorder (cbl-recorder)"
    if name == "cbl-state":
        return "state publisher (cbl-state)"
    if name == "cbl":
        return "loop: pilot + source (main thread)"
    return "DDS and ONNX Runtime threads"


def flight(cbl: str, seconds: float, extra: list):
    out = Path(os.environ.get("TMPDIR", "/tmp")) / f"live-cpu-{os.getpid()}.mcap"
    serve = subprocess.Popen(
        [cbl, "sim", "serve", "--corridor", "3", "--duration", str(seconds + 5)],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    fly = subprocess.Popen(
        [cbl, "fly", "--source", "ros2:/camera/image_raw/compressed", "--config",
         str(ROOT / "samples/configs/tuned.toml"), "--duration", str(seconds), "-o", str(out),
         "--json", *extra], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    last = {}
    while fly.poll() is None:
        seen = threads(fly.pid)
        if seen:
            last.update(seen)
        time.sleep(0.02)
    stdout, stderr = fly.communicate()
    serve.wait(timeout=30)
    out.unlink(missing_ok=True)
    if fly.returncode not in (0, 3):
        print(stderr, file=sys.stderr)
        raise SystemExit(1)
    loop = last.get(str(fly.pid), ("", 0.0))[1]
    return json.loads(stdout), last, loop


def main() -> int:
    cbl, seconds = sys.argv[1], float(sys.argv[2])
    summary, last, _ = flight(cbl, seconds, [])
    by_family = defaultdict(float)
    for name, cpu in last.values():
        by_family[family(name)] += cpu
    total = sum(by_family.values())
    recorder = by_family["recorder (cbl-recorder)"]
    frames = summary["frames"]
    print(f"live flight: {summary['duration_s']:.1f} s, {frames} frames recorded "
          f"({summary['file_bytes'] / 1e6:.1f} MB), {summary['processed']} processed, "
          f"{summary['dropped']} dropped; ending: {summary['ending']}")
    print(f"{'thread family':<38} {'CPU s':>7} {'share':>7}")
    for name, cpu in sorted(by_family.items(), key=lambda kv: -kv[1]):
        print(f"{name:<38} {cpu:7.2f} {cpu / total:7.1%}")
    print(f"{'whole process':<38} {total:7.2f} {total / summary['duration_s']:7.1%} of one core")
    print(f"recorder: {recorder / total:.1%} of the process's CPU, "
          f"{1e3 * recorder / max(frames, 1):.2f} ms CPU per frame, "
          f"{recorder / summary['duration_s']:.1%} of one core "
          f"(sampled every 20 ms, {1e3 / TICK:.0f} ms ticks)")
    # The state on the graph: on (the default) and off, the same flight again.
    print()
    print(f"{'navigator state':<16} {'frames':>6} {'processed':>9} {'loop ms/frame':>13} "
          f"{'process ms/frame':>16} {'state thread ms/frame':>21} {'published':>9}")
    rows = {}
    for label, extra in (("published", []), ("off", ["--no-publish-state"])):
        s, threads_seen, loop = flight(cbl, seconds, extra)
        total = sum(cpu for _, cpu in threads_seen.values())
        state = sum(cpu for name, cpu in threads_seen.values() if name == "cbl-state")
        n = max(s["frames"], 1)
        rows[label] = (1e3 * loop / n, 1e3 * total / n)
        published = (s.get("state_published") or {}).get("published", 0)
        print(f"{label:<16} {s['frames']:6d} {s['processed']:9d} {1e3 * loop / n:13.3f} "
              f"{1e3 * total / n:16.3f} {1e3 * state / n:21.3f} {published:9d}")
    on, off = rows["published"], rows["off"]
    print(f"publishing the state: loop {on[0] / off[0]:.3f}×, process {on[1] / off[1]:.3f}× "
          f"the CPU per frame without it")
    return 0


if __name__ == "__main__":
    sys.exit(main())
