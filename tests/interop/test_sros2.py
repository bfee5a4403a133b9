"""`cbl fly` on a secured ROS 2 graph (SROS2, DDS Security) against Fast DDS 2.9's builtin
plugins (PKI-DH, Access-Permissions, AES-GCM-GMAC; fastdds/fastdds_peer.cpp with `--security`):
a camera of an enclave of the same keystore is flown, frame for frame as unsecured, and nothing
of its frames is plain on the wire (every datagram captured); a camera of another CA's enclave,
or an unsecured one, reaches nothing.

Everything runs inside a network namespace this test makes (root and `ip` needed)."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import assert_lands, run_cbl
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
                   frames=60, capture=False, secured=True, reliable=True, raw=None,
                   peer_clock=(), peer_env=()):
    """cbl fly (enclave /cbl/fly, or unsecured) against a Fast DDS camera with
    `peer_security` (an enclave directory, or None: unsecured), 30 frames/s, reliable (fly
    --qos reliable) or best effort (fly's default); JPEG frames whose payloads end at every
    offset modulo 4 (--pad-frames), or raw bgr8 frames `raw` = (width, height, path); the
    peer run with `peer_env` (NAME=VALUE strings) set. (code, summary or None, stderr, peer
    report, captured payloads or None, file)."""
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
    topic = "/camera/image_raw" if raw else "/camera/image_raw/compressed"
    pilot = subprocess.Popen(
        ["ip", "netns", "exec", netns, str(cbl_bin), "fly", "--source", f"ros2:{topic}",
         *(["--qos", "reliable"] if reliable else []), "--wait", str(fly_wait),
         "--duration", "60", "-o", str(out), "--json",
         *(["--keystore", str(ks), "--enclave", "/cbl/fly"] if secured else [])],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    peer_args = ["--frames", str(frames), "--fps", "30", "--listen", "5",
                 "--match-timeout", str(fly_wait)]
    if raw:
        width, height, bgr = raw
        peer_args += ["--image", str(bgr), "--raw", str(width), str(height)]
    else:
        peer_args += ["--image", str(jpg), "--pad-frames"]
    if not reliable:
        peer_args.append("--best-effort")
    if peer_security is not None:
        # Frames once the vehicle's command reader is keyed too: a Twist written before that
        # does not reach it (each pair of endpoints is keyed on its own).
        peer_args += ["--security", str(peer_security), "--wait-commands"]
        if reliable:
            # The first frame acknowledged before the rest: the key exchange done end to end
            # (a frame that beats the writer's key is repaired only from a 5-frame history).
            peer_args.append("--first-acknowledged")
    if peer_clock:
        # Its frames stamped on the real clock (the flight's time is theirs).
        peer_args += ["--stamp-offset", str(PAST_DAYS * 86_400 * 10**9)]
    peer = subprocess.run(["ip", "netns", "exec", netns, "env", *peer_env, *peer_clock,
                           str(peer_bin), *peer_args],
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


@pytest.mark.parametrize("reliable", [True, False], ids=["reliable", "best-effort"])
def test_a_permitted_secured_camera_is_flown_frame_for_frame_and_nothing_is_plain_on_the_wire(
        cbl_bin, fastdds_peer, netns, tmp_path, keystore, reliable):
    """Reliable or best effort (RustDDS 0.15.1 took no best-effort frame of this camera and a
    quarter of those of another RustDDS: payloads not a multiple of 4 bytes failed to decrypt;
    third_party/rustdds/PATCHES.md), every frame is taken."""
    ks, _ = keystore
    jpg, _, _ = camera_images(cbl_bin, tmp_path)
    code, summary, err, peer, wire, out = secured_flight(
        cbl_bin, fastdds_peer, netns, tmp_path, jpg, ks / "enclaves/camera", capture=True,
        reliable=reliable)
    assert peer.returncode == 0, peer.stdout + peer.stderr
    assert code == 0, err
    report = json.loads(peer.stdout)
    # Authenticated: every frame taken, in order, and every command back. Best effort, the
    # camera's first frames can arrive before the subscription is matched (on two busy cores,
    # up to 3 were measured, the same as unsecured); none is lost after the first.
    link = summary["link"]
    assert link["frames_lost"] == 0 and link["gaps"] == 0, (summary, err)
    assert summary["frames"] == 60 if reliable else 55 <= summary["frames"] <= 60, (summary, err)
    assert len(report["twists"]) == summary["processed"] + 2, (summary, len(report["twists"]))
    assert_lands(report, err)
    info = json.loads(run_cbl(cbl_bin, "info", out, "--json").stdout)[0]["metadata"]["cbl.flight"]
    assert info["ros2_security"].startswith("enclave /cbl/fly (CN=/cbl/fly, valid until "), info
    assert info["ros2_security"].endswith("; Enforce)"), info
    # 60 frames crossed the wire, none of them readable.
    assert len(wire) > 60 * jpg.stat().st_size, len(wire)
    assert plain(wire, jpg) == 0


@pytest.mark.parametrize("reliable", [True, False], ids=["reliable", "best-effort"])
def test_a_permitted_secured_raw_camera_is_flown_frame_for_frame_from_its_fragments(
        cbl_bin, fastdds_peer, netns, tmp_path, keystore, reliable):
    """A raw bgr8 camera (320×180: 172 kB a frame, sent in DATA_FRAGs, each fragment encrypted
    on its own and so 44 bytes longer than the fragment size: RustDDS 0.15.1 refused them all
    before decoding; third_party/rustdds/PATCHES.md, patch 4). Every frame taken, its pixels
    the camera's, none of them plain on the wire."""
    ks, _ = keystore
    jpg, raw, image = camera_images(cbl_bin, tmp_path)
    code, summary, err, peer, wire, out = secured_flight(
        cbl_bin, fastdds_peer, netns, tmp_path, jpg, ks / "enclaves/camera", capture=True,
        reliable=reliable, raw=raw, frames=45)
    assert peer.returncode == 0, peer.stdout + peer.stderr
    assert code == 0, err
    assert "warning" not in err, err
    link = summary["link"]
    assert link["frames_lost"] == 0 and link["gaps"] == 0, (summary, err)
    assert summary["frames"] == 45 if reliable else 40 <= summary["frames"] <= 45, (summary, err)
    report = json.loads(peer.stdout)
    assert len(report["twists"]) == summary["processed"] + 2, (summary, len(report["twists"]))
    assert_lands(report, err)
    bgr = raw[2].read_bytes()
    # 45 frames crossed the wire (the capture may miss datagrams in a burst: most of them
    # seen), none of their pixels readable; the recorded pixels are the camera's (decrypted
    # and reassembled right).
    assert len(wire) > 30 * len(bgr), len(wire)
    assert sum(wire.count(bgr[i:i + 24]) for i in range(len(bgr) // 3, len(bgr) - 64, 4999)) == 0
    frames = recorded_images(out)
    assert len(frames) == summary["frames"]
    assert all(f == image.tobytes() for f in frames)


def recorded_images(flight):
    """The RGB pixels of every camera frame in a flight file (recorded as PNG)."""
    from io import BytesIO

    from PIL import Image
    from test_ros2_peer import flight_messages
    return [Image.open(BytesIO(bytes(m.data))).convert("RGB").tobytes()
            for _, m in flight_messages(flight)["/camera/image/compressed"]]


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




@pytest.mark.parametrize("raw", [False, True], ids=["jpeg", "raw"])
def test_a_secured_simulator_is_flown_by_a_secured_navigator(cbl_bin, netns, tmp_path, raw):
    """RustDDS at both ends (`cbl sim serve` and `cbl fly`, enclaves of one keystore), best
    effort: every frame after the first is taken (RustDDS 0.15.1 took 126 of 537 JPEG frames
    here, and no raw one: its fragments were refused, and its datagrams of them were too long
    once encrypted), every command reaches the vehicle or is counted lost by it (a few, on a
    loaded machine) and the land ends the flight."""
    ks, _ = keystores(cbl_bin, tmp_path, ("/cbl/fly", "/cbl/sim"), "/cbl/sim")
    env = {k: v for k, v in os.environ.items()
           if k not in ("ROS_DOMAIN_ID", "RMW_IMPLEMENTATION") and not k.startswith("ROS_SECURITY")}
    out = tmp_path / "served.mcap"
    topic = "/camera/image_raw" if raw else "/camera/image_raw/compressed"
    serve = subprocess.Popen(
        ["ip", "netns", "exec", netns, str(cbl_bin), "sim", "serve", "--keystore", str(ks),
         "--enclave", "/cbl/sim", "--duration", "20", "--json", *(["--raw"] if raw else [])],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    fly = subprocess.run(
        ["ip", "netns", "exec", netns, str(cbl_bin), "fly", "--source",
         f"ros2:{topic}", "--keystore", str(ks), "--enclave", "/cbl/fly",
         "--wait", "15", "--duration", "8", "-o", str(out), "--json"],
        capture_output=True, text=True, timeout=60, env=env)
    served_out, served_err = serve.communicate(timeout=60)
    assert fly.returncode == 0, fly.stderr
    assert serve.returncode == 0, served_err
    summary, served = json.loads(fly.stdout), json.loads(served_out)
    link = summary["link"]
    assert link["frames_lost"] == 0 and link["gaps"] == 0, summary
    assert summary["processed"] >= 100, summary  # 8 s at the camera's 30 frames/s
    assert served["ending"] == "landed", served
    # A Twist per decision and the land's zero Twist (a hover first, if the link was lost),
    # each taken or counted lost: on a loaded machine the served vehicle's RustDDS, busy
    # encrypting the camera, can stall for longer than the command writer's keep-last-10
    # history lasts (2 of 230 lost in one CI run). More than 5 % lost is a broken link (the
    # release's late key exchange lost up to 25 of a flight's first Twists).
    lost = served["commands_lost"]
    assert summary["processed"] + 1 <= served["commands"] + lost <= summary["processed"] + 2, \
        (summary, served)
    assert lost <= summary["processed"] // 20, (summary, served)
    info = json.loads(run_cbl(cbl_bin, "info", out, "--json").stdout)[0]["metadata"]["cbl.flight"]
    assert info["ros2_security"].startswith("enclave /cbl/fly (CN=/cbl/fly"), info


def not_permitted_to_publish(enclave: Path, keystore: Path):
    """The enclave's permissions re-written so that it may publish no ROS topic (`rt/`; it
    still subscribes to all of them), and signed again by the keystore's permissions CA, as
    `ros2 security` signs them."""
    xml = enclave / "permissions.xml"
    text = xml.read_text()
    publish = text.index("<publish>")
    rt = text.index("<topic>rt/*</topic>", publish)
    assert rt < text.index("</publish>", publish)
    text = text[:rt] + "<topic>rt/nothing_of_the_camera</topic>" + text[rt + 19:]
    xml.write_text(text)
    subprocess.run(["openssl", "smime", "-sign", "-text", "-in", xml,
                    "-out", enclave / "permissions.p7s",
                    "-signer", keystore / "public/permissions_ca.cert.pem",
                    "-inkey", keystore / "private/permissions_ca.key.pem"],
                   check=True, capture_output=True)
    return text


@pytest.fixture(scope="module")
def skip_local_write_check(tmp_path_factory):
    """fastdds/skip_local_write_check.cpp as a shared object to preload into the peer."""
    if shutil.which("g++") is None:
        pytest.skip("the peer that skips its own permission check needs g++")
    so = tmp_path_factory.mktemp("preload") / "skip_local_write_check.so"
    subprocess.run(["g++", "-std=c++17", "-O1", "-shared", "-fPIC",
                    str(HERE / "fastdds" / "skip_local_write_check.cpp"), "-o", str(so)],
                   check=True)
    return so


def test_a_camera_not_permitted_to_publish_reaches_nothing(cbl_bin, fastdds_peer, netns,
                                                           tmp_path, keystore,
                                                           skip_local_write_check):
    """A camera of the same keystore (authenticated, its permissions signed by the same CA)
    whose permissions do not let it publish the camera topic. Fast DDS refuses to create that
    writer itself (shown first); preloaded with skip_local_write_check.so it writes anyway, and
    the navigator takes none of its frames: RustDDS checks the remote writer's permissions
    (check_remote_datawriter). Control: the same preloaded peer with its permitted identity is
    flown, so the preload alone stops nothing."""
    ks, _ = keystore
    jpg, _, _ = camera_images(cbl_bin, tmp_path)
    camera = ks / "enclaves/camera"
    preload = [f"LD_PRELOAD={skip_local_write_check}"]
    code, summary, err, peer, _, out = secured_flight(
        cbl_bin, fastdds_peer, netns, tmp_path, jpg, camera, frames=30, peer_env=preload)
    assert code == 0 and summary["frames"] == 30, err
    assert "allowed without a check" in peer.stderr, peer.stderr
    out.unlink()

    not_permitted_to_publish(camera, ks)
    code, summary, err, peer, _, out = secured_flight(
        cbl_bin, fastdds_peer, netns, tmp_path, jpg, camera, fly_wait=6, frames=30)
    assert "the camera writer was refused" in peer.stdout, peer.stdout + peer.stderr
    assert code == 1 and "no frame on /camera/image_raw/compressed" in err, err

    code, summary, err, peer, _, out = secured_flight(
        cbl_bin, fastdds_peer, netns, tmp_path, jpg, camera, fly_wait=6, frames=30,
        peer_env=preload)
    assert "allowed without a check" in peer.stderr, peer.stderr
    # Its writer was never matched by the navigator's reader: not a frame was sent.
    assert "cbl never matched the camera" in peer.stdout, peer.stdout + peer.stderr
    assert code == 1 and "no frame on /camera/image_raw/compressed" in err, err
    assert not out.exists()


PAST_DAYS = 2000


def in_the_past(*command):
    """`command` on a clock PAST_DAYS behind (libfaketime, threads too; the monotonic clock
    left alone)."""
    return ["env", "FAKETIME_DONT_FAKE_MONOTONIC=1", "faketime", "-m", "-f", f"-{PAST_DAYS}d",
            *map(str, command)]


def test_a_camera_whose_certificate_has_expired_reaches_nothing(cbl_bin, fastdds_peer, netns,
                                                                tmp_path):
    """The keystore made on a clock 2000 days behind (its CA and enclaves valid ten years); the
    camera's identity then re-issued there for 30 days, and the camera run on that clock (so
    that Fast DDS takes its own certificate). Control first: the same camera with its ten-year
    identity is flown. RustDDS 0.15.1 checked a remote identity's issuer, not its
    validity: the expired camera was flown (third_party/rustdds/PATCHES.md)."""
    if shutil.which("faketime") is None:
        pytest.skip("the expired-certificate test needs libfaketime (Debian's faketime)")
    ks = tmp_path / "keystore"
    for args in (["create-keystore", ks], ["create-enclave", ks, "/cbl/fly"],
                 ["create-enclave", ks, "/camera"]):
        subprocess.run(in_the_past(cbl_bin, "security", *args), check=True, capture_output=True)
    jpg, _, _ = camera_images(cbl_bin, tmp_path)
    camera = ks / "enclaves/camera"
    code, summary, err, peer, _, out = secured_flight(
        cbl_bin, fastdds_peer, netns, tmp_path, jpg, camera, frames=30,
        peer_clock=in_the_past())
    assert code == 0 and summary["frames"] == 30, (err, peer.stdout, peer.stderr)
    out.unlink()
    csr = tmp_path / "camera.csr"
    subprocess.run(in_the_past("openssl", "req", "-new", "-key", camera / "key.pem", "-subj",
                               "/CN=\\/camera", "-out", csr), check=True, capture_output=True)
    subprocess.run(in_the_past("openssl", "x509", "-req", "-in", csr, "-CA",
                               ks / "public/ca.cert.pem", "-CAkey", ks / "private/ca.key.pem",
                               "-days", "30", "-out", camera / "cert.pem"),
                   check=True, capture_output=True)
    # Expired now (`-checkend 0` fails), valid on the camera's clock.
    assert subprocess.run(["openssl", "x509", "-in", camera / "cert.pem", "-noout", "-checkend",
                           "0"], capture_output=True).returncode == 1
    assert subprocess.run(in_the_past("openssl", "x509", "-in", camera / "cert.pem", "-noout",
                                      "-checkend", "0"), capture_output=True).returncode == 0
    code, summary, err, peer, _, out = secured_flight(
        cbl_bin, fastdds_peer, netns, tmp_path, jpg, camera, fly_wait=8, frames=30,
        peer_clock=in_the_past())
    assert code == 1 and "no frame on /camera/image_raw/compressed" in err, err
    assert not out.exists()
