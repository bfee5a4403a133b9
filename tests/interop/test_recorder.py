"""cbl fly against tools we did not write (issue 6).

* a ROS 2 bag written by the Python mcap-ros2-support writer (not by cbl) is replayed open loop
  through `cbl fly --source bag:...`, for sensor_msgs/msg/CompressedImage and
  sensor_msgs/msg/Image topics;
* a simulated flight recorded by `cbl fly` decodes in full with the Python decoder.
"""

import json
import os
from collections import Counter
from pathlib import Path

import numpy as np
from mcap_ros2.writer import Writer
from PIL import Image

from conftest import ROOT, run_cbl
from test_flightlog import python_messages

FIXTURES = ROOT / "pilot" / "tests" / "fixtures"
MODELS = ["--angle-model", FIXTURES / "angle_tiny.onnx", "--distance-model", FIXTURES / "distance_tiny.onnx"]

SEP = "=" * 80
HEADER_DEFS = (
    f"{SEP}\nMSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n"
    f"{SEP}\nMSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
)
COMPRESSED = "std_msgs/Header header\nstring format\nuint8[] data\n" + HEADER_DEFS
RAW = (
    "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\n"
    "uint32 step\nuint8[] data\n" + HEADER_DEFS
)
FRAMES = 24
T0 = 1_700_000_000_000_000_000
PERIOD = 33_333_333


def render_frames(cbl_bin, tmp_path):
    paths = []
    for i in range(FRAMES):
        path = tmp_path / f"f{i:02}.jpg"
        run_cbl(cbl_bin, "sim", "frame", "--x", 1.0 + 0.2 * i, "--y", round(0.3 * np.sin(i / 4), 3), "-o", path)
        paths.append(path)
    return paths


def write_bag(path, frames):
    with open(path, "wb") as f:
        writer = Writer(f)
        compressed = writer.register_msgdef("sensor_msgs/msg/CompressedImage", COMPRESSED)
        raw = writer.register_msgdef("sensor_msgs/msg/Image", RAW)
        for i, frame in enumerate(frames):
            stamp = T0 + i * PERIOD
            header = {"stamp": {"sec": stamp // 10**9, "nanosec": stamp % 10**9}, "frame_id": "cam"}
            arrival = stamp + 50_000_000
            writer.write_message(
                "/cam/compressed", compressed, {"header": header, "format": "jpeg", "data": frame.read_bytes()},
                log_time=arrival, publish_time=stamp, sequence=i,
            )
            rgb = np.asarray(Image.open(frame).convert("RGB"))
            writer.write_message(
                "/cam/raw", raw,
                {"header": header, "height": rgb.shape[0], "width": rgb.shape[1], "encoding": "rgb8",
                 "is_bigendian": 0, "step": rgb.shape[1] * 3, "data": rgb.tobytes()},
                log_time=arrival, publish_time=stamp, sequence=i,
            )
        writer.finish()


def test_a_python_written_bag_flies_open_loop(cbl_bin, tmp_path):
    frames = render_frames(cbl_bin, tmp_path)
    bag = tmp_path / "camera.mcap"
    write_bag(bag, frames)
    for topic in ["/cam/compressed", "/cam/raw"]:
        out = tmp_path / f"flight{topic.replace('/', '-')}.mcap"
        proc = run_cbl(cbl_bin, "fly", "--source", f"bag:{bag}", "--topic", topic, *MODELS, "-o", out, "--json")
        summary = json.loads(proc.stdout)
        assert summary["frames"] == FRAMES, summary
        assert 0 < summary["processed"] <= FRAMES
        assert summary["ending"] == "source ended"
        messages = python_messages(out)
        counts = Counter(t for t, *_ in messages)
        assert counts["/camera/image/compressed"] == FRAMES
        assert counts["/cbl/estimate"] == summary["processed"]
        assert "/sim/truth" not in counts or counts["/sim/truth"] == 0, "open loop: no ground truth"
        images = [m for t, _, _, _, m in messages if t == "/camera/image/compressed"]
        stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in images]
        assert stamps == [T0 + i * PERIOD for i in range(FRAMES)], "capture times from the bag's headers"
        if topic == "/cam/compressed":
            assert [bytes(m.data) for m in images] == [f.read_bytes() for f in frames], "JPEGs pass through"


def test_bad_bag_topics_get_one_line(cbl_bin, tmp_path):
    bag = tmp_path / "camera.mcap"
    write_bag(bag, render_frames(cbl_bin, tmp_path)[:2])
    proc = run_cbl(cbl_bin, "fly", "--source", f"bag:{bag}", "--topic", "/nope", *MODELS, check_codes=(1,))
    assert proc.stderr.count("\n") == 1 and "no topic /nope" in proc.stderr


def test_a_simulated_flight_decodes_in_full(cbl_bin, tmp_path):
    out = tmp_path / "sim.mcap"
    proc = run_cbl(cbl_bin, "fly", *MODELS, "--duration", "3", "-o", out, "--json")
    summary = json.loads(proc.stdout)
    messages = python_messages(out)
    counts = Counter(t for t, *_ in messages)
    assert counts["/camera/image/compressed"] == summary["frames"]
    assert counts["/sim/truth"] == summary["frames"]
    assert counts["/cbl/estimate"] == counts["/cbl/command"] == counts["/cbl/timing"] == summary["processed"]
    assert counts["/cbl/event"] >= 2
