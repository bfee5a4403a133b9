#!/usr/bin/env python3
"""A whole-process `cbl replay` against a plain Python onnxruntime loop over the same frames.

    scripts/bench-replay-process.py CBL FLIGHT.mcap [ROUNDS]

The Python loop is the networks alone, as a user would time them: the frames the flight
processed, decoded and preprocessed in advance (BGR, ImageNet mean/std, CHW float32, what
docs/CONVENTIONS.md fixes), both sessions on one thread, sequential, the angle model on every
processed frame and the distance model where the flight evaluated it. `cbl replay` is timed as
a process, start to exit (reading the file, loading the models, writing the output), once with
the pipeline (the default on an idle machine) and once with `taskset` to one core (the
pipeline has no core to run on: the one-core figure). Medians of ROUNDS, alternating.
"""
import io
import pathlib
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np
import onnxruntime as ort
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from PIL import Image

cbl, flight = sys.argv[1], sys.argv[2]
rounds = int(sys.argv[3]) if len(sys.argv) > 3 else 5
root = pathlib.Path(__file__).resolve().parent.parent
models = root / "samples" / "models"

images, estimates, pilot = {}, [], None
with open(flight, "rb") as f:
    reader = make_reader(f, decoder_factories=[DecoderFactory()])
    for m in reader.iter_metadata():
        if m.name == "cbl.pilot":
            pilot = m.metadata
    f.seek(0)
    for _, channel, message, decoded in make_reader(
        f, decoder_factories=[DecoderFactory()]
    ).iter_decoded_messages(topics=["/camera/image/compressed", "/cbl/estimate"]):
        if channel.topic == "/cbl/estimate":
            estimates.append((decoded.frame_seq, decoded.distance_evaluated))
        else:
            images[message.sequence] = bytes(decoded.data)
files = {m: pilot[f"model.{i}.file"] for i, m in enumerate(("angle", "distance"))}
mean = np.array([0.406, 0.456, 0.485], dtype=np.float64)
std = np.array([0.225, 0.224, 0.229], dtype=np.float64)


def tensor(jpeg):
    rgb = np.asarray(Image.open(io.BytesIO(jpeg)).convert("RGB"), dtype=np.float64) / 255.0
    bgr = rgb[:, :, ::-1]
    return np.ascontiguousarray(((bgr - mean) / std).transpose(2, 0, 1)[None], dtype=np.float32)


frames = [(tensor(images[seq]), d) for seq, d in estimates]
options = ort.SessionOptions()
options.intra_op_num_threads = 1
options.inter_op_num_threads = 1
options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
sessions = {
    m: ort.InferenceSession(str(models / files[m]), options, providers=["CPUExecutionProvider"])
    for m in files
}
names = {m: sessions[m].get_inputs()[0].name for m in files}


def python_loop():
    t = time.perf_counter()
    for x, d in frames:
        sessions["angle"].run(None, {names["angle"]: x})
        if d:
            sessions["distance"].run(None, {names["distance"]: x})
    return time.perf_counter() - t


def replay(one_core):
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [cbl, "replay", flight, "--no-frames", "-o", f"{tmp}/out.mcap"]
        if one_core:
            cmd = ["taskset", "-c", "0"] + cmd
        t = time.perf_counter()
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
        return time.perf_counter() - t


py, two, one = [], [], []
for _ in range(rounds):
    py.append(python_loop())
    two.append(replay(False))
    one.append(replay(True))
p, r2, r1 = statistics.median(py), statistics.median(two), statistics.median(one)
print(f"{len(frames)} processed frames, distance on {sum(d for _, d in frames)}; models {files['angle']} + {files['distance']}")
print(f"Python onnxruntime loop (networks alone): {p:.3f} s")
print(f"cbl replay, whole process, pipeline on 2 cores: {r2:.3f} s = {r2 / p:.2f}x")
print(f"cbl replay, whole process, one core (taskset): {r1:.3f} s = {r1 / p:.2f}x")
