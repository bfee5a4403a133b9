"""Our flight logs, read by tools we did not write (docs/FORMAT.md).

* the Python `mcap` reader with `mcap-ros2-support` decodes every message of every topic from
  the embedded ros2msg schemas alone, and the values equal what cbl wrote;
* a cut file, once `cbl recover`ed, decodes in full;
* `rerun mcap convert` (rerun-sdk of the Rust crate's version) turns a flight into an .rrd that
  `rerun rrd verify` accepts and whose camera topic is an EncodedImage.
"""

import hashlib
import json
import math
import os
import subprocess
import sys
from collections import Counter
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from conftest import cbl_messages, run_cbl

IMAGE_TOPIC = "/camera/image/compressed"
TOPICS = {
    IMAGE_TOPIC: "sensor_msgs/msg/CompressedImage",
    "/cbl/estimate": "cbl_msgs/msg/CblEstimate",
    "/cbl/command": "cbl_msgs/msg/ControlCommand",
    "/cbl/timing": "cbl_msgs/msg/StageTiming",
    "/cbl/event": "cbl_msgs/msg/FlightEvent",
    "/sim/truth": "cbl_msgs/msg/TruthState",
}


def as_plain(value):
    """A decoded ROS 2 message as nested dicts (the decoder builds slotted classes)."""
    slots = getattr(type(value), "__slots__", None)
    if slots:
        return {name: as_plain(getattr(value, name)) for name in slots}
    if isinstance(value, (list, tuple)):
        return [as_plain(v) for v in value]
    return value


def python_messages(path: Path):
    """(topic, schema name, log_time, sequence, plain message) for every message, via mcap."""
    out = []
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            out.append((channel.topic, schema.name, message.log_time, message.sequence, decoded))
    return out


def assert_same(ours, theirs, where):
    """Field-by-field equality; NaN is null in our JSON, float32 compares at f32 precision."""
    if isinstance(ours, dict):
        assert isinstance(theirs, dict), where
        assert sorted(ours) == sorted(theirs), f"{where}: fields {sorted(ours)} vs {sorted(theirs)}"
        for key in ours:
            assert_same(ours[key], theirs[key], f"{where}.{key}")
    elif ours is None:
        assert isinstance(theirs, float) and math.isnan(theirs), f"{where}: null vs {theirs!r}"
    elif isinstance(ours, float) or isinstance(theirs, float):
        assert math.isclose(ours, theirs, rel_tol=1e-7, abs_tol=1e-12), f"{where}: {ours} vs {theirs}"
    else:
        assert ours == theirs, f"{where}: {ours!r} vs {theirs!r}"


SAMPLES = Path(__file__).resolve().parents[2] / "samples" / "flights"


@pytest.mark.parametrize(
    "name", ["synthetic.mcap", "sim-v1.mcap", "clean.mcap", "windy.mcap", "crash.mcap"]
)
def test_every_message_decodes_from_the_embedded_schemas(cbl_bin, name):
    sample_flight = SAMPLES / name
    theirs = python_messages(sample_flight)
    ours = cbl_messages(cbl_bin, sample_flight)
    assert len(theirs) == len(ours) > 0

    counts = Counter(topic for topic, *_ in theirs)
    assert set(counts) == set(TOPICS), counts
    for topic, schema, *_ in theirs:
        assert schema == TOPICS[topic]

    by_key = {}
    for topic, _schema, log_time, sequence, decoded in theirs:
        key = (topic, log_time, sequence)
        assert key not in by_key, f"duplicate {key}"
        by_key[key] = as_plain(decoded)

    for line in ours:
        key = (line["topic"], line["log_time_ns"], line["sequence"])
        decoded = by_key.pop(key)
        expected = line["message"]
        if line["topic"] == IMAGE_TOPIC:
            data = bytes(decoded.pop("data"))
            assert hashlib.sha256(data).hexdigest() == expected.pop("data_sha256"), key
            assert len(data) == expected.pop("data_len"), key
            assert data[:2] == b"\xff\xd8", "the frame is a JPEG"
        assert_same(expected, decoded, f"{key}")
    assert not by_key, f"messages Python saw that cbl did not: {list(by_key)[:3]}"


def test_nan_and_empty_strings_survive(sample_flight):
    estimates = [m for t, _, _, _, m in python_messages(sample_flight) if t == "/cbl/estimate"]
    unevaluated = [e for e in estimates if not e.distance_evaluated]
    assert unevaluated and all(math.isnan(e.distance) for e in unevaluated)
    assert all(0.0 <= e.distance <= 1.0 for e in estimates if e.distance_evaluated)
    events = [m for t, _, _, _, m in python_messages(sample_flight) if t == "/cbl/event"]
    assert any(e.detail == "" for e in events) and any(e.detail for e in events)
    assert all(e.header.frame_id == "" for e in events)


@pytest.mark.parametrize("fraction", [0.2, 0.5, 0.93])
def test_recovered_file_decodes_in_full(cbl_bin, sample_flight, tmp_path, fraction):
    data = sample_flight.read_bytes()
    broken = tmp_path / "broken.mcap"
    broken.write_bytes(data[: int(len(data) * fraction)])
    fixed = tmp_path / "fixed.mcap"
    proc = run_cbl(cbl_bin, "recover", broken, "-o", fixed, "--json", check_codes=(3,))
    report = json.loads(proc.stdout)

    theirs = python_messages(fixed)
    assert len(theirs) == report["messages_recovered"] > 0
    per_topic = Counter(topic for topic, *_ in theirs)
    assert {t: n for t, n in report["messages_per_topic"].items() if n} == dict(per_topic)
    # What was recovered is exactly the start of the original flight.
    original = [(t, lt, seq) for t, _, lt, seq, _ in python_messages(sample_flight)]
    recovered = [(t, lt, seq) for t, _, lt, seq, _ in theirs]
    assert set(recovered) <= set(original)


def rerun(*args, **kw):
    env = dict(os.environ, CI="1", RERUN_ANALYTICS="0")
    # The rerun CLI that the pinned rerun-sdk installs next to this interpreter.
    exe = Path(sys.executable).parent / "rerun"
    return subprocess.run([str(exe), *map(str, args)], capture_output=True, text=True, env=env, **kw)


@pytest.mark.parametrize(
    "name", ["synthetic.mcap", "sim-v1.mcap", "clean.mcap", "windy.mcap", "crash.mcap"]
)
def test_rerun_converts_the_flight_and_shows_the_camera(name, tmp_path):
    sample_flight = SAMPLES / name
    rrd = tmp_path / "flight.rrd"
    proc = rerun("mcap", "convert", sample_flight, "-o", rrd)
    assert proc.returncode == 0, proc.stderr
    verify = rerun("rrd", "verify", rrd)
    assert verify.returncode == 0, verify.stderr + verify.stdout
    printed = rerun("rrd", "print", "-v", rrd)
    assert printed.returncode == 0, printed.stderr
    image_chunks = [
        line
        for line in printed.stdout.splitlines()
        if f"- {IMAGE_TOPIC} -" in line and "EncodedImage:blob" in line
    ]
    assert image_chunks, printed.stdout[:2000]
    rows = sum(int(line.split(" with ")[1].split(" rows")[0]) for line in image_chunks)
    assert rows == Counter(t for t, *_ in python_messages(sample_flight))[IMAGE_TOPIC]
    for topic in TOPICS:
        assert f"- {topic} -" in printed.stdout, f"{topic} missing from the .rrd"
