"""A mined dataset (`cbl mine`, docs/FORMAT.md "Mined datasets") read by tools we did not write.

* Python's csv module reads labels.csv, manifest.csv and to-label/frames.csv, sources whose
  path holds a comma and a quote included, every row with every column;
* every image is the recorded frame, as the Python `mcap` reader with `mcap-ros2-support`
  decodes it from the source flight, and Pillow opens it at the camera's 320x180;
* the labels are the flight's truth on /sim/truth for that frame.
"""

import csv
import json
import math
import shutil
from pathlib import Path

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from PIL import Image

from conftest import ROOT, run_cbl


def recorded(path: Path):
    """Frame number -> (image bytes, truth) from the flight log, read by mcap."""
    images, truth = {}, {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, channel, message, decoded in reader.iter_decoded_messages(
            topics=["/camera/image/compressed", "/sim/truth"]
        ):
            if channel.topic == "/sim/truth":
                truth[decoded.frame_seq] = decoded
            else:
                images[message.sequence] = bytes(decoded.data)
    return images, truth


def rows(path: Path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f, strict=True))


def test_a_mined_set_reads_with_csv_mcap_and_pillow(cbl_bin, tmp_path):
    odd = tmp_path / 'flights, "odd"'
    odd.mkdir()
    flight = odd / 'windy, "v1".mcap'
    shutil.copy(ROOT / "samples" / "flights" / "windy.mcap", flight)
    out = tmp_path / "mined"
    proc = run_cbl(cbl_bin, "mine", odd, "--where", "abs(theta_err_deg) > 2 or theta_wrong_side",
                   "--context", "0.1", "-o", out, "--json")
    summary = json.loads(proc.stdout)
    assert summary["labelled"] > 0
    images, truth = recorded(flight)
    labels = rows(out / "translation" / "train" / "labels.csv")
    manifest = rows(out / "manifest.csv")
    assert len(labels) == len(manifest) == summary["labelled"]
    assert rows(out / "rotation" / "train" / "labels.csv") == labels
    for label, row in zip(labels, manifest):
        assert row["source"] == str(flight)
        assert row["file"] == label["file"]
        seq = int(row["frame_seq"])
        data = (out / "translation" / "train" / "images" / label["file"]).read_bytes()
        assert data == images[seq]
        with Image.open(out / "translation" / "train" / "images" / label["file"]) as im:
            assert im.size == (320, 180) and im.format == "JPEG"
        t = truth[seq]
        assert math.isclose(float(label["angle_rad"]), t.angle_rad, abs_tol=1e-8)
        assert math.isclose(float(label["distance"]), t.distance, abs_tol=1e-8)
        assert math.isclose(float(label["y_m"]), t.y_m, abs_tol=1e-6)


def test_a_to_label_set_keeps_odd_source_names_in_one_field(cbl_bin, tmp_path):
    frames = tmp_path / "frames"
    frames.mkdir()
    for i in range(4):
        run_cbl(cbl_bin, "sim", "frame", "--x", str(1 + i), "-o", frames / f"f{i}.png")
    flight = tmp_path / 'real, "drone".mcap'
    run_cbl(cbl_bin, "fly", "--source", f"images:{frames}", "-o", flight)
    out = tmp_path / "mined"
    run_cbl(cbl_bin, "mine", flight, "--where", "frame_seq >= 0", "-o", out)
    to_label = rows(out / "to-label" / "frames.csv")
    assert len(to_label) == 4
    images, _ = recorded(flight)
    for row in to_label:
        assert row["source"] == str(flight)
        assert row["angle_deg"] == "" and row["distance"] == ""
        data = (out / "to-label" / "images" / row["file"]).read_bytes()
        assert data == images[int(row["frame_seq"])]
        assert row["file"].endswith(".png")
