"""`cbl fly --vehicle tello|mavros|crazyflie` against each driver's interface on the wire
(driver_peer.py: Eclipse Cyclone DDS with rmw_cyclonedds_cpp's service mapping, the topics,
types and services of tello_ros, MAVROS and Crazyswarm2): commands in the driver's units, the
land (and take-off) through its services, a service that refuses, is busy, is silent or is
absent retried and named, and a land not confirmed is exit 1 with the file whole.

Both peers run inside a network namespace this test makes (root and `ip` needed)."""

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import cbl_messages, run_cbl
from test_ros2_peer import netns  # noqa: F401  (the fixture)

HERE = Path(__file__).resolve().parent


def frames(cbl_bin, tmp_path):
    paths = []
    for i, (y, yaw) in enumerate([(0.0, "0deg"), (0.3, "-6deg"), (-0.3, "6deg")]):
        jpg = tmp_path / f"frame{i}.jpg"
        run_cbl(cbl_bin, "sim", "frame", "--y", y, "--yaw", yaw, "-o", jpg)
        paths.append(jpg)
    return paths


def fly(cbl_bin, netns, tmp_path, vehicle, source, fly_args=(), peer_args=()):
    """Runs cbl against the driver's peer; (exit code, summary or None, stderr, peer report,
    output file)."""
    out = tmp_path / f"{vehicle}.mcap"
    env = {k: v for k, v in os.environ.items() if k not in ("ROS_DOMAIN_ID", "RMW_IMPLEMENTATION")}
    pilot = subprocess.Popen(
        ["ip", "netns", "exec", netns, str(cbl_bin), "fly", "--source", source, "--vehicle",
         vehicle, "--rmw", "rmw_cyclonedds_cpp", "--wait", "20", "--duration", "60", "-o",
         str(out), "--json", *fly_args],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    peer = subprocess.run(
        ["ip", "netns", "exec", netns, sys.executable, str(HERE / "driver_peer.py"),
         "--vehicle", vehicle, *map(str, frames(cbl_bin, tmp_path)), "--frames", "30",
         "--fps", "15", "--listen", "9", *peer_args],
        capture_output=True, text=True, timeout=120, env=env)
    stdout, stderr = pilot.communicate(timeout=60)
    assert peer.returncode == 0, peer.stdout + peer.stderr
    summary = json.loads(stdout) if stdout.strip() else None
    return pilot.returncode, summary, stderr, json.loads(peer.stdout), out


def decisions(cbl_bin, out):
    messages = cbl_messages(cbl_bin, out)
    commands = [m["message"] for m in messages if m["topic"] == "/cbl/command"]
    events = [m["message"] for m in messages if m["topic"] == "/cbl/event"]
    return [c for c in commands if c["header"]["frame_id"] == "base_link"], events


def flight_info(cbl_bin, out):
    return json.loads(run_cbl(cbl_bin, "info", out, "--json").stdout)[0]["metadata"]["cbl.flight"]


def gaps_after(commands, start):
    times = [c["t"] for c in commands if c["t"] >= start]
    return [b - a for a, b in zip(times, times[1:])]


def test_a_tello_is_flown_on_its_own_camera_and_landed_through_tello_action(
        cbl_bin, netns, tmp_path):
    code, summary, err, peer, out = fly(cbl_bin, netns, tmp_path, "tello", "ros2",
                                        peer_args=["--busy", "1"])
    assert code in (0, 3), err
    assert summary["land_not_confirmed"] is None, summary
    assert summary["frames"] == peer["published"] == 30, summary
    # The land: once refused as busy (ERROR_BUSY = 3), asked again, taken (OK = 1); the drone
    # then said "ok" on tello_response.
    lands = [r for r in peer["requests"] if r["service"] == "tello_action"]
    assert [(r["request"]["cmd"], r["answer"]["rc"]) for r in lands] == \
        [("land", 3), ("land", 1)], lands
    assert any(e.startswith("LAND:") and "answered \"ok\"" in e
               for e in summary["source_events"]), summary
    # Setpoints in [-1, 1] as they are (tello_driver maps them to the SDK's rc [-100, 100]).
    commands, _ = decisions(cbl_bin, out)
    twists = [c["twist"] for c in peer["commands"]]
    assert len(commands) == summary["processed"] > 0
    for got, want in zip(twists, commands):
        assert abs(got[0] - want["pitch"]) < 1e-6 and abs(got[1] - want["roll"]) < 1e-6
        assert abs(got[5] - want["yaw"]) < 1e-6
    info = flight_info(cbl_bin, out)
    assert info["ros2_vehicle"] == "tello" and info["ros2_topic"] == "/image_raw"
    assert info["ros2_type"] == "sensor_msgs/msg/Image" and info["ros2_rmw"] == "rmw_cyclonedds_cpp"


def test_mavros_gets_velocities_streamed_and_a_refused_land_is_asked_again(
        cbl_bin, netns, tmp_path):
    code, summary, err, peer, out = fly(
        cbl_bin, netns, tmp_path, "mavros", "ros2:/camera/image_raw/compressed",
        fly_args=["--max-speed", "2", "--max-yaw-rate", "0.5"], peer_args=["--refuse", "1"])
    assert code in (0, 3), err
    assert summary["land_not_confirmed"] is None, summary
    lands = [r for r in peer["requests"] if r["service"] == "mavros/cmd/land"]
    assert [(r["answer"]["success"], r["answer"]["result"]) for r in lands] == \
        [(False, 1), (True, 0)], lands
    # Where the vehicle is: NaN latitude, longitude and yaw (MAV_CMD_NAV_LAND's "current").
    request = lands[0]["request"]
    assert all(math.isnan(request[k]) for k in ("yaw", "latitude", "longitude")), request
    assert "TEMPORARILY_REJECTED" not in " ".join(summary["source_events"])
    commands, _ = decisions(cbl_bin, out)
    twists = [c["twist"] for c in peer["commands"]]
    for got, want in zip(twists, commands):
        # m/s and rad/s: the setpoints times --max-speed and --max-yaw-rate.
        assert abs(got[0] - 2 * want["pitch"]) < 1e-6, (got, want)
        assert abs(got[1] - 2 * want["roll"]) < 1e-6 and abs(got[5] - 0.5 * want["yaw"]) < 1e-6
    # PX4 leaves OFFBOARD below 2 Hz: through the camera's silence until the land, setpoints
    # keep coming at 5 Hz.
    silence = [c for c in peer["commands"]
               if peer["frames_end"] + 0.3 <= c["t"] <= lands[0]["t"]]
    assert len(silence) >= 10, silence
    assert max(gaps_after(silence, 0)) < 0.35, gaps_after(silence, 0)
    assert all(c["twist"] == [0.0] * 6 for c in silence[-5:])


def test_a_crazyflie_takes_off_hovers_at_its_height_and_lands_after_notify_setpoints_stop(
        cbl_bin, netns, tmp_path):
    code, summary, err, peer, out = fly(
        cbl_bin, netns, tmp_path, "crazyflie", "ros2:/camera/image_raw/compressed",
        # Five seconds of frames: the take-off takes 2.5 s of them.
        fly_args=["--takeoff", "--hover-height", "0.7"], peer_args=["--frames", "75"])
    assert code in (0, 3), err
    assert summary["land_not_confirmed"] is None, summary
    calls = [(r["service"], r["request"]) for r in peer["requests"]]
    assert [s for s, _ in calls] == \
        ["cf231/takeoff", "cf231/notify_setpoints_stop", "cf231/land"], calls
    takeoff, stop, land = (r for _, r in calls)
    assert abs(takeoff["height"] - 0.7) < 1e-6 and takeoff["duration"]["sec"] == 2
    assert stop["remain_valid_millisecs"] == 100
    assert abs(land["height"] - 0.05) < 1e-6
    # Frames before and during the take-off are not the flight's.
    assert summary["frames"] < peer["published"], summary
    hovers = [c["hover"] for c in peer["commands"]]
    assert hovers and all(abs(h[3] - 0.7) < 1e-6 for h in hovers)
    commands, _ = decisions(cbl_bin, out)
    for got, want in zip(hovers, commands):
        assert abs(got[0] - want["pitch"]) < 1e-6 and abs(got[2] - want["yaw"]) < 1e-6
    assert "ros2_takeoff" in flight_info(cbl_bin, out)


@pytest.mark.parametrize("failure", ["--no-server", "--silent"])
def test_a_land_service_absent_or_silent_is_named_retried_and_exit_1_with_the_file_whole(
        cbl_bin, netns, tmp_path, failure):
    code, summary, err, peer, out = fly(
        cbl_bin, netns, tmp_path, "mavros", "ros2:/camera/image_raw/compressed",
        peer_args=[failure])
    assert code == 1, err
    assert "DANGER" in err and "take it over" in err, err
    why = "no server of /mavros/cmd/land" if failure == "--no-server" else "did not answer"
    assert why in summary["land_not_confirmed"], summary
    assert "asked 3 times" in summary["land_not_confirmed"]
    lands = [r for r in peer["requests"] if r["service"] == "mavros/cmd/land"]
    assert len(lands) == (0 if failure == "--no-server" else 3), lands
    # The vehicle hovers on streamed zero setpoints meanwhile; the file is whole and says so.
    _, events = decisions(cbl_bin, out)
    warnings = [e["detail"] for e in events if e["kind"] == 9]
    assert any("land not confirmed" in w for w in warnings), events
    kinds = [e["kind"] for e in events]
    # Events in the order they happened: LINK_LOST, LAND, the WARNING, then SOURCE_ENDED.
    assert kinds[-4:] == [10, 2, 9, 7], kinds
    stamps = [e["header"]["stamp"]["sec"] * 10**9 + e["header"]["stamp"]["nanosec"]
              for e in events]
    assert stamps == sorted(stamps), events
