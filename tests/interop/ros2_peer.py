"""A ROS 2 camera and vehicle that we did not write: Eclipse Cyclone DDS (PyPI `cyclonedds`),
with ROS 2's DDS type names and topic prefixes, as a drone driver publishes them.

Publishes JPEG frames as sensor_msgs/msg/CompressedImage on rt/camera/image_raw/compressed
(reliable, keep last 5) at a frame rate, once `cbl` has matched, then listens on rt/cmd_vel
(geometry_msgs/msg/Twist) and rt/land (std_msgs/msg/Empty) for a while, and prints one JSON
object: the stamps it published, every Twist it received in order, and how many lands.

With --navigate it is also the navigator that flies (for `cbl fly --shadow`): after each
frame it publishes a Twist of its own on rt/cmd_vel, and after the last one a land on rt/land;
the JSON then has the Twists it sent too.

With --listen-state it also subscribes to what the navigator publishes about itself
(/cbl/estimate, /cbl/command, /cbl/image_annotations, /diagnostics) and reports it.

--best-effort publishes the camera best effort, as a sensor-data camera does (nothing lost is
sent again). --big-at I sends frame I as a 10 MB JPEG (a valid header, then padding); --burst-at I --burst N
sends N frames back to back at frame I, as fast as the writer takes them.

    python ros2_peer.py FRAME.jpg... --frames 60 --fps 30 --listen 5 [--navigate]
        [--big-at I] [--burst-at I --burst N]
"""

import argparse
import json
import sys
import time
from dataclasses import dataclass

import cyclonedds.idl.annotations as annotate
from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import float32, float64, int32, sequence, uint8, uint32, uint64
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration


@dataclass
@annotate.final
class Time_(IdlStruct, typename="builtin_interfaces.msg.dds_.Time_"):
    sec: int32
    nanosec: uint32


@dataclass
@annotate.final
class Header_(IdlStruct, typename="std_msgs.msg.dds_.Header_"):
    stamp: Time_
    frame_id: str


@dataclass
@annotate.final
class CompressedImage_(IdlStruct, typename="sensor_msgs.msg.dds_.CompressedImage_"):
    header: Header_
    format: str
    data: sequence[uint8]


@dataclass
@annotate.final
class Vector3_(IdlStruct, typename="geometry_msgs.msg.dds_.Vector3_"):
    x: float64
    y: float64
    z: float64


@dataclass
@annotate.final
class Twist_(IdlStruct, typename="geometry_msgs.msg.dds_.Twist_"):
    linear: Vector3_
    angular: Vector3_


@dataclass
@annotate.final
class Empty_(IdlStruct, typename="std_msgs.msg.dds_.Empty_"):
    structure_needs_at_least_one_member: uint8


@dataclass
@annotate.final
class CblEstimate_(IdlStruct, typename="cbl_msgs.msg.dds_.CblEstimate_"):
    header: Header_
    frame_seq: uint64
    angle_rad: float64
    distance_evaluated: bool
    distance: float64


@dataclass
@annotate.final
class ControlCommand_(IdlStruct, typename="cbl_msgs.msg.dds_.ControlCommand_"):
    header: Header_
    frame_seq: uint64
    action: uint8
    pitch: float32
    roll: float32
    yaw: float32
    out_of_bounds_s: float64


@dataclass
@annotate.final
class Point2_(IdlStruct, typename="foxglove_msgs.msg.dds_.Point2_"):
    x: float64
    y: float64


@dataclass
@annotate.final
class Color_(IdlStruct, typename="foxglove_msgs.msg.dds_.Color_"):
    r: float64
    g: float64
    b: float64
    a: float64


@dataclass
@annotate.final
class CircleAnnotation_(IdlStruct, typename="foxglove_msgs.msg.dds_.CircleAnnotation_"):
    timestamp: Time_
    position: Point2_
    diameter: float64
    thickness: float64
    fill_color: Color_
    outline_color: Color_


@dataclass
@annotate.final
class PointsAnnotation_(IdlStruct, typename="foxglove_msgs.msg.dds_.PointsAnnotation_"):
    timestamp: Time_
    type: uint8
    points: sequence[Point2_]
    outline_color: Color_
    outline_colors: sequence[Color_]
    fill_color: Color_
    thickness: float64


@dataclass
@annotate.final
class TextAnnotation_(IdlStruct, typename="foxglove_msgs.msg.dds_.TextAnnotation_"):
    timestamp: Time_
    position: Point2_
    text: str
    font_size: float64
    text_color: Color_
    background_color: Color_


@dataclass
@annotate.final
class ImageAnnotations_(IdlStruct, typename="foxglove_msgs.msg.dds_.ImageAnnotations_"):
    circles: sequence[CircleAnnotation_]
    points: sequence[PointsAnnotation_]
    texts: sequence[TextAnnotation_]


@dataclass
@annotate.final
class KeyValue_(IdlStruct, typename="diagnostic_msgs.msg.dds_.KeyValue_"):
    key: str
    value: str


@dataclass
@annotate.final
class DiagnosticStatus_(IdlStruct, typename="diagnostic_msgs.msg.dds_.DiagnosticStatus_"):
    level: uint8
    name: str
    message: str
    hardware_id: str
    values: sequence[KeyValue_]


@dataclass
@annotate.final
class DiagnosticArray_(IdlStruct, typename="diagnostic_msgs.msg.dds_.DiagnosticArray_"):
    header: Header_
    status: sequence[DiagnosticStatus_]


def ns(t) -> int:
    return t.sec * 1_000_000_000 + t.nanosec


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("frames_jpeg", nargs="+")
    parser.add_argument("--frames", type=int, default=60)
    parser.add_argument("--fps", type=float, default=30.0)
    parser.add_argument("--listen", type=float, default=5.0)
    parser.add_argument("--match-timeout", type=float, default=15.0)
    parser.add_argument("--navigate", action="store_true")
    parser.add_argument("--listen-state", action="store_true")
    parser.add_argument("--big-at", type=int, default=-1)
    parser.add_argument("--burst-at", type=int, default=-1)
    parser.add_argument("--burst", type=int, default=0)
    parser.add_argument("--restart-at", type=int, default=-1,
                        help="at frame I, the camera restarts: a new participant and writer "
                             "(new GUID, sequence numbers from 1), the old ones deleted")
    parser.add_argument("--best-effort", action="store_true",
                        help="publish the camera best effort (a sensor-data camera)")
    args = parser.parse_args()
    jpegs = [open(p, "rb").read() for p in args.frames_jpeg]

    xcdr1 = Policy.DataRepresentation(use_cdrv0_representation=True)
    camera_reliability = (Policy.Reliability.BestEffort if args.best_effort
                          else Policy.Reliability.Reliable(duration(seconds=1)))
    camera_qos = Qos(camera_reliability, Policy.History.KeepLast(5), Policy.Durability.Volatile,
                     xcdr1)
    command_qos = Qos(Policy.Reliability.Reliable(duration(seconds=1)),
                      Policy.History.KeepAll, Policy.Durability.Volatile, xcdr1)
    dp = DomainParticipant(0)
    camera = DataWriter(dp, Topic(dp, "rt/camera/image_raw/compressed", CompressedImage_,
                                  qos=camera_qos), qos=camera_qos)
    twists = DataReader(dp, Topic(dp, "rt/cmd_vel", Twist_, qos=command_qos), qos=command_qos)
    lands = DataReader(dp, Topic(dp, "rt/land", Empty_, qos=command_qos), qos=command_qos)
    takeoffs = DataReader(dp, Topic(dp, "rt/takeoff", Empty_, qos=command_qos), qos=command_qos)
    state_readers = {}
    if args.listen_state:
        for name, kind in (("rt/cbl/estimate", CblEstimate_), ("rt/cbl/command", ControlCommand_),
                           ("rt/cbl/image_annotations", ImageAnnotations_),
                           ("rt/diagnostics", DiagnosticArray_)):
            state_readers[name] = DataReader(dp, Topic(dp, name, kind, qos=command_qos),
                                             qos=command_qos)
    state = {"estimates": [], "commands": [], "annotations": [], "diagnostics": []}
    navigator = lander = None
    if args.navigate:
        navigator = DataWriter(dp, Topic(dp, "rt/cmd_vel", Twist_, qos=command_qos),
                               qos=command_qos)
        lander = DataWriter(dp, Topic(dp, "rt/land", Empty_, qos=command_qos), qos=command_qos)
    sent = []

    received, land_count, takeoff_at = [], 0, []

    def drain():
        nonlocal land_count
        takeoff_at.extend(len(published) for e in takeoffs.take(N=10) if isinstance(e, Empty_))
        # A writer that goes away leaves an InvalidSample (its unregistration): not a message.
        for t in twists.take(N=1000):
            if isinstance(t, Twist_):
                received.append([t.linear.x, t.linear.y, t.linear.z,
                                 t.angular.x, t.angular.y, t.angular.z])
        land_count += sum(isinstance(e, Empty_) for e in lands.take(N=1000))
        for name, reader in state_readers.items():
            for m in reader.take(N=1000):
                if isinstance(m, CblEstimate_):
                    state["estimates"].append([m.frame_seq, ns(m.header.stamp), m.angle_rad])
                elif isinstance(m, ControlCommand_):
                    state["commands"].append([m.frame_seq, m.action, m.header.frame_id])
                elif isinstance(m, ImageAnnotations_):
                    state["annotations"].append({
                        "stamps": [ns(p.timestamp) for p in m.points],
                        "lines": [[[q.x, q.y] for q in p.points] for p in m.points],
                        "types": [p.type for p in m.points],
                        "texts": [t.text for t in m.texts]})
                elif isinstance(m, DiagnosticArray_):
                    state["diagnostics"].append([
                        {"level": s.level, "name": s.name, "message": s.message,
                         "values": {kv.key: kv.value for kv in s.values}} for s in m.status])

    deadline = time.monotonic() + args.match_timeout
    while camera.get_publication_matched_status().current_count == 0:
        if time.monotonic() > deadline:
            print(json.dumps({"error": "cbl never matched the camera topic"}))
            return 1
        time.sleep(0.05)
    published = []
    period = 1.0 / args.fps
    start = time.monotonic()
    big = None

    def publish(data):
        stamp = time.time_ns()
        camera.write(CompressedImage_(
            header=Header_(stamp=Time_(sec=stamp // 1_000_000_000,
                                       nanosec=stamp % 1_000_000_000), frame_id="camera"),
            format="jpeg", data=data))
        published.append(stamp)
        return stamp

    frames = [list(j) for j in jpegs]
    restarted = None
    for i in range(args.frames):
        due = start + i * period
        while time.monotonic() < due:
            drain()
            time.sleep(0.002)
        if i == args.restart_at:
            # A camera driver restarted: its writer goes away, a new participant comes.
            import gc
            del camera
            gc.collect()
            camera_dp = DomainParticipant(0)
            camera = DataWriter(camera_dp, Topic(camera_dp, "rt/camera/image_raw/compressed",
                                                 CompressedImage_, qos=camera_qos),
                                qos=camera_qos)
            deadline = time.monotonic() + args.match_timeout
            while camera.get_publication_matched_status().current_count == 0:
                if time.monotonic() > deadline:
                    print(json.dumps({"error": "cbl never matched the restarted camera"}))
                    return 1
                drain()
                time.sleep(0.01)
            restarted = len(published)
        if i == args.big_at:
            big = publish(frames[0] + [0] * (10_000_000 - len(frames[0])))
            # Delivered whole before the next frame can push it out of the keep-last history
            # (a best-effort reader acknowledges nothing: then this only waits).
            camera.wait_for_acks(duration(seconds=3))
        elif i == args.burst_at:
            for k in range(args.burst):
                publish(frames[k % len(frames)])
        else:
            publish(frames[i % len(frames)])
        if navigator is not None:
            # Forward with a roll, a yaw, a hover, and once a backward pitch (which Algorithm 1
            # never sends): distinct values, so each one can be found again.
            kind = i % 4
            twist = [0.2 + i * 0.001, [0.1, 0.0, 0.0, 0.0][kind], 0.0, 0.0, 0.0,
                     [0.0, -0.4, 0.0, 0.0][kind]]
            if kind == 2:
                twist = [0.0] * 6
            if i == 7:
                twist = [-0.1, 0.0, 0.0, 0.0, 0.0, 0.0]
            time.sleep(0.003)  # the navigator's "inference"
            navigator.write(Twist_(linear=Vector3_(*twist[:3]), angular=Vector3_(*twist[3:])))
            sent.append(twist)
    if lander is not None:
        lander.write(Empty_(structure_needs_at_least_one_member=0))
    end = time.monotonic() + args.listen
    while time.monotonic() < end:
        drain()
        time.sleep(0.01)
    drain()
    print(json.dumps({"published": published, "twists": received, "lands": land_count,
                      "sent": sent, "big": big, "state": state, "restarted": restarted,
                      "takeoffs_at_frame": takeoff_at}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
