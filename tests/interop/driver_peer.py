"""A drone driver's interface on the wire, as the real driver offers it, on Eclipse Cyclone DDS
(PyPI `cyclonedds`) with rmw_cyclonedds_cpp's service mapping (a request header of the client's
GUID and the request's sequence number before the request, echoed before the reply):

* tello (tello_ros): camera sensor_msgs/msg/Image bgr8 on rt/image_raw, Twists on rt/cmd_vel,
  the tello_action service (tello_msgs/srv/TelloAction), answers on rt/tello_response;
* mavros (MAVROS): Twists on rt/mavros/setpoint_velocity/cmd_vel_unstamped (best effort, as
  MAVROS subscribes), the land service rt/mavros/cmd/land (mavros_msgs/srv/CommandTOL);
* crazyflie (Crazyswarm2): crazyflie_interfaces/msg/Hover on rt/cf231/cmd_hover, the
  services cf231/notify_setpoints_stop, cf231/land and cf231/takeoff;

the camera of mavros and crazyflie: sensor_msgs/msg/CompressedImage on
rt/camera/image_raw/compressed. Publishes --frames frames at --fps once `cbl` has matched the
camera, keeps serving for --listen seconds, and prints one JSON object: the commands received
(with when), every service request (service, fields, when) and what it answered.

--busy N / --refuse N: the first N land requests are answered ERROR_BUSY (tello) or
success=false, MAV_RESULT 1 (mavros); --no-server: no land service at all; --silent: the land
service takes requests and never answers.

    python driver_peer.py --vehicle tello FRAME.jpg... --frames 45 --fps 15 --listen 8
"""

import argparse
import io
import json
import sys
import time
from dataclasses import dataclass

import cyclonedds.idl.annotations as annotate
from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import float32, int32, int64, sequence, uint8, uint32, uint64
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration
from PIL import Image as PilImage

from ros2_peer import CompressedImage_, Header_, Time_, Twist_


@dataclass
@annotate.final
class Image_(IdlStruct, typename="sensor_msgs.msg.dds_.Image_"):
    header: Header_
    height: uint32
    width: uint32
    encoding: str
    is_bigendian: uint8
    step: uint32
    data: sequence[uint8]


@dataclass
@annotate.final
class Hover_(IdlStruct, typename="crazyflie_interfaces.msg.dds_.Hover_"):
    header: Header_
    vx: float32
    vy: float32
    yaw_rate: float32
    z_distance: float32


@dataclass
@annotate.final
class TelloResponse_(IdlStruct, typename="tello_msgs.msg.dds_.TelloResponse_"):
    rc: uint8
    str: str


# rmw_cyclonedds_cpp: every request and reply starts with cdds_request_header_t
# {uint64 guid; int64 seq;}; the reply echoes the request's.
@dataclass
@annotate.final
class TelloActionRequest_(IdlStruct, typename="tello_msgs.srv.dds_.TelloAction_Request_"):
    client_guid: uint64
    seq: int64
    cmd: str


@dataclass
@annotate.final
class TelloActionReply_(IdlStruct, typename="tello_msgs.srv.dds_.TelloAction_Response_"):
    client_guid: uint64
    seq: int64
    rc: uint8


@dataclass
@annotate.final
class CommandTolRequest_(IdlStruct, typename="mavros_msgs.srv.dds_.CommandTOL_Request_"):
    client_guid: uint64
    seq: int64
    min_pitch: float32
    yaw: float32
    latitude: float32
    longitude: float32
    altitude: float32


@dataclass
@annotate.final
class CommandTolReply_(IdlStruct, typename="mavros_msgs.srv.dds_.CommandTOL_Response_"):
    client_guid: uint64
    seq: int64
    success: bool
    result: uint8


@dataclass
@annotate.final
class Duration_(IdlStruct, typename="builtin_interfaces.msg.dds_.Duration_"):
    sec: int32
    nanosec: uint32


@dataclass
@annotate.final
class LandRequest_(IdlStruct, typename="crazyflie_interfaces.srv.dds_.Land_Request_"):
    client_guid: uint64
    seq: int64
    group_mask: uint8
    height: float32
    duration: Duration_


@dataclass
@annotate.final
class LandReply_(IdlStruct, typename="crazyflie_interfaces.srv.dds_.Land_Response_"):
    client_guid: uint64
    seq: int64
    structure_needs_at_least_one_member: uint8


@dataclass
@annotate.final
class TakeoffRequest_(IdlStruct, typename="crazyflie_interfaces.srv.dds_.Takeoff_Request_"):
    client_guid: uint64
    seq: int64
    group_mask: uint8
    height: float32
    duration: Duration_


@dataclass
@annotate.final
class TakeoffReply_(IdlStruct, typename="crazyflie_interfaces.srv.dds_.Takeoff_Response_"):
    client_guid: uint64
    seq: int64
    structure_needs_at_least_one_member: uint8


@dataclass
@annotate.final
class StopRequest_(IdlStruct,
                   typename="crazyflie_interfaces.srv.dds_.NotifySetpointsStop_Request_"):
    client_guid: uint64
    seq: int64
    group_mask: uint8
    remain_valid_millisecs: uint32


@dataclass
@annotate.final
class StopReply_(IdlStruct,
                 typename="crazyflie_interfaces.srv.dds_.NotifySetpointsStop_Response_"):
    client_guid: uint64
    seq: int64
    structure_needs_at_least_one_member: uint8


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("frames_jpeg", nargs="+")
    parser.add_argument("--vehicle", choices=["tello", "mavros", "crazyflie"], required=True)
    parser.add_argument("--frames", type=int, default=45)
    parser.add_argument("--fps", type=float, default=15.0)
    parser.add_argument("--listen", type=float, default=8.0)
    parser.add_argument("--match-timeout", type=float, default=20.0)
    parser.add_argument("--busy", type=int, default=0)
    parser.add_argument("--refuse", type=int, default=0)
    parser.add_argument("--no-server", action="store_true")
    parser.add_argument("--silent", action="store_true")
    parser.add_argument("--best-effort", action="store_true",
                        help="publish the camera best effort (sensor data)")
    args = parser.parse_args()
    jpegs = [open(p, "rb").read() for p in args.frames_jpeg]

    xcdr1 = Policy.DataRepresentation(use_cdrv0_representation=True)
    reliable = Qos(Policy.Reliability.Reliable(duration(seconds=1)),
                   Policy.History.KeepLast(10), Policy.Durability.Volatile, xcdr1)
    best_effort = Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(10),
                      Policy.Durability.Volatile, xcdr1)
    dp = DomainParticipant(0)
    t0 = time.monotonic()
    commands, requests = [], []

    def now():
        return round(time.monotonic() - t0, 4)

    def reader(name, kind, qos=reliable):
        return DataReader(dp, Topic(dp, name, kind, qos=reliable), qos=qos)

    def writer(name, kind, qos=reliable):
        return DataWriter(dp, Topic(dp, name, kind, qos=reliable), qos=qos)

    # The camera, and where commands come.
    camera_qos = best_effort if args.best_effort else reliable
    if args.vehicle == "tello":
        camera = writer("rt/image_raw", Image_, camera_qos)
        cmd = reader("rt/cmd_vel", Twist_)
    elif args.vehicle == "mavros":
        camera = writer("rt/camera/image_raw/compressed", CompressedImage_, camera_qos)
        cmd = reader("rt/mavros/setpoint_velocity/cmd_vel_unstamped", Twist_, best_effort)
    else:
        camera = writer("rt/camera/image_raw/compressed", CompressedImage_, camera_qos)
        cmd = reader("rt/cf231/cmd_hover", Hover_)

    # Services: (name, request reader, reply writer, answer(request) -> reply or None).
    services = []
    tello_response = None
    land_asked = 0

    def serve(name, request_kind, reply_kind, answer, is_land=True):
        if is_land and args.no_server:
            return
        services.append((name, reader(f"rq/{name}Request", request_kind),
                         writer(f"rr/{name}Reply", reply_kind), answer, is_land))

    pending_tello = []  # (due, rc, text): the drone's answers on tello_response

    if args.vehicle == "tello":
        tello_response = writer("rt/tello_response", TelloResponse_)

        def tello(req):
            nonlocal land_asked
            if req.cmd == "land":
                land_asked += 1
                if land_asked <= args.busy:
                    return TelloActionReply_(req.client_guid, req.seq, 3)  # ERROR_BUSY
            # The drone says `ok` once the manoeuvre is done.
            pending_tello.append((time.monotonic() + 0.3, 1, "ok"))
            return TelloActionReply_(req.client_guid, req.seq, 1)

        serve("tello_action", TelloActionRequest_, TelloActionReply_, tello)
    elif args.vehicle == "mavros":
        def tol(req):
            nonlocal land_asked
            land_asked += 1
            if land_asked <= args.refuse:
                return CommandTolReply_(req.client_guid, req.seq, False, 1)  # TEMPORARILY_REJECTED
            return CommandTolReply_(req.client_guid, req.seq, True, 0)

        serve("mavros/cmd/land", CommandTolRequest_, CommandTolReply_, tol)
    else:
        serve("cf231/notify_setpoints_stop", StopRequest_, StopReply_,
              lambda req: StopReply_(req.client_guid, req.seq, 0))
        serve("cf231/land", LandRequest_, LandReply_,
              lambda req: LandReply_(req.client_guid, req.seq, 0))
        serve("cf231/takeoff", TakeoffRequest_, TakeoffReply_,
              lambda req: TakeoffReply_(req.client_guid, req.seq, 0), is_land=False)

    def fields(req):
        out = {}
        for k, v in vars(req).items():
            if k in ("client_guid", "seq"):
                continue
            out[k] = vars(v) if hasattr(v, "__dict__") else v
        return out

    def drain():
        for m in cmd.take(N=1000):
            if isinstance(m, Twist_):
                commands.append({"t": now(), "twist": [m.linear.x, m.linear.y, m.linear.z,
                                                       m.angular.x, m.angular.y, m.angular.z]})
            elif isinstance(m, Hover_):
                commands.append({"t": now(), "hover": [m.vx, m.vy, m.yaw_rate, m.z_distance]})
        for name, requests_reader, replies, answer, is_land in services:
            for req in requests_reader.take(N=100):
                if not hasattr(req, "client_guid"):
                    continue
                entry = {"t": now(), "service": name, "request": fields(req)}
                if args.silent and is_land:
                    entry["answer"] = None
                else:
                    reply = answer(req)
                    replies.write(reply)
                    entry["answer"] = fields(reply)
                requests.append(entry)
        while pending_tello and pending_tello[0][0] <= time.monotonic():
            _, rc, text = pending_tello.pop(0)
            tello_response.write(TelloResponse_(rc, text))

    deadline = time.monotonic() + args.match_timeout
    while camera.get_publication_matched_status().current_count == 0:
        if time.monotonic() > deadline:
            print(json.dumps({"error": "cbl never matched the camera topic"}))
            return 1
        drain()
        time.sleep(0.02)

    raw = []
    for j in jpegs:
        image = PilImage.open(io.BytesIO(j)).convert("RGB")
        r, g, b = image.split()
        raw.append((image.width, image.height,
                    list(PilImage.merge("RGB", (b, g, r)).tobytes())))

    def stamp_now():
        stamp = time.time_ns()
        return Time_(sec=stamp // 1_000_000_000, nanosec=stamp % 1_000_000_000)

    published = 0
    period = 1.0 / args.fps
    start = time.monotonic()
    for i in range(args.frames):
        due = start + i * period
        while time.monotonic() < due:
            drain()
            time.sleep(0.002)
        header = Header_(stamp=stamp_now(), frame_id="camera")
        if args.vehicle == "tello":
            w, h, data = raw[i % len(raw)]
            camera.write(Image_(header=header, height=h, width=w, encoding="bgr8",
                                is_bigendian=0, step=w * 3, data=data))
        else:
            camera.write(CompressedImage_(header=header, format="jpeg",
                                          data=list(jpegs[i % len(jpegs)])))
        published += 1
    frames_end = now()
    end = time.monotonic() + args.listen
    while time.monotonic() < end:
        drain()
        time.sleep(0.005)
    drain()
    print(json.dumps({"published": published, "frames_end": frames_end, "commands": commands,
                      "requests": requests}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
