"""`cbl fly` on a secured ROS 2 graph (SROS2, DDS Security) against Fast DDS 2.9's builtin
plugins (PKI-DH, Access-Permissions, AES-GCM-GMAC; fastdds/fastdds_peer.cpp with `--security`):
a camera of an enclave of the same keystore is flown, frame for frame as unsecured, and nothing
of its frames is plain on the wire (every datagram captured); a camera of another CA's enclave,
or an unsecured one, reaches nothing.

Everything runs inside a network namespace this test makes (root and `ip` needed)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import run_cbl
from test_fastdds import build, camera_images, keystores
from test_ros2_peer import netns  # noqa: F401  (the fixture)

HERE = Path(__file__).resolve().parent


@pytest.fixture(scope="module")
def fastdds_peer(tmp_path_factory):
    return build(tmp_path_factory, "fastdds_peer")


@pytest.fixture
def keystore(cbl_bin, tmp_path):
    """A keystore with the navigator's enclave and the camera's, and another keystore (another
    CA) with a camera enclave of the same name."""
    return keystores(cbl_bin, tmp_path, ("/cbl/fly", "/camera"), "/camera")


def secured_flight(cbl_bin, peer_bin, netns, tmp_path, jpg, peer_security, fly_wait=20,
                   frames=60, capture=False, secured=True):
    """cbl fly (enclave /cbl/fly, or unsecured) against a Fast DDS camera with
    `peer_security` (an enclave directory, or None: unsecured), 30 frames/s reliable. (code,
    summary or None, stderr, peer report, captured payloads or None, file)."""
    ks = tmp_path / "keystore"
    out = tmp_path / "secured.mcap"
    env = {k: v for k, v in os.environ.items()
           if k not in ("ROS_DOMAIN_ID", "RMW_IMPLEMENTATION") and not k.startswith("ROS_SECURITY")}
    sniffer = None
    if capture:
        sniffer = subprocess.Popen(
            ["ip", "netns", "exec", netns, sys.executable, str(HERE / "capture.py"),
             str(tmp_path / "wire.bin"), "--seconds", "40"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        assert json.loads(sniffer.stdout.readline())["ready"]
    pilot = subprocess.Popen(
        ["ip", "netns", "exec", netns, str(cbl_bin), "fly", "--source",
         "ros2:/camera/image_raw/compressed", "--qos", "reliable", "--wait", str(fly_wait),
         "--duration", "60", "-o", str(out), "--json",
         *(["--keystore", str(ks), "--enclave", "/cbl/fly"] if secured else [])],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    peer_args = ["--image", str(jpg), "--frames", str(frames), "--fps", "30", "--listen", "5",
                 "--match-timeout", str(fly_wait)]
    if peer_security is not None:
        peer_args += ["--security", str(peer_security)]
    peer = subprocess.run(["ip", "netns", "exec", netns, str(peer_bin), *peer_args],
                          capture_output=True, text=True, timeout=120, env=env)
    stdout, stderr = pilot.communicate(timeout=90)
    wire = None
    if sniffer:
        sniffer.terminate()
        sniffer.communicate(timeout=10)
        wire = (tmp_path / "wire.bin").read_bytes()
    summary = json.loads(stdout) if stdout.strip() else None
    return pilot.returncode, summary, stderr, peer, wire, out


def needles(jpg):
    """Slices of the JPEG's entropy-coded data: any of them on the wire is a frame in plain."""
    data = jpg.read_bytes()
    return [data[i:i + 24] for i in range(len(data) // 3, len(data) - 64, 997)]


def plain(wire, jpg):
    return sum(wire.count(n) for n in needles(jpg))


def test_a_permitted_secured_camera_is_flown_frame_for_frame_and_nothing_is_plain_on_the_wire(
        cbl_bin, fastdds_peer, netns, tmp_path, keystore):
    ks, _ = keystore
    jpg, _, _ = camera_images(cbl_bin, tmp_path)
    code, summary, err, peer, wire, out = secured_flight(
        cbl_bin, fastdds_peer, netns, tmp_path, jpg, ks / "enclaves/camera", capture=True)
    assert peer.returncode == 0, peer.stdout + peer.stderr
    assert code == 0, err
    report = json.loads(peer.stdout)
    # Reliable and authenticated: every frame taken, in order, and every command back.
    assert summary["frames"] == 60 and summary["link"]["frames_lost"] == 0, summary
    assert len(report["twists"]) == summary["processed"] + 2, (summary, len(report["twists"]))
    assert report["lands"] in (1, 2), report
    info = json.loads(run_cbl(cbl_bin, "info", out, "--json").stdout)[0]["metadata"]["cbl.flight"]
    assert info["ros2_security"].startswith("enclave /cbl/fly (CN=/cbl/fly, valid until "), info
    assert info["ros2_security"].endswith("; Enforce)"), info
    # 60 frames crossed the wire, none of them readable.
    assert len(wire) > 60 * jpg.stat().st_size, len(wire)
    assert plain(wire, jpg) == 0


def test_an_unsecured_camera_reaches_nothing_and_unsecured_frames_are_plain_on_the_wire(
        cbl_bin, fastdds_peer, netns, tmp_path, keystore):
    """The capture's control first: unsecured on both ends, the frames are found on the wire as
    they are. Then a secured navigator and an unsecured camera: nothing taken."""
    jpg, _, _ = camera_images(cbl_bin, tmp_path)
    code, summary, err, peer, wire, out = secured_flight(
        cbl_bin, fastdds_peer, netns, tmp_path, jpg, None, frames=30, capture=True,
        secured=False)
    assert code == 0 and summary["frames"] == 30, err
    assert plain(wire, jpg) > 0
    out.unlink()
    code, summary, err, peer, wire, out = secured_flight(
        cbl_bin, fastdds_peer, netns, tmp_path, jpg, None, fly_wait=6, frames=30)
    assert code == 1 and "no frame on /camera/image_raw/compressed" in err, err
    assert not out.exists()


def test_a_camera_of_another_ca_reaches_nothing(cbl_bin, fastdds_peer, netns, tmp_path,
                                                 keystore):
    _, other = keystore
    jpg, _, _ = camera_images(cbl_bin, tmp_path)
    code, summary, err, peer, wire, out = secured_flight(
        cbl_bin, fastdds_peer, netns, tmp_path, jpg, other / "enclaves/camera", fly_wait=6,
        frames=30)
    assert code == 1 and "no frame on /camera/image_raw/compressed" in err, err
    assert not out.exists()

