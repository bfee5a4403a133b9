"""`cbl fly --rerun-connect` / `--rerun-serve`: the flight streamed to a Rerun viewer while it
flies, received by the Rerun CLI of the pinned rerun-sdk wheel (a headless server that saves
what it receives, or a client of our server that does), checked with `rerun rrd verify`, and
the frames and estimates received equal to the flight file's, read by the Python mcap tools."""

import json
import math
import os
import signal
import socket
import subprocess
import time
from collections import defaultdict
from contextlib import contextmanager
from pathlib import Path

import pytest
import rerun.experimental as rrx
import rerun_cli

from conftest import run_cbl
from test_flightlog import IMAGE_TOPIC, python_messages, rerun

ROOT = Path(__file__).resolve().parents[2]
FIXTURES = ROOT / "pilot" / "tests" / "fixtures"
# The pinned rerun-sdk's CLI binary itself (`.venv/bin/rerun` is a Python wrapper that runs it
# as a child: a signal to the wrapper would not reach the viewer), without analytics.
RERUN = Path(rerun_cli.__file__).parent / "rerun"
ENV = dict(os.environ, CI="1", RERUN_ANALYTICS="0")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for_port(port: int, timeout: float = 20.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.1)
    raise AssertionError(f"nothing listens on 127.0.0.1:{port}")


@contextmanager
def receiving_server(port: int, save: Path):
    """A headless Rerun server on 127.0.0.1:`port` saving what it receives to `save`; stopped
    with SIGINT, Ctrl-C (it writes as it receives; it installs no handler of its own, so SIGINT's
    default action ends it). The server gets SIGINT's default disposition: a test suite started
    in the background by a shell inherits SIGINT ignored, and a server started from it would
    never stop. One that does not exit within 20 s is killed, and the failure carries its log
    and the state of its threads."""
    log = save.with_suffix(".log")
    with open(log, "wb") as err:
        viewer = subprocess.Popen(
            [RERUN, "--serve-grpc", "--bind", "127.0.0.1", "--port", str(port), "--save", save],
            stdout=subprocess.DEVNULL, stderr=err, env=ENV,
            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
        )
    try:
        wait_for_port(port)
        yield viewer
    finally:
        viewer.send_signal(signal.SIGINT)
        try:
            viewer.wait(timeout=20)
        except subprocess.TimeoutExpired:
            tasks = Path(f"/proc/{viewer.pid}/task")
            states = sorted(
                (t / "stat").read_text().split(") ")[1][0] + " " + (t / "comm").read_text().strip()
                for t in tasks.iterdir()
            ) if tasks.exists() else []
            viewer.kill()
            viewer.wait()
            raise AssertionError(
                f"the Rerun server did not exit within 20 s of SIGINT; threads: {states}; "
                f"log: {log.read_text(errors='replace')[-3000:]}"
            )


def received(rrd: Path) -> dict:
    """entity path -> {column name: values}, the chunks of a received recording joined."""
    out: dict = defaultdict(lambda: defaultdict(list))
    for chunk in rrx.RrdReader(rrd).stream():
        batch = chunk.to_record_batch()
        for name in batch.schema.names:
            if name in ("log_time", "capture", "flight_time") or name.startswith("rerun.controls"):
                continue
            out[chunk.entity_path][name].extend(batch.column(name).to_pylist())
    return out


def frames_and_blobs(entities: dict) -> dict:
    image = entities["/camera/image"]
    blobs = [bytes(b[0]) if isinstance(b, list) else bytes(b) for b in image["EncodedImage:blob"]]
    return dict(zip(image["frame"], blobs))


def theta_by_frame(entities: dict, label: str) -> dict:
    plot = entities[f"/plots/theta/{label}"]
    return {
        frame: values[0]
        for frame, values in zip(plot["frame"], plot["Scalars:scalars"])
        if frame is not None and values
    }


def fly_args(out: Path, *extra) -> list:
    return [
        "fly", "--angle-model", FIXTURES / "angle_tiny.onnx",
        "--distance-model", FIXTURES / "distance_tiny.onnx", "-o", out, "--json", *extra,
    ]


def check_against_the_flight(entities: dict, flight: Path, summary: dict):
    messages = python_messages(flight)
    images = {seq: bytes(m.data) for topic, _, _, seq, m in messages if topic == IMAGE_TOPIC}
    estimates = {m.frame_seq: m.angle_rad for topic, _, _, _, m in messages if topic == "/cbl/estimate"}
    assert images and estimates
    got = frames_and_blobs(entities)
    # What was dropped for the viewer is counted; here, paced to the camera, nothing is.
    assert summary["live_view"]["dropped"] == 0, summary
    assert got == images, f"{len(got)} frames received, {len(images)} in the file"
    theta = theta_by_frame(entities, flight.stem)
    assert theta.keys() == estimates.keys()
    for frame, angle in estimates.items():
        assert math.isclose(theta[frame], math.degrees(angle), rel_tol=1e-12), frame
    assert len(entities[f"/camera/image/cbl/{flight.stem}"]["frame"]) == len(estimates)


# The receiving server saves the stream as it comes, without a footer.
@pytest.mark.filterwarnings("ignore:RRD file has no footer")
def test_a_flight_streams_to_a_running_viewer_as_it_flies(cbl_bin, tmp_path):
    port = free_port()
    got = tmp_path / "received.rrd"
    with receiving_server(port, got):
        flight = tmp_path / "live.mcap"
        # The tiny models fly into a wall within seconds: a crash to mark as it happens.
        proc = run_cbl(
            cbl_bin, *fly_args(flight, "--realtime", "--wind", "0.5", "--duration", "20",
                               "--rerun-connect", f"rerun+http://127.0.0.1:{port}/proxy"),
        )
        summary = json.loads(proc.stdout)
        assert summary["crashed"], "the tiny models crash"
        assert summary["live_view"]["viewer"] == "delivered", summary
        assert summary["live_view"]["failures"] >= 1
        time.sleep(1.0)
    # The receiving server saves the stream without a footer of its own; the stream verifies.
    verify = rerun("rrd", "verify", "--check-footers=false", got)
    assert verify.returncode == 0, verify.stderr + verify.stdout
    entities = received(got)
    check_against_the_flight(entities, flight, summary)
    events = entities["/log/events"]["TextLog:text"]
    texts = [t[0] if isinstance(t, list) else t for t in events]
    assert any("FAILURE crash" in t for t in texts), texts
    assert any("CRASH" in t for t in texts), texts


def test_a_viewer_connects_to_the_flights_own_server(cbl_bin, tmp_path):
    port = free_port()
    flight = tmp_path / "served.mcap"
    config = tmp_path / "straight.toml"
    config.write_text("delta_theta_deg = 89.0\ndelta_d = 0.49\n")
    fly = subprocess.Popen(
        [cbl_bin, *fly_args(flight, "--realtime", "--wind", "0", "--duration", "6",
                            "--config", config, "--rerun-serve", f"127.0.0.1:{port}")],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    got = tmp_path / "received.rrd"
    try:
        wait_for_port(port)
        # A viewer that comes a second late gets the flight from its start (the server keeps
        # it); it stops when the flight's server closes.
        time.sleep(1.0)
        viewer = subprocess.run(
            [RERUN, "--connect", f"rerun+http://127.0.0.1:{port}/proxy", "--bind", "127.0.0.1",
             "--port", str(free_port()), "--save", got],
            capture_output=True, text=True, timeout=60, env=ENV,
        )
        assert viewer.returncode == 0, viewer.stderr
        stdout, stderr = fly.communicate(timeout=60)
    finally:
        fly.kill()
    assert fly.returncode == 0, stderr
    assert f"cbl: live view: rerun+http://127.0.0.1:{port}/proxy" in stderr
    verify = rerun("rrd", "verify", got)
    assert verify.returncode == 0, verify.stderr + verify.stdout
    check_against_the_flight(received(got), flight, json.loads(stdout))


def test_a_viewer_that_stalls_or_goes_away_changes_nothing_but_the_view(cbl_bin, tmp_path):
    """A viewer stopped mid-flight (SIGSTOP: the slowest viewer there is) and one killed
    mid-flight: the paced flight takes its frames as without a viewer and the file is whole;
    the killed viewer's stream is reported not delivered. (What a stalled viewer's socket
    buffers cannot hold is dropped at the view's queue and counted: 8 s of this flight fit in
    them; the drop itself is tested in timeline's unit tests.)"""
    config = tmp_path / "straight.toml"
    config.write_text("delta_theta_deg = 89.0\ndelta_d = 0.49\n")
    common = ("--realtime", "--wind", "0", "--duration", "8", "--config", config)
    plain = json.loads(run_cbl(cbl_bin, *fly_args(tmp_path / "plain.mcap", *common)).stdout)
    for how in ("stall", "kill"):
        port = free_port()
        viewer = subprocess.Popen(
            [RERUN, "--serve-grpc", "--bind", "127.0.0.1", "--port", str(port),
             "--save", tmp_path / f"{how}.rrd"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=ENV,
        )
        try:
            wait_for_port(port)
            flight = tmp_path / f"{how}.mcap"
            fly = subprocess.Popen(
                [cbl_bin, *fly_args(flight, *common, "--rerun-connect",
                                    f"rerun+http://127.0.0.1:{port}/proxy")],
                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
            )
            time.sleep(2.0)
            viewer.send_signal(signal.SIGSTOP if how == "stall" else signal.SIGKILL)
            started = time.monotonic()
            stdout, stderr = fly.communicate(timeout=60)
            assert fly.returncode == 0, stderr
            # The flight ends on time: at most the view's 5 s wait for its viewer after it.
            assert time.monotonic() - started < 8 + 10
        finally:
            viewer.send_signal(signal.SIGCONT)
            viewer.kill()
            viewer.wait(timeout=20)
        summary = json.loads(stdout)
        live = summary["live_view"]
        if how == "kill":
            assert live["viewer"].startswith("not delivered"), (how, live)
        assert summary["frames"] >= plain["frames"] - 3, (how, summary["frames"], plain["frames"])
        assert summary["processed"] >= plain["processed"] - 3, (how, summary, plain)
        assert summary["dropped"] == 0
        info = json.loads(run_cbl(cbl_bin, "info", flight, "--json").stdout)
        assert info[0]["integrity"] == "complete", info


@pytest.mark.filterwarnings("ignore:RRD file has no footer")
def test_replay_and_refly_stream_their_output_as_they_run(cbl_bin, tmp_path):
    sample = ROOT / "samples" / "flights" / "sim-v1.mcap"
    v2 = ROOT / "samples/models/angle_v2.onnx"
    runs = {
        "replayed": ("replay", sample, "--angle-model", v2),
        "reflown": ("refly", sample, "--angle-model", v2),
    }
    for name, command in runs.items():
        # One receiver per run: the CLI's --save keeps one recording.
        port = free_port()
        got = tmp_path / f"{name}.rrd"
        out = tmp_path / f"{name}.mcap"
        with receiving_server(port, got):
            proc = run_cbl(cbl_bin, *command, "-o", out,
                           "--rerun-connect", f"rerun+http://127.0.0.1:{port}/proxy")
            # A replay waits for a viewer that keeps up: nothing is dropped.
            assert "0 dropped for the viewer" in proc.stderr, proc.stderr
            assert "; delivered" in proc.stderr, proc.stderr
            time.sleep(1.0)
        assert rerun("rrd", "verify", "--check-footers=false", got).returncode == 0
        # The recording is named by the output; its estimates are the run's own (v2).
        entities = received(got)
        messages = python_messages(out)
        estimates = {m.frame_seq: m.angle_rad for t, _, _, _, m in messages if t == "/cbl/estimate"}
        theta = theta_by_frame(entities, out.stem)
        assert theta.keys() == estimates.keys(), name
        for frame, angle in estimates.items():
            assert math.isclose(theta[frame], math.degrees(angle), rel_tol=1e-12)
        images = {seq: bytes(m.data) for t, _, _, seq, m in messages if t == IMAGE_TOPIC}
        assert frames_and_blobs(entities) == images, name
