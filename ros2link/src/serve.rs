//! The simulator as a ROS 2 drone (`cbl sim serve`): it publishes its camera at its frame rate,
//! each frame when the simulated link delivers it, takes velocity commands and land, flies its
//! vehicle model in real time, publishes its ground truth and its crash or end of corridor, and
//! stops there.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use flightlog::messages::{Action, CompressedImage, EventKind, FlightEvent, Header, Image};
use flightloop::sim_record::SimSetup;
use flightloop::{SimSource, Source, SourceFrame, SourceStatus};
use pilot::Decision;
use ros2_client::dds::rustdds::mio1::{Events, Interest, Poll, Token};

use ros2_client::dds::{Node, Publisher, Server, Subscription};
use ros2_client::{Message, Name, ServiceTypeName};

use crate::driver::{
    CommandTolRequest, CommandTolResponse, CrazyflieMoveRequest, Hover, NotifySetpointsStopRequest,
    TelloActionRequest, TelloActionResponse, TelloResponse,
};
use crate::source::{CameraType, wall_ns};
use crate::vehicle::{CommandOutput, LandRequest, Scale, TakeoffRequest, VehicleProfile};
use crate::wire::{self, CameraQos, Empty, Twist, WireOptions, types};
use crate::{Error, Result};

/// What `cbl sim serve` publishes where.
#[derive(Debug, Clone)]
pub struct ServeOptions {
    /// Domain and network.
    pub wire: WireOptions,
    /// The camera topic.
    pub camera_topic: String,
    /// `CompressedImage` (JPEG) or raw `Image` (rgb8).
    pub camera_type: CameraType,
    /// The driver it serves as: where commands come and in what units, how it is landed
    /// (a topic, or the driver's services) and taken off.
    pub vehicle: VehicleProfile,
    /// Ground truth published (`cbl_msgs/msg/TruthState`, stamped as its frame).
    pub truth_topic: String,
    /// Crash and end of corridor published (`cbl_msgs/msg/FlightEvent`).
    pub event_topic: String,
    /// Stop after this long (wall clock).
    pub max_duration: Duration,
}

impl ServeOptions {
    /// The defaults: `/camera/image_raw/compressed`, the generic driver (`/cmd_vel`, `/land`),
    /// the truth and event topics of [`crate::TRUTH_TOPIC`] and [`crate::EVENT_TOPIC`], two
    /// minutes.
    pub fn new(wire: WireOptions) -> Self {
        Self {
            wire,
            camera_topic: "/camera/image_raw/compressed".into(),
            camera_type: CameraType::Compressed,
            vehicle: VehicleProfile::generic(),
            truth_topic: crate::TRUTH_TOPIC.into(),
            event_topic: crate::EVENT_TOPIC.into(),
            max_duration: Duration::from_secs(120),
        }
    }
}

/// What a served flight did.
#[derive(Debug, Clone, PartialEq)]
pub struct ServeReport {
    /// Frames published.
    pub frames: u64,
    /// Velocity commands taken.
    pub commands: u64,
    /// Velocity commands sent but never taken: the gaps in each command writer's sequence
    /// numbers (a reliable keep-last-10 writer moves past what a stalled reader did not
    /// acknowledge in time; those never arrive). Every command is taken or counted here, but
    /// for the last ones of a writer that left before delivering them.
    pub commands_lost: u64,
    /// Service requests answered (land, take-off, …), in order: `service: request`.
    pub requests: Vec<String>,
    /// How it ended: `crashed: …`, `reached the end of the corridor`, `landed`, `time limit`,
    /// `interrupted`.
    pub ending: String,
    /// Distance flown along the corridor, m.
    pub distance_flown_m: f64,
    /// Wall-clock seconds served.
    pub seconds: f64,
}

const COMMANDS: Token = Token(0);
const LAND: Token = Token(1);
const SERVICES: Token = Token(2);

/// Where the served vehicle's commands come from.
enum CommandsIn {
    Twist(Subscription<Twist>, Scale),
    Hover(Subscription<Hover>, Scale),
}

/// How the served vehicle is landed and taken off: a topic, or the driver's services (boxed:
/// servers are large, and of different sizes).
enum DriverIn {
    Topic(Box<Subscription<Empty>>),
    Tello {
        action: Box<Server<TelloActionRequest, TelloActionResponse>>,
        answers: Box<Publisher<TelloResponse>>,
    },
    Mavros(Box<Server<CommandTolRequest, CommandTolResponse>>),
    Crazyflie {
        stop: Box<Server<NotifySetpointsStopRequest, Empty>>,
        land: Box<Server<CrazyflieMoveRequest, Empty>>,
        takeoff: Option<Box<Server<CrazyflieMoveRequest, Empty>>>,
    },
}

fn server<Req: Message + Clone + 'static, Resp: Message + 'static>(
    node: &mut Node,
    profile: &VehicleProfile,
    name: &str,
    (package, type_name): (&str, &str),
) -> Result<Box<Server<Req, Resp>>> {
    let parsed = Name::parse(name).map_err(|e| Error::Wire(format!("service {name:?}: {e}")))?;
    let qos = wire::command_qos();
    node.create_server::<Req, Resp>(
        profile.rmw.mapping(),
        &parsed,
        &ServiceTypeName::new(package, type_name),
        qos.clone(),
        qos,
    )
    .map(Box::new)
    .map_err(|e| Error::Wire(format!("service {name}: {e}")))
}

/// Setpoints in [−1, 1] from the driver's numbers (the inverse of [`Scale::apply`]).
fn setpoints(scale: Scale, x: f64, y: f64, yaw: f64) -> (f64, f64, f64) {
    let (px, py, pyaw) = match scale {
        Scale::Fractions => (x, y, yaw),
        Scale::Velocity {
            max_speed_mps,
            max_yaw_rate_rps,
        } => (x / max_speed_mps, y / max_speed_mps, yaw / max_yaw_rate_rps),
    };
    let clamp = |v: f64| {
        if v.is_finite() {
            v.clamp(-1.0, 1.0)
        } else {
            0.0
        }
    };
    (clamp(px), clamp(py), clamp(pyaw))
}

fn decision(action: Action, pitch: f64, roll: f64, yaw: f64) -> Decision {
    Decision {
        action,
        pitch,
        roll,
        yaw,
        out_of_bounds_s: 0.0,
    }
}

/// Serves the simulation of `setup` on the wire until it crashes, reaches the end of the
/// corridor, is landed, `options.max_duration` passes or `stop` is set; `progress` sees each
/// published frame.
pub fn serve(
    setup: &SimSetup,
    options: &ServeOptions,
    stop: &AtomicBool,
    progress: &mut dyn FnMut(&ServeReport),
) -> Result<ServeReport> {
    let mut node = wire::node(&options.wire, "cbl_sim")?;
    let sensor_qos = wire::camera_qos(CameraQos::BestEffort);
    let reliable = wire::command_qos();
    let (pkg, name) = match options.camera_type {
        CameraType::Compressed => types::COMPRESSED_IMAGE,
        CameraType::Raw => types::IMAGE,
    };
    let camera_topic = wire::topic(&node, &options.camera_topic, (pkg, name), &sensor_qos)?;
    let perr =
        |what: &str, e: &dyn std::fmt::Display| Error::Wire(format!("cannot publish {what}: {e}"));
    let serr = |what: &str, e: &dyn std::fmt::Display| {
        Error::Wire(format!("cannot subscribe {what}: {e}"))
    };
    let compressed = match options.camera_type {
        CameraType::Compressed => Some(
            node.create_publisher::<CompressedImage>(&camera_topic, Some(sensor_qos.clone()))
                .map_err(|e| perr(&options.camera_topic, &e))?,
        ),
        CameraType::Raw => None,
    };
    let raw = match options.camera_type {
        CameraType::Raw => Some(
            node.create_publisher::<Image>(&camera_topic, Some(sensor_qos.clone()))
                .map_err(|e| perr(&options.camera_topic, &e))?,
        ),
        CameraType::Compressed => None,
    };
    let truth_topic = wire::topic(&node, &options.truth_topic, types::TRUTH, &sensor_qos)?;
    let truth = node
        .create_publisher(&truth_topic, Some(sensor_qos.clone()))
        .map_err(|e| perr(&options.truth_topic, &e))?;
    let event_topic = wire::topic(&node, &options.event_topic, types::EVENT, &reliable)?;
    let events = node
        .create_publisher::<FlightEvent>(&event_topic, Some(reliable.clone()))
        .map_err(|e| perr(&options.event_topic, &e))?;
    let profile = &options.vehicle;
    let cmd_name = profile.command.topic().to_string();
    let mut commands = match &profile.command {
        CommandOutput::Twist { scale, .. } => {
            let t = wire::topic(&node, &cmd_name, types::TWIST, &reliable)?;
            CommandsIn::Twist(
                node.create_subscription::<Twist>(&t, Some(reliable.clone()))
                    .map_err(|e| serr(&cmd_name, &e))?,
                *scale,
            )
        }
        CommandOutput::Hover { scale, .. } => {
            let t = wire::topic(&node, &cmd_name, types::HOVER, &reliable)?;
            CommandsIn::Hover(
                node.create_subscription::<Hover>(&t, Some(reliable.clone()))
                    .map_err(|e| serr(&cmd_name, &e))?,
                *scale,
            )
        }
    };
    let mut driver = match &profile.land {
        LandRequest::Topic(name) => {
            let t = wire::topic(&node, name, types::EMPTY, &reliable)?;
            DriverIn::Topic(Box::new(
                node.create_subscription::<Empty>(&t, Some(reliable.clone()))
                    .map_err(|e| serr(name, &e))?,
            ))
        }
        LandRequest::TelloAction {
            service,
            response_topic,
        } => {
            let t = wire::topic(&node, response_topic, types::TELLO_RESPONSE, &reliable)?;
            DriverIn::Tello {
                action: server(&mut node, profile, service, ("tello_msgs", "TelloAction"))?,
                answers: Box::new(
                    node.create_publisher(&t, Some(reliable.clone()))
                        .map_err(|e| perr(response_topic, &e))?,
                ),
            }
        }
        LandRequest::CommandTol { service } => DriverIn::Mavros(server(
            &mut node,
            profile,
            service,
            ("mavros_msgs", "CommandTOL"),
        )?),
        LandRequest::Crazyflie {
            stop_service,
            land_service,
        } => {
            let takeoff = match &profile.takeoff {
                Some(TakeoffRequest::Crazyflie { service, .. }) => Some(server(
                    &mut node,
                    profile,
                    service,
                    ("crazyflie_interfaces", "Takeoff"),
                )?),
                _ => None,
            };
            DriverIn::Crazyflie {
                stop: server(
                    &mut node,
                    profile,
                    stop_service,
                    ("crazyflie_interfaces", "NotifySetpointsStop"),
                )?,
                land: server(
                    &mut node,
                    profile,
                    land_service,
                    ("crazyflie_interfaces", "Land"),
                )?,
                takeoff,
            }
        }
    };
    // A take-off on a topic is taken (and, the simulated vehicle being in the air, changes
    // nothing).
    let takeoff_topic = match &profile.takeoff {
        Some(TakeoffRequest::Topic(name)) => {
            let t = wire::topic(&node, name, types::EMPTY, &reliable)?;
            Some(
                node.create_subscription::<Empty>(&t, Some(reliable.clone()))
                    .map_err(|e| serr(name, &e))?,
            )
        }
        _ => None,
    };
    let mut poll = Poll::new().map_err(|e| Error::Wire(format!("poll: {e}")))?;
    let registry = poll.registry();
    let registered = match &mut commands {
        CommandsIn::Twist(s, _) => registry.register(s, COMMANDS, Interest::READABLE),
        CommandsIn::Hover(s, _) => registry.register(s, COMMANDS, Interest::READABLE),
    }
    .and_then(|()| match &mut driver {
        DriverIn::Topic(s) => registry.register(s.as_mut(), LAND, Interest::READABLE),
        DriverIn::Tello { action, .. } => {
            registry.register(action.as_mut(), SERVICES, Interest::READABLE)
        }
        DriverIn::Mavros(s) => registry.register(s.as_mut(), SERVICES, Interest::READABLE),
        DriverIn::Crazyflie {
            stop,
            land,
            takeoff,
        } => registry
            .register(stop.as_mut(), SERVICES, Interest::READABLE)
            .and_then(|()| registry.register(land.as_mut(), SERVICES, Interest::READABLE))
            .and_then(|()| match takeoff {
                Some(t) => registry.register(t.as_mut(), SERVICES, Interest::READABLE),
                None => Ok(()),
            }),
    });
    registered.map_err(|e| Error::Wire(format!("poll: {e}")))?;

    let mut sim = SimSource::from_setup(setup);
    let period_ns = (1e9 / setup.config.fps.max(1.0)) as u64;
    let sim0 = setup.config.start_ns;
    let wall0 = Instant::now();
    let epoch0 = wall_ns();
    let sim_now = |wall0: Instant| sim0 + u64::try_from(wall0.elapsed().as_nanos()).unwrap_or(0);
    let epoch = |sim_ns: u64| epoch0 + sim_ns.saturating_sub(sim0);
    let mut report = ServeReport {
        frames: 0,
        commands: 0,
        commands_lost: 0,
        requests: Vec::new(),
        ending: "time limit".into(),
        distance_flown_m: 0.0,
        seconds: 0.0,
    };
    // Frames captured, waiting for the simulated link to deliver them.
    let mut in_link: std::collections::VecDeque<SourceFrame> = Default::default();
    let mut next_capture_ns = sim0;
    let mut landed_at: Option<Instant> = None;
    // The served vehicle is up before any command is sent: a writer's first command taken past
    // number 1 means those before it were lost too.
    let mut command_gaps = wire::SequenceGaps::default();
    // A crash or the end of the corridor: published once the frames in the link are out.
    let mut ending: Option<FlightEvent> = None;
    let mut events_buf = Events::with_capacity(8);
    loop {
        if stop.load(Ordering::Relaxed) {
            report.ending = "interrupted".into();
            break;
        }
        if wall0.elapsed() >= options.max_duration {
            break;
        }
        // After a land the vehicle is down: the camera goes on briefly, then the serve ends
        // (still there for the second copy of a topic land, sent once the first is
        // acknowledged, and for a service's repeated request).
        if landed_at.is_some_and(|t| t.elapsed() > Duration::from_millis(1500)) {
            report.ending = "landed".into();
            break;
        }
        if ending.is_some() && in_link.is_empty() {
            if let Some(event) = ending.take() {
                let _ = events.publish(event);
            }
            // Reliable delivery of the event before the participant goes.
            std::thread::sleep(Duration::from_millis(300));
            break;
        }
        if ending.is_some() {
            next_capture_ns = u64::MAX;
        }
        let due = in_link
            .front()
            .map_or(next_capture_ns, |f| f.arrival_ns.min(next_capture_ns));
        let now = sim_now(wall0);
        if now < due {
            let _ = poll.poll(&mut events_buf, Some(Duration::from_nanos(due - now)));
            let mut taken = Vec::new();
            match &commands {
                CommandsIn::Twist(s, scale) => {
                    while let Ok(Some((t, info))) = s.take() {
                        report.commands_lost += command_gaps
                            .take(info.publisher_gid(), info.sequence_number(), true)
                            .map_or(0, |g| g.lost);
                        taken.push(setpoints(*scale, t.linear.x, t.linear.y, t.angular.z));
                    }
                }
                CommandsIn::Hover(s, scale) => {
                    while let Ok(Some((h, info))) = s.take() {
                        report.commands_lost += command_gaps
                            .take(info.publisher_gid(), info.sequence_number(), true)
                            .map_or(0, |g| g.lost);
                        taken.push(setpoints(
                            *scale,
                            f64::from(h.vx),
                            f64::from(h.vy),
                            f64::from(h.yaw_rate),
                        ));
                    }
                }
            }
            for (pitch, roll, yaw) in taken {
                report.commands += 1;
                let action = if pitch == 0.0 && roll == 0.0 && yaw == 0.0 {
                    Action::Hover
                } else {
                    Action::Forward
                };
                // A landed vehicle does not fly again on a late setpoint.
                if landed_at.is_none() {
                    sim.send(sim_now(wall0), &decision(action, pitch, roll, yaw));
                }
            }
            if let Some(t) = &takeoff_topic {
                while let Ok(Some(_)) = t.take() {
                    report.requests.push("takeoff topic".into());
                }
            }
            let land_now = answer_driver(&driver, &mut report.requests);
            if land_now && landed_at.is_none() {
                sim.send(sim_now(wall0), &decision(Action::Land, 0.0, 0.0, 0.0));
                landed_at = Some(Instant::now());
            }
            continue;
        }
        if let Some(frame) = in_link.front()
            && frame.arrival_ns <= now
            && frame.arrival_ns <= next_capture_ns
        {
            let Some(frame) = in_link.pop_front() else {
                continue;
            };
            let stamp = Header::new(epoch(frame.capture_ns), "camera");
            if let Some(mut t) = frame.truth.clone() {
                t.header = Header::new(epoch(frame.capture_ns), "corridor");
                let _ = truth.publish(t);
            }
            let sent = match (&compressed, &raw) {
                (Some(p), _) => p
                    .publish(CompressedImage {
                        header: stamp,
                        format: "jpeg".into(),
                        data: frame.data,
                    })
                    .is_ok(),
                (_, Some(p)) => {
                    let rgb = image::load_from_memory(&frame.data)
                        .map_err(|e| Error::Wire(format!("frame {}: {e}", frame.seq)))?
                        .to_rgb8();
                    p.publish(Image {
                        header: stamp,
                        height: rgb.height(),
                        width: rgb.width(),
                        encoding: "rgb8".into(),
                        is_bigendian: 0,
                        step: rgb.width() * 3,
                        data: rgb.into_raw(),
                    })
                    .is_ok()
                }
                _ => false,
            };
            if sent {
                report.frames += 1;
            }
            report.distance_flown_m = sim.distance_flown_m().unwrap_or(0.0);
            report.seconds = wall0.elapsed().as_secs_f64();
            progress(&report);
            continue;
        }
        // The camera's next capture.
        let Some(frame) = sim
            .next_frame()
            .map_err(|e| Error::Wire(format!("simulator: {e}")))?
        else {
            break;
        };
        next_capture_ns = frame.capture_ns + period_ns;
        let status = sim.status();
        let capture_ns = frame.capture_ns;
        in_link.push_back(frame);
        let ended = match status {
            SourceStatus::Flying => None,
            SourceStatus::Crashed(why) => Some((EventKind::Crash, why)),
            SourceStatus::EndOfCorridor => Some((EventKind::EndOfCorridor, String::new())),
            SourceStatus::Landed(why) => Some((EventKind::Land, why)),
        };
        if let Some((kind, detail)) = ended {
            report.ending = match kind {
                EventKind::Crash => format!("crashed: {detail}"),
                _ => "reached the end of the corridor".into(),
            };
            ending = Some(FlightEvent {
                header: Header::new(epoch(capture_ns), ""),
                kind,
                has_frame_seq: false,
                frame_seq: 0,
                detail,
            });
        }
    }
    report.distance_flown_m = sim.distance_flown_m().unwrap_or(0.0);
    report.seconds = wall0.elapsed().as_secs_f64();
    Ok(report)
}

/// Takes what came for the driver — a land on its topic, its services' requests, each
/// answered as the driver answers — and says whether the vehicle was told to land.
fn answer_driver(driver: &DriverIn, requests: &mut Vec<String>) -> bool {
    let mut land = false;
    match driver {
        DriverIn::Topic(s) => {
            while let Ok(Some(_)) = s.take() {
                requests.push("land topic".into());
                land = true;
            }
        }
        DriverIn::Tello { action, answers } => {
            while let Ok(Some((id, request))) = action.receive_request() {
                // tello_driver: OK when the command went to the drone; the drone's "ok" when done.
                let _ = action.send_response(id, TelloActionResponse { rc: 1 });
                let cmd = request.cmd.chars().take(40).collect::<String>();
                requests.push(format!("tello_action: {cmd:?}"));
                land |= cmd == "land";
                let _ = answers.publish(TelloResponse {
                    rc: 1,
                    str: "ok".into(),
                });
            }
        }
        DriverIn::Mavros(s) => {
            while let Ok(Some((id, _))) = s.receive_request() {
                let _ = s.send_response(
                    id,
                    CommandTolResponse {
                        success: true,
                        result: 0,
                    },
                );
                requests.push("cmd/land".into());
                land = true;
            }
        }
        DriverIn::Crazyflie {
            stop,
            land: lander,
            takeoff,
        } => {
            while let Ok(Some((id, _))) = stop.receive_request() {
                let _ = stop.send_response(id, Empty::default());
                requests.push("notify_setpoints_stop".into());
            }
            if let Some(takeoff) = takeoff {
                while let Ok(Some((id, _))) = takeoff.receive_request() {
                    let _ = takeoff.send_response(id, Empty::default());
                    requests.push("takeoff".into());
                }
            }
            while let Ok(Some((id, _))) = lander.receive_request() {
                let _ = lander.send_response(id, Empty::default());
                requests.push("land".into());
                land = true;
            }
        }
    }
    land
}
