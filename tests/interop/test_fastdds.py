"""`cbl fly` against eProsima Fast DDS, ROS 2's default middleware (Debian's libfastrtps-dev
2.9; fastdds/fastdds_peer.cpp, built here with g++): a camera compressed and raw, the Twists
and the land it receives, tello_ros's and MAVROS's land services answered the way
rmw_fastrtps_cpp answers them (the Enhanced mapping: the reply's related_sample_identity), and a
camera QoS it does not offer named in one line.

Everything runs inside a network namespace this test makes (root and `ip` needed)."""

import json
import os
import shutil
import subprocess
from pathlib import Path

import pytest

from conftest import assert_lands, cbl_messages, run_cbl
from test_ros2_peer import netns  # noqa: F401  (the fixture)

HERE = Path(__file__).resolve().parent


def build(tmp_path_factory, name):
    """tests/interop/fastdds/NAME.cpp built with g++ against Debian's Fast DDS."""
    if not Path("/usr/include/fastdds/dds/topic/TopicDataType.hpp").exists() or \
            shutil.which("g++") is None:
        pytest.skip("a Fast DDS peer needs Debian's libfastrtps-dev and g++")
    binary = tmp_path_factory.mktemp("fastdds") / name
    subprocess.run(["g++", "-std=c++17", "-O1", str(HERE / "fastdds" / f"{name}.cpp"),
                    "-o", str(binary), "-lfastrtps", "-lfastcdr"], check=True)
    return binary


@pytest.fixture(scope="module")
def fastdds_peer(tmp_path_factory):
    return build(tmp_path_factory, "fastdds_peer")


def camera_images(cbl_bin, tmp_path):
    """A simulator frame as JPEG, and the same pixels as raw bgr8 (width, height, path)."""
    from PIL import Image
    jpg = tmp_path / "frame.jpg"
    run_cbl(cbl_bin, "sim", "frame", "--y", "0.3", "--yaw", "-6deg", "-o", jpg)
    image = Image.open(jpg).convert("RGB")
    r, g, b = image.split()
    bgr = tmp_path / "frame.bgr"
    bgr.write_bytes(Image.merge("RGB", (b, g, r)).tobytes())
    return jpg, (image.width, image.height, bgr), image


def keystores(cbl_bin, tmp_path, enclaves, other_enclave):
    """`cbl security` keystores: tmp_path/keystore with `enclaves`, and tmp_path/other (another
    CA) with `other_enclave`."""
    ks, other = tmp_path / "keystore", tmp_path / "other"
    run_cbl(cbl_bin, "security", "create-keystore", ks)
    for name in enclaves:
        run_cbl(cbl_bin, "security", "create-enclave", ks, name)
    run_cbl(cbl_bin, "security", "create-keystore", other)
    run_cbl(cbl_bin, "security", "create-enclave", other, other_enclave)
    return ks, other


def fly(cbl_bin, peer_bin, netns, tmp_path, fly_args, peer_args):
    out = tmp_path / "fastdds.mcap"
    env = {k: v for k, v in os.environ.items() if k not in ("ROS_DOMAIN_ID", "RMW_IMPLEMENTATION")}
    pilot = subprocess.Popen(
        ["ip", "netns", "exec", netns, str(cbl_bin), "fly", "--duration", "60", "-o", str(out),
         "--json", *fly_args],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    peer = subprocess.run(["ip", "netns", "exec", netns, str(peer_bin), *map(str, peer_args)],
                          capture_output=True, text=True, timeout=120, env=env)
    stdout, stderr = pilot.communicate(timeout=60)
    return pilot.returncode, stdout, stderr, peer, out


def test_a_fast_dds_camera_compressed_and_raw_is_flown_and_its_vehicle_gets_every_command(
        cbl_bin, fastdds_peer, netns, tmp_path):
    jpg, (w, h, bgr), image = camera_images(cbl_bin, tmp_path)
    for topic, peer_args in (("/camera/image_raw/compressed", ["--image", jpg]),
                             ("/camera/image_raw", ["--image", bgr, "--raw", w, h])):
        code, stdout, err, peer, out = fly(
            cbl_bin, fastdds_peer, netns, tmp_path,
            ["--source", f"ros2:{topic}", "--qos", "reliable", "--wait", "20"],
            [*peer_args, "--frames", "45", "--fps", "30", "--listen", "5"])
        assert peer.returncode == 0, peer.stdout + peer.stderr
        assert code == 0, err
        summary, report = json.loads(stdout), json.loads(peer.stdout)
        messages = cbl_messages(cbl_bin, out)
        images = [m["message"] for m in messages if m["topic"] == "/camera/image/compressed"]
        stamps = [i["header"]["stamp"]["sec"] * 10**9 + i["header"]["stamp"]["nanosec"]
                  for i in images]
        assert stamps == report["published"], topic  # every frame, in order, reliable
        assert {i["format"] for i in images} == {"png" if "--raw" in peer_args else "jpeg"}
        commands = [m["message"] for m in messages if m["topic"] == "/cbl/command"
                    and m["message"]["header"]["frame_id"] == "base_link"]
        # One Twist per decision with its setpoints, then the silent camera's hover and the
        # land's zero Twist; the land on /land.
        assert len(report["twists"]) == len(commands) + 2 == summary["processed"] + 2, topic
        for got, want in zip(report["twists"], commands):
            assert abs(got[0] - want["pitch"]) < 1e-6 and abs(got[5] - want["yaw"]) < 1e-6
        assert_lands(report, err)
    # The raw frame's pixels, recorded as PNG, are the camera's (bgr8 read the right way round).
    import io

    from PIL import Image
    from test_ros2_peer import flight_messages
    _, first = flight_messages(out)["/camera/image/compressed"][0]
    assert Image.open(io.BytesIO(bytes(first.data))).convert("RGB").tobytes() == image.tobytes()


def test_tello_and_mavros_land_services_on_fast_dds_answer_with_the_enhanced_mapping(
        cbl_bin, fastdds_peer, netns, tmp_path):
    jpg, (w, h, bgr), _ = camera_images(cbl_bin, tmp_path)
    code, stdout, err, peer, _ = fly(
        cbl_bin, fastdds_peer, netns, tmp_path,
        ["--source", "ros2", "--vehicle", "tello", "--wait", "20"],
        ["--vehicle", "tello", "--image", bgr, "--raw", w, h, "--frames", "30", "--fps", "15",
         "--listen", "8", "--busy", "1"])
    assert peer.returncode == 0 and code == 0, peer.stderr + err
    summary, report = json.loads(stdout), json.loads(peer.stdout)
    assert [(r["request"]["cmd"], r["answer"]["rc"]) for r in report["requests"]] == \
        [("land", 3), ("land", 1)], report["requests"]
    assert summary["land_not_confirmed"] is None
    assert any("answered \"ok\"" in e for e in summary["source_events"]), summary

    code, stdout, err, peer, _ = fly(
        cbl_bin, fastdds_peer, netns, tmp_path,
        ["--source", "ros2:/camera/image_raw/compressed", "--vehicle", "mavros", "--wait", "20"],
        ["--vehicle", "mavros", "--image", jpg, "--frames", "30", "--fps", "15", "--listen", "8",
         "--refuse", "1"])
    assert peer.returncode == 0 and code == 0, peer.stderr + err
    summary, report = json.loads(stdout), json.loads(peer.stdout)
    assert [r["answer"]["success"] for r in report["requests"]] == [False, True], report
    assert "MAV_RESULT 0 ACCEPTED, attempt 2" in " ".join(summary["source_events"]), summary


def test_a_fast_dds_camera_offering_best_effort_to_a_reliable_subscription_is_named(
        cbl_bin, fastdds_peer, netns, tmp_path):
    jpg, _, _ = camera_images(cbl_bin, tmp_path)
    code, stdout, err, peer, out = fly(
        cbl_bin, fastdds_peer, netns, tmp_path,
        ["--source", "ros2:/camera/image_raw/compressed", "--qos", "reliable", "--wait", "4"],
        ["--image", jpg, "--frames", "1", "--fps", "1", "--listen", "0", "--best-effort",
         "--match-timeout", "6"])
    # The peer never matches (the QoS does not) and gives up; cbl says why, in one line.
    assert code == 1 and stdout == "", err
    lines = [l for l in err.splitlines() if l.strip()]
    assert len(lines) == 1, err
    assert "offers best effort and --qos reliable takes reliable publishers only" in lines[0]
    assert not out.exists() and not out.with_suffix(".mcap.part").exists()


def test_an_ardrone_on_its_own_topics_takes_off_flies_and_lands(
        cbl_bin, fastdds_peer, netns, tmp_path):
    """ardrone_autonomy's names (through ros1_bridge, on Fast DDS): the camera
    /ardrone/front/image_raw (raw), Twists on /cmd_vel, Empty on /ardrone/takeoff and
    /ardrone/land."""
    _, (w, h, bgr), _ = camera_images(cbl_bin, tmp_path)
    code, stdout, err, peer, out = fly(
        cbl_bin, fastdds_peer, netns, tmp_path,
        ["--source", "ros2", "--vehicle", "ardrone", "--takeoff", "--takeoff-wait", "1",
         "--wait", "20"],
        ["--vehicle", "ardrone", "--image", bgr, "--raw", w, h, "--frames", "120", "--fps", "30",
         "--listen", "5"])
    assert peer.returncode == 0 and code == 0, peer.stderr + err
    summary, report = json.loads(stdout), json.loads(peer.stdout)
    assert len(report["takeoffs_at_frame"]) in (1, 2), report
    assert_lands(report, err)
    # The climb's frames (a second of them) are not the flight's.
    assert summary["frames"] <= 120 - report["takeoffs_at_frame"][0] - 25, summary
    assert len(report["twists"]) == summary["processed"] + 2, (summary, len(report["twists"]))
    info = json.loads(run_cbl(cbl_bin, "info", out, "--json").stdout)[0]["metadata"]["cbl.flight"]
    assert (info["ros2_vehicle"], info["ros2_topic"], info["ros2_land_topic"]) == \
        ("ardrone", "/ardrone/front/image_raw", "/ardrone/land"), info


@pytest.fixture(scope="module")
def fastdds_secure(tmp_path_factory):
    return build(tmp_path_factory, "fastdds_secure")


def test_a_keystore_made_by_cbl_secures_fast_dds_and_keeps_out_another_ca(
        cbl_bin, fastdds_secure, netns, tmp_path):
    """`cbl security create-keystore` / `create-enclave`, read by Fast DDS's own DDS Security
    plugins (PKI-DH, Access-Permissions, AES-GCM-GMAC): two enclaves of one keystore
    authenticate each other and every sample passes; an enclave of another keystore (another
    CA) reaches nothing."""
    ks, other = keystores(cbl_bin, tmp_path, ("/cbl/camera", "/cbl/pilot"), "/cbl/camera")

    def exchange(publisher_enclave):
        sub = subprocess.Popen(["ip", "netns", "exec", netns, str(fastdds_secure), "sub",
                                str(ks / "enclaves/cbl/pilot"), "7"],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        pub = subprocess.run(["ip", "netns", "exec", netns, str(fastdds_secure), "pub",
                              str(publisher_enclave), "50"],
                             capture_output=True, text=True, timeout=60)
        out, err = sub.communicate(timeout=60)
        assert sub.returncode == 0, out + err
        assert pub.returncode == 0 and json.loads(pub.stdout)["written"] == 50, pub.stdout
        return json.loads(out)["taken"]

    assert exchange(ks / "enclaves/cbl/camera") == 50
    assert exchange(other / "enclaves/cbl/camera") == 0


def test_a_camera_whose_clock_is_an_hour_behind_is_flown_on_arrival_times(
        cbl_bin, fastdds_peer, netns, tmp_path):
    """A companion computer whose clock was never set stamps its frames in the past. The flight
    is timed on this machine's clock: every frame is flown, taken as captured on arrival, and
    one line says why (the flight used to end at once, its time limit long past, no frame
    flown)."""
    jpg, _, _ = camera_images(cbl_bin, tmp_path)
    code, stdout, err, peer, out = fly(
        cbl_bin, fastdds_peer, netns, tmp_path,
        ["--source", "ros2:/camera/image_raw/compressed", "--qos", "reliable", "--wait", "20"],
        ["--image", jpg, "--frames", "45", "--fps", "30", "--listen", "5",
         "--stamp-offset", str(-3600 * 10**9)])
    assert peer.returncode == 0, peer.stdout + peer.stderr
    assert code == 3, err  # the source's times are not the camera's: said, exit 3
    summary, report = json.loads(stdout), json.loads(peer.stdout)
    assert summary["frames"] == 45 and summary["ending"] == "source ended", summary
    assert len(report["twists"]) == summary["processed"] + 2, summary
    behind = [d for d in summary["source_damage"] if "behind this machine's clock" in d]
    assert len(behind) == 1 and "3600." in behind[0], summary["source_damage"]
    messages = cbl_messages(cbl_bin, out)
    images = [m for m in messages if m["topic"] == "/camera/image/compressed"]
    # Recorded as captured on arrival: an hour (and the wire's latency) after their stamps.
    stamps = [i["message"]["header"]["stamp"]["sec"] * 10**9
              + i["message"]["header"]["stamp"]["nanosec"] for i in images]
    assert len(stamps) == 45 and stamps == sorted(stamps)
    assert all(0 <= got - sent - 3600 * 10**9 < 10**9
               for got, sent in zip(stamps, report["published"])), (stamps[:3], report["published"][:3])
