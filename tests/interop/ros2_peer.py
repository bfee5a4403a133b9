"""A ROS 2 camera and vehicle that we did not write: Eclipse Cyclone DDS (PyPI `cyclonedds`),
with ROS 2's DDS type names and topic prefixes, as a drone driver publishes them.

Publishes JPEG frames as sensor_msgs/msg/CompressedImage on rt/camera/image_raw/compressed
(reliable, keep last 5) at a frame rate, once `cbl` has matched, then listens on rt/cmd_vel
(geometry_msgs/msg/Twist) and rt/land (std_msgs/msg/Empty) for a while, and prints one JSON
object: the stamps it published, every Twist it received in order, and how many lands.

With --navigate it is also the navigator that flies (for `cbl fly --shadow`): after each
frame it publishes a Twist of its own on rt/cmd_vel, and after the last one a land on rt/land;
the JSON then has the Twists it sent too.

--big-at I sends frame I as a 10 MB JPEG (a valid header, then padding); --burst-at I --burst N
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
from cyclonedds.idl.types import float64, int32, sequence, uint8, uint32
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


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("frames_jpeg", nargs="+")
    parser.add_argument("--frames", type=int, default=60)
    parser.add_argument("--fps", type=float, default=30.0)
    parser.add_argument("--listen", type=float, default=5.0)
    parser.add_argument("--match-timeout", type=float, default=15.0)
    parser.add_argument("--navigate", action="store_true")
    parser.add_argument("--big-at", type=int, default=-1)
    parser.add_argument("--burst-at", type=int, default=-1)
    parser.add_argument("--burst", type=int, default=0)
    args = parser.parse_args()
    jpegs = [open(p, "rb").read() for p in args.frames_jpeg]

    xcdr1 = Policy.DataRepresentation(use_cdrv0_representation=True)
    camera_qos = Qos(Policy.Reliability.Reliable(duration(seconds=1)),
                     Policy.History.KeepLast(5), Policy.Durability.Volatile, xcdr1)
    command_qos = Qos(Policy.Reliability.Reliable(duration(seconds=1)),
                      Policy.History.KeepAll, Policy.Durability.Volatile, xcdr1)
    dp = DomainParticipant(0)
    camera = DataWriter(dp, Topic(dp, "rt/camera/image_raw/compressed", CompressedImage_,
                                  qos=camera_qos), qos=camera_qos)
    twists = DataReader(dp, Topic(dp, "rt/cmd_vel", Twist_, qos=command_qos), qos=command_qos)
    lands = DataReader(dp, Topic(dp, "rt/land", Empty_, qos=command_qos), qos=command_qos)
    navigator = lander = None
    if args.navigate:
        navigator = DataWriter(dp, Topic(dp, "rt/cmd_vel", Twist_, qos=command_qos),
                               qos=command_qos)
        lander = DataWriter(dp, Topic(dp, "rt/land", Empty_, qos=command_qos), qos=command_qos)
    sent = []

    received, land_count = [], 0

    def drain():
        nonlocal land_count
        # A writer that goes away leaves an InvalidSample (its unregistration): not a message.
        for t in twists.take(N=1000):
            if isinstance(t, Twist_):
                received.append([t.linear.x, t.linear.y, t.linear.z,
                                 t.angular.x, t.angular.y, t.angular.z])
        land_count += sum(isinstance(e, Empty_) for e in lands.take(N=1000))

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
    for i in range(args.frames):
        due = start + i * period
        while time.monotonic() < due:
            drain()
            time.sleep(0.002)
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
                      "sent": sent, "big": big}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
