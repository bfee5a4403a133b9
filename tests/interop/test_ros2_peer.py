"""`cbl fly --source ros2:…` against a ROS 2 peer we did not write (Eclipse Cyclone DDS, PyPI
`cyclonedds`; ros2_peer.py): every frame the peer publishes is recorded, and the commands the
peer receives are the commands recorded, in order and value, then the hover and the land of a
camera that fell silent.

DDS discovery never leaves the machine: both peers run inside a network namespace this test
makes (root and `ip` needed; without them the test is skipped and says why)."""

import json
import os
import shutil
import subprocess
import sys
import uuid
from pathlib import Path

import pytest

from conftest import assert_lands, cbl_messages, run_cbl

HERE = Path(__file__).resolve().parent


def can_make_namespaces() -> bool:
    return os.geteuid() == 0 and shutil.which("ip") is not None


@pytest.fixture
def netns():
    if not can_make_namespaces():
        pytest.skip("a network namespace for DDS needs root and iproute2 (`ip`)")
    name = f"cbl-py-{uuid.uuid4().hex[:8]}"
    subprocess.run(["ip", "netns", "add", name], check=True)
    try:
        for args in (["link", "set", "lo", "up"], ["link", "set", "lo", "multicast", "on"],
                     ["route", "add", "224.0.0.0/4", "dev", "lo"]):
            subprocess.run(["ip", "-n", name, *args], check=True)
        yield name
    finally:
        subprocess.run(["ip", "netns", "del", name], check=False)


def test_a_cyclone_dds_camera_is_flown_and_its_vehicle_gets_every_command(cbl_bin, netns, tmp_path):
    frames = []
    for i, (y, yaw) in enumerate([(0.0, "0deg"), (0.3, "-6deg"), (-0.3, "6deg")]):
        jpg = tmp_path / f"frame{i}.jpg"
        run_cbl(cbl_bin, "sim", "frame", "--y", y, "--yaw", yaw, "-o", jpg)
        frames.append(jpg)
    out = tmp_path / "cyclone.mcap"
    env = {k: v for k, v in os.environ.items() if k != "ROS_DOMAIN_ID"}
    fly = subprocess.Popen(
        ["ip", "netns", "exec", netns, str(cbl_bin), "fly", "--source",
         "ros2:/camera/image_raw/compressed", "--qos", "reliable", "--wait", "20",
         "--duration", "60", "-o", str(out), "--json"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    peer = subprocess.run(
        ["ip", "netns", "exec", netns, sys.executable, str(HERE / "ros2_peer.py"),
         *map(str, frames), "--frames", "60", "--fps", "30", "--listen", "5", "--listen-state"],
        capture_output=True, text=True, timeout=120, env=env)
    fly_out, fly_err = fly.communicate(timeout=60)
    assert peer.returncode == 0, peer.stdout + peer.stderr
    assert fly.returncode in (0, 3), fly_err
    report = json.loads(peer.stdout)
    summary = json.loads(fly_out)
    # The camera fell silent: hover, then land, and the flight ended.
    assert summary["ending"] == "source ended", summary
    assert "hover sent" in fly_err and "land sent" in fly_err, fly_err
    assert [e.split(":")[0] for e in summary["source_events"]] == ["LINK_LOST", "LAND"], summary

    messages = cbl_messages(cbl_bin, out)
    images = [m for m in messages if m["topic"] == "/camera/image/compressed"]
    stamps = [m["message"]["header"]["stamp"] for m in images]
    recorded = [s["sec"] * 1_000_000_000 + s["nanosec"] for s in stamps]
    assert recorded == report["published"], "every published frame is recorded, in order"
    assert summary["frames"] == len(report["published"]) == 60

    all_commands = [m["message"] for m in messages if m["topic"] == "/cbl/command"]
    commands = [c for c in all_commands if c["header"]["frame_id"] == "base_link"]
    assert len(commands) == summary["processed"] > 0
    # The ground station's own commands are in the command log too, after the decisions:
    # the hover of the silent camera, then the land (HOVER = 0, LAND = 6).
    station = [c for c in all_commands if c["header"]["frame_id"] == "ground_station"]
    assert [c["action"] for c in station] == [0, 6], station
    assert all_commands[-2:] == station
    twists = report["twists"]
    # One Twist per decision, in order, with the decision's setpoints (recorded as float32);
    # then the hover of the silent camera and the zero Twist that goes with the land.
    assert len(twists) == len(commands) + 2, (len(twists), len(commands))
    for sent, command in zip(twists, commands):
        assert sent[2:5] == [0.0, 0.0, 0.0]
        for got, want in ((sent[0], command["pitch"]), (sent[1], command["roll"]),
                          (sent[5], command["yaw"])):
            assert abs(got - want) < 1e-6, (sent, command)
    assert twists[-2:] == [[0.0] * 6, [0.0] * 6]
    assert_lands(report, fly_err)
    kinds = [m["message"]["kind"] for m in messages if m["topic"] == "/cbl/event"]
    assert 10 in kinds, kinds  # LINK_LOST, logged in the file
    info = json.loads(run_cbl(cbl_bin, "info", out, "--json").stdout)
    flight = info[0]["metadata"]["cbl.flight"]
    assert flight["source"] == "ros2" and flight["ros2_qos"].startswith("reliable")

    # The navigator's state, as a Cyclone DDS subscriber takes it: every estimate and decision
    # of the file, stamped with its frame's header; the CBL over the image for each decision;
    # /diagnostics once a second.
    state = report["state"]
    estimates = [m["message"] for m in messages if m["topic"] == "/cbl/estimate"]
    assert [[e["frame_seq"], e["angle_rad"]] for e in estimates] == \
        [[seq, angle] for seq, _, angle in state["estimates"]]
    by_frame = {m["sequence"]: m["message"]["header"]["stamp"]
                for m in images}
    for seq, stamp, _ in state["estimates"]:
        want = by_frame[seq]
        assert stamp == want["sec"] * 1_000_000_000 + want["nanosec"]
    assert [[c["frame_seq"], c["action"], c["header"]["frame_id"]] for c in all_commands] == \
        state["commands"]
    assert len(state["annotations"]) == len(commands)
    stamps = {stamp for _, stamp, _ in state["estimates"]}
    for a in state["annotations"]:
        assert a["types"] == [4, 4] and set(a["stamps"]) <= stamps, a  # LINE_LIST: guides, CBL
        (u0, v0), (u1, v1) = a["lines"][1]
        assert 0 <= u0 <= 320 and v0 == 90 and v1 == 180, a  # from the vanishing point down
        assert a["texts"][0].startswith("θ "), a
    diagnostics = state["diagnostics"]
    assert len(diagnostics) >= 1, state
    status = diagnostics[0][0]
    assert status["name"] == "cbl: navigator"
    assert set(status["values"]) >= {"frame_rate_hz", "decision_rate_hz", "latency_p50_ms",
                                      "link", "frames_lost"}
    assert any(float(d[0]["values"]["frame_rate_hz"]) > 20 for d in diagnostics), diagnostics
    assert summary["state_published"]["dropped"] == 0, summary


def flight_messages(path: Path) -> dict:
    """Every message of a flight decoded by the Python `mcap-ros2-support` decoder, by topic."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    by_topic = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, channel, message, decoded in reader.iter_decoded_messages():
            by_topic.setdefault(channel.topic, []).append((message.log_time, decoded))
    return by_topic


def test_a_shadow_of_a_cyclone_dds_navigator_records_what_it_flew_and_sends_nothing(
        cbl_bin, netns, tmp_path):
    frames = []
    for i, (y, yaw) in enumerate([(0.0, "0deg"), (0.3, "-6deg"), (-0.3, "6deg")]):
        jpg = tmp_path / f"frame{i}.jpg"
        run_cbl(cbl_bin, "sim", "frame", "--y", y, "--yaw", yaw, "-o", jpg)
        frames.append(jpg)
    out = tmp_path / "shadow.mcap"
    env = {k: v for k, v in os.environ.items() if k != "ROS_DOMAIN_ID"}
    fly = subprocess.Popen(
        ["ip", "netns", "exec", netns, str(cbl_bin), "fly", "--source",
         "ros2:/camera/image_raw/compressed", "--shadow", "--wait", "20",
         "--duration", "60", "-o", str(out), "--json"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    peer = subprocess.run(
        ["ip", "netns", "exec", netns, sys.executable, str(HERE / "ros2_peer.py"),
         *map(str, frames), "--frames", "40", "--fps", "30", "--listen", "3", "--navigate",
         "--listen-state"],
        capture_output=True, text=True, timeout=120, env=env)
    fly_out, fly_err = fly.communicate(timeout=60)
    assert peer.returncode == 0, peer.stdout + peer.stderr
    assert fly.returncode in (0, 3), fly_err
    report = json.loads(peer.stdout)
    summary = json.loads(fly_out)
    # The navigator landed the vehicle: the shadow's flight ends with it.
    assert summary["ending"] == "landed by the navigator that flew", (summary, fly_err)
    assert summary["landed"] is True
    assert summary["shadow"] is True and summary["processed"] > 0
    # The shadow published nothing: every Twist on the wire is one the navigator sent, and the
    # only land is the navigator's.
    assert all(t in report["sent"] for t in report["twists"]), report
    assert report["lands"] <= 1
    # Nor its state (a shadow publishes it only with --publish-state).
    assert report["state"] == {"estimates": [], "commands": [], "annotations": [],
                               "diagnostics": []}, report["state"]
    assert summary["state_published"] is None

    messages = flight_messages(out)
    flown = [m for _, m in messages["/cbl/flown_command"]]
    twists = [m for m in flown if not m.land]
    assert [[t.twist.linear.x, t.twist.linear.y, t.twist.linear.z, t.twist.angular.x,
             t.twist.angular.y, t.twist.angular.z] for t in twists] == report["sent"], \
        "every Twist the navigator sent is recorded, in order, exactly"
    assert [m.land for m in flown][-1] is True and sum(m.land for m in flown) == 1
    # Every channel of the file decodes with the Python decoder, the shadow's too.
    assert {"/camera/image/compressed", "/cbl/estimate", "/cbl/command", "/cbl/timing",
            "/cbl/event", "/cbl/flown_command"} <= set(messages)
    # And `cbl compare` of the shadow alone pairs its decisions with what flew; the backward
    # pitch is no action of Algorithm 1 and is left out.
    compare = json.loads(run_cbl(cbl_bin, "compare", out, "--json").stdout)
    assert compare["shadow"]["paired"] > 0
    assert compare["shadow"]["flown_not_an_action"] >= 1
    assert 0.0 <= compare["command_agreement"] <= 1.0


def fly_a_burst_and_a_big_frame(cbl_bin, netns, tmp_path, qos):
    """Flies the peer's camera with a 10 MB frame at 10 and a burst of 60 frames at 20; returns
    what was published, recorded, dropped by the recorder, counted as lost, and the warnings."""
    jpg = tmp_path / "frame.jpg"
    run_cbl(cbl_bin, "sim", "frame", "-o", jpg)
    out = tmp_path / f"burst-{qos}.mcap"
    env = {k: v for k, v in os.environ.items() if k != "ROS_DOMAIN_ID"}
    fly = subprocess.Popen(
        ["ip", "netns", "exec", netns, str(cbl_bin), "fly", "--source",
         "ros2:/camera/image_raw/compressed", "--qos", qos, "--wait", "20",
         "--duration", "60", "-o", str(out), "--json"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    peer = subprocess.run(
        ["ip", "netns", "exec", netns, sys.executable, str(HERE / "ros2_peer.py"), str(jpg),
         "--frames", "40", "--fps", "30", "--listen", "4", "--big-at", "10",
         "--burst-at", "20", "--burst", "60"],
        capture_output=True, text=True, timeout=120, env=env)
    fly_out, fly_err = fly.communicate(timeout=60)
    assert peer.returncode == 0, peer.stdout + peer.stderr
    # Frames were lost or not taken: exit 3, and the file is complete.
    assert fly.returncode == 3, fly_err
    report = json.loads(peer.stdout)
    summary = json.loads(fly_out)
    messages = cbl_messages(cbl_bin, out)
    stamps = [m["message"]["header"]["stamp"] for m in messages
              if m["topic"] == "/camera/image/compressed"]
    recorded = [s["sec"] * 1_000_000_000 + s["nanosec"] for s in stamps]
    events = [m["message"] for m in messages if m["topic"] == "/cbl/event"]
    warnings = [e["detail"] for e in events if e["kind"] == 9]  # WARNING
    dropped = sum(e["kind"] == 4 for e in events)  # FRAME_DROPPED by the recorder
    lost = sum(int(w.split(": ")[2].split(" frames lost")[0]) for w in warnings
               if "frames lost before they were taken" in w)
    too_big = [w for w in warnings if "10000000 bytes, over the 8 MiB limit" in w]
    assert summary["frames"] == len(recorded) + dropped
    assert recorded == sorted(recorded) and set(recorded) <= set(report["published"])
    assert report["big"] not in recorded
    return report, recorded, dropped, lost, too_big


def test_a_burst_and_a_10_mb_frame_are_accounted_for_never_silently_lost(cbl_bin, netns, tmp_path):
    # Reliable: the 10 MB frame arrives and is refused with a warning naming its size; nothing
    # else is lost.
    report, recorded, dropped, lost, too_big = fly_a_burst_and_a_big_frame(
        cbl_bin, netns, tmp_path, "reliable")
    published = report["published"]
    assert len(published) == 39 + 60
    assert len(too_big) == 1
    assert len(recorded) + dropped + lost + 1 == len(published), (len(recorded), dropped, lost)
    # Best effort: a frame that does not arrive whole (the 10 MB one's fragments) is a gap in
    # the publisher's sequence numbers, counted; every published frame is still accounted for.
    report, recorded, dropped, lost, too_big = fly_a_burst_and_a_big_frame(
        cbl_bin, netns, tmp_path, "best-effort")
    published = report["published"]
    assert len(recorded) + dropped + lost + len(too_big) == len(published), \
        (len(recorded), dropped, lost, len(too_big))
    assert lost + len(too_big) >= 1


@pytest.mark.parametrize("percent", [5, 20])
def test_a_lossy_link_is_flown_its_loss_reported_as_a_rate_and_the_land_arrives(
        cbl_bin, netns, tmp_path, percent):
    """5 or 20 % of the namespace's UDP datagrams dropped at random (nftables), a best-effort camera
    (sensor data: nothing is sent again): the flight goes on,
    the loss is a rate on stderr once per interval (not a line per gap) and each gap a WARNING
    event in the file, and the land (reliable) still reaches the vehicle."""
    if shutil.which("nft") is None:
        pytest.skip("random datagram loss needs nftables (`nft`)")
    # On input: a datagram dropped on output fails the sender's sendmsg, and it sends it again.
    rules = ["add table inet loss",
             "add chain inet loss in { type filter hook input priority 0 ; }",
             f"add rule inet loss in meta l4proto udp numgen random mod 100 < {percent} drop"]
    for rule in rules:
        subprocess.run(["ip", "netns", "exec", netns, "nft", *rule.split()], check=True)
    # Discovery itself goes through the loss: slower at 20 %.
    code, summary, fly_err, report, out = lossy_flight(
        cbl_bin, netns, tmp_path, ["--frames", "240", "--listen", "8"], wait=40)
    assert code == 3, fly_err  # data lost: the frames on the wire
    assert report["lands"] >= 1, (fly_err, report["lands"])  # reliable: repaired through the loss
    link = summary["link"]
    # A frame is one datagram or a few: lost about as often as a datagram, or more.
    assert link["frames_lost"] > 0, link
    assert 0.3 * percent / 100 < link["loss_rate"] < 3 * percent / 100, link
    assert link["frames_received"] == summary["frames"], (link, summary)
    assert link["frames_received"] + link["frames_lost"] <= len(report["published"]) == 240
    # The rate once per interval while frames flowed (8 s of them), and the total once.
    rates = [l for l in fly_err.splitlines() if "frames lost in the last" in l]
    assert 1 <= len(rates) <= 2, fly_err
    totals = [l for l in fly_err.splitlines() if "frames lost before they were taken" in l]
    assert len(totals) == 1 and f"{link['frames_lost']} of " in totals[0], fly_err
    # Each gap is a WARNING event in the file; their counts add up to the total.
    events = [m["message"] for m in cbl_messages(cbl_bin, out) if m["topic"] == "/cbl/event"]
    gaps = [int(e["detail"].split(": ")[2].split(" frames lost")[0]) for e in events
            if e["kind"] == 9 and "frames lost before they were taken" in e["detail"]]
    assert len(gaps) == link["gaps"] and sum(gaps) == link["frames_lost"], (gaps, link)


def lossy_flight(cbl_bin, netns, tmp_path, peer_args, fly_args=(), during=None, wait=20):
    """cbl against ros2_peer.py (a best-effort camera, 30 frames/s); `during(peer)` runs while
    the peer publishes; both give discovery `wait` seconds. (exit code, summary, stderr, peer
    report, file)."""
    import threading
    jpg = tmp_path / "frame.jpg"
    run_cbl(cbl_bin, "sim", "frame", "-o", jpg)
    out = tmp_path / "flight.mcap"
    env = {k: v for k, v in os.environ.items() if k != "ROS_DOMAIN_ID"}
    fly = subprocess.Popen(
        ["ip", "netns", "exec", netns, str(cbl_bin), "fly", "--source",
         "ros2:/camera/image_raw/compressed", "--wait", str(wait), "--duration", "60", "-o",
         str(out), "--json", *fly_args],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    peer = subprocess.Popen(
        ["ip", "netns", "exec", netns, sys.executable, str(HERE / "ros2_peer.py"), str(jpg),
         "--fps", "30", "--best-effort", "--match-timeout", str(wait), *peer_args],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    worker = threading.Thread(target=during, args=(peer,)) if during else None
    if worker:
        worker.start()
    peer_out, peer_err = peer.communicate(timeout=120)
    if worker:
        worker.join()
    fly_out, fly_err = fly.communicate(timeout=60)
    assert peer.returncode == 0, peer_out + peer_err
    return fly.returncode, json.loads(fly_out), fly_err, json.loads(peer_out), out


def test_a_camera_restarted_mid_flight_new_guid_and_sequence_numbers_is_taken_on(
        cbl_bin, netns, tmp_path):
    """The camera's driver restarts: a new participant and writer, sequence numbers from 1 —
    not out of order, not a gap; the new writer's first frames, sent before cbl's reader
    matched it (best effort: never delivered), are counted lost, never silently missing."""
    # The peer listens past cbl's land (3 s of --link-timeout, then 2 s).
    code, summary, err, report, out = lossy_flight(
        cbl_bin, netns, tmp_path, ["--frames", "120", "--restart-at", "60", "--listen", "8"],
        fly_args=["--link-timeout", "3"])
    assert code in (0, 3), err
    assert report["restarted"] == 60, report
    messages = cbl_messages(cbl_bin, out)
    stamps = [m["message"]["header"]["stamp"] for m in messages
              if m["topic"] == "/camera/image/compressed"]
    recorded = [s["sec"] * 1_000_000_000 + s["nanosec"] for s in stamps]
    published = report["published"]
    assert recorded == [s for s in published if s in set(recorded)], "in order"
    missing = [i for i, s in enumerate(published) if s not in set(recorded)]
    link = summary["link"]
    # Only frames of the new writer before it was matched can be missing, and each is counted.
    assert all(60 <= i < 65 for i in missing), missing
    assert link["frames_lost"] == len(missing) and link["frames_received"] == len(recorded)
    assert (code == 3) == bool(missing), (code, missing)
    assert all("started mid-flight" in d for d in summary["source_damage"]), summary
    assert_lands(report, err)


def test_a_partition_shorter_than_the_land_delay_hovers_resumes_and_counts_the_gap(
        cbl_bin, netns, tmp_path):
    """Every datagram dropped for 2 s mid-flight: the vehicle is told to hover (LINK_LOST),
    frames come back (LINK_RESTORED), the frames of the partition are counted lost, nothing
    hangs, and the land at the end arrives."""
    import time

    def partition(peer):
        time.sleep(4.0)  # the peer's start-up and 2 s of frames
        subprocess.run(["ip", "netns", "exec", netns, "nft", "add", "table", "inet", "cut"],
                       check=True)
        subprocess.run(["ip", "netns", "exec", netns, "nft", "add", "chain", "inet", "cut",
                        "in", "{", "type", "filter", "hook", "input", "priority", "0", ";",
                        "}"], check=True)
        subprocess.run(["ip", "netns", "exec", netns, "nft", "add", "rule", "inet", "cut", "in",
                        "meta", "l4proto", "udp", "drop"], check=True)
        time.sleep(2.0)
        subprocess.run(["ip", "netns", "exec", netns, "nft", "delete", "table", "inet", "cut"],
                       check=True)

    if shutil.which("nft") is None:
        pytest.skip("a partition needs nftables (`nft`)")
    code, summary, err, report, out = lossy_flight(
        cbl_bin, netns, tmp_path, ["--frames", "300", "--listen", "6"], during=partition)
    assert code == 3, err  # the partition's frames are lost
    kinds = [e.split(":")[0] for e in summary["source_events"]]
    assert kinds[:2] == ["LINK_LOST", "LINK_RESTORED"] and kinds[-2:] == ["LINK_LOST", "LAND"], \
        summary
    link = summary["link"]
    # About 2 s of 30 frames/s lost in one gap (a frame or two either side of the cut).
    assert 40 <= link["frames_lost"] <= 80 and link["gaps"] >= 1, link
    assert link["frames_received"] + link["frames_lost"] <= 300
    assert_lands(report, err)


def test_a_take_off_on_a_topic_is_acknowledged_and_the_climb_is_not_the_flight(
        cbl_bin, netns, tmp_path):
    """`--takeoff` with a driver that takes off on a topic (generic, ardrone): one Empty on
    /takeoff once the camera is up, acknowledged by the driver's reader; the frames until the
    climb's end are not the flight's (the first frame recorded is one after it)."""
    code, summary, err, report, out = lossy_flight(
        cbl_bin, netns, tmp_path, ["--frames", "120", "--listen", "5"],
        fly_args=["--takeoff", "--takeoff-wait", "1"])
    assert code == 0, err
    assert len(report["takeoffs_at_frame"]) in (1, 2), report  # first message: twice
    took_off_at = report["takeoffs_at_frame"][0]
    messages = cbl_messages(cbl_bin, out)
    stamps = [m["message"]["header"]["stamp"] for m in messages
              if m["topic"] == "/camera/image/compressed"]
    recorded = [s["sec"] * 1_000_000_000 + s["nanosec"] for s in stamps]
    first = report["published"].index(recorded[0])
    # A second of climb at 30 frames/s after the take-off went out.
    assert first >= took_off_at + 25, (first, took_off_at)
    assert recorded == report["published"][first:first + len(recorded)]
    # Numbered from 0 after the climb, and nothing counted lost for the frames left out.
    assert [m["sequence"] for m in messages if m["topic"] == "/camera/image/compressed"] == \
        list(range(len(recorded)))
    assert summary["link"]["frames_lost"] == 0, summary
    info = json.loads(run_cbl(cbl_bin, "info", out, "--json").stdout)[0]["metadata"]["cbl.flight"]
    assert info["ros2_takeoff"] == "take-off acknowledged; flying after 1.0 s", info
    assert_lands(report, err)
