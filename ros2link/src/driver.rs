//! The vehicle's side of a live flight on the wire: the command writer, the land and take-off
//! of one [`VehicleProfile`] — topics, or ROS 2 services (request and reply topics with the
//! rmw's sample identity) called, waited on and retried.

use std::time::{Duration, Instant};

use flightlog::messages::Header;
use pilot::Decision;
use ros2_client::dds::{Client, Context, Node, Publisher, Subscription};
use ros2_client::{Message, Name, ServiceTypeName};
use serde::{Deserialize, Serialize};

use crate::vehicle::{CommandOutput, LandRequest, TakeoffRequest, VehicleProfile};
use crate::wire::{self, AcknowledgedPublisher, Delivery, Empty, Twist, types};
use crate::{Error, Result};

/// How many times a service is asked before the land (or take-off) is given up.
pub const ATTEMPTS: u32 = 3;
/// How long one call waits for its reply.
pub const REPLY_WAIT: Duration = Duration::from_secs(1);
/// Pause between attempts.
const RETRY_PAUSE: Duration = Duration::from_millis(500);
/// How long a Tello is given to say its land or take-off is done (`tello_response`).
const TELLO_DONE_WAIT: Duration = Duration::from_secs(10);
/// How long a topic land waits for the driver's reader to acknowledge it.
const LAND_ACK_WAIT: Duration = Duration::from_secs(1);
/// Crazyflie land: down to 5 cm over 2 s (Crazyswarm2's vel_mux).
const CF_LAND_HEIGHT_M: f32 = 0.05;
const CF_MOVE_DURATION: Duration = Duration::from_secs(2);

/// `tello_msgs/srv/TelloAction` request.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct TelloActionRequest {
    /// A Tello SDK command (`land`, `takeoff`, `rc a b c d`).
    pub cmd: String,
}
/// `tello_msgs/srv/TelloAction` reply: OK = 1, ERROR_NOT_CONNECTED = 2, ERROR_BUSY = 3.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct TelloActionResponse {
    /// The initial response code.
    pub rc: u8,
}
/// `tello_msgs/msg/TelloResponse`: the drone's answer to a command, OK = 1, ERROR = 2,
/// TIMEOUT = 3.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct TelloResponse {
    /// The final response code.
    pub rc: u8,
    /// The drone's text.
    pub str: String,
}
/// `mavros_msgs/srv/CommandTOL` request.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct CommandTolRequest {
    /// Take-off only.
    pub min_pitch: f32,
    /// NaN: keep the heading.
    pub yaw: f32,
    /// NaN: where the vehicle is.
    pub latitude: f32,
    /// NaN: where the vehicle is.
    pub longitude: f32,
    /// Ground level for a land.
    pub altitude: f32,
}
/// `mavros_msgs/srv/CommandTOL` reply.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct CommandTolResponse {
    /// The command was accepted.
    pub success: bool,
    /// The MAV_RESULT.
    pub result: u8,
}
/// `builtin_interfaces/msg/Duration`.
#[derive(Debug, Clone, Copy, Default, Serialize, Deserialize)]
pub struct RosDuration {
    /// Seconds.
    pub sec: i32,
    /// Nanoseconds.
    pub nanosec: u32,
}
/// `crazyflie_interfaces/srv/Land` and `…/Takeoff` request (the same fields).
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct CrazyflieMoveRequest {
    /// 0: every Crazyflie this server flies.
    pub group_mask: u8,
    /// Target height, m.
    pub height: f32,
    /// How long the move takes.
    pub duration: RosDuration,
}
/// `crazyflie_interfaces/srv/NotifySetpointsStop` request.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct NotifySetpointsStopRequest {
    /// 0: every Crazyflie.
    pub group_mask: u8,
    /// How long the last streamed setpoint still holds.
    pub remain_valid_millisecs: u32,
}
/// `crazyflie_interfaces/msg/Hover`.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct Hover {
    /// Stamp.
    pub header: Header,
    /// Forward, m/s.
    pub vx: f32,
    /// Left, m/s.
    pub vy: f32,
    /// Counter-clockwise, rad/s.
    pub yaw_rate: f32,
    /// Height held, m.
    pub z_distance: f32,
}

impl Message for TelloActionRequest {}
impl Message for TelloActionResponse {}
impl Message for TelloResponse {}
impl Message for CommandTolRequest {}
impl Message for CommandTolResponse {}
impl Message for CrazyflieMoveRequest {}
impl Message for NotifySetpointsStopRequest {}
impl Message for Hover {}
impl Message for Empty {}

/// MAVLink's MAV_RESULT, by name.
fn mav_result(result: u8) -> &'static str {
    match result {
        0 => "ACCEPTED",
        1 => "TEMPORARILY_REJECTED",
        2 => "DENIED",
        3 => "UNSUPPORTED",
        4 => "FAILED",
        5 => "IN_PROGRESS",
        6 => "CANCELLED",
        _ => "unknown",
    }
}

fn tello_rc(rc: u8) -> &'static str {
    match rc {
        1 => "OK",
        2 => "ERROR_NOT_CONNECTED",
        3 => "ERROR_BUSY",
        _ => "unknown",
    }
}

/// A ROS 2 service client with the name it was made for.
struct Service<Req: Message, Resp: Message> {
    client: Client<Req, Resp>,
    name: String,
    /// Its DDS request topic (`rq/…Request`), to tell an absent server from a silent one.
    request_topic: String,
}

/// What one call came to.
enum Call<R> {
    Reply(R),
    /// No server on the graph takes the requests.
    NoServer,
    /// A server is there; no reply within the wait.
    NoReply,
    /// The request could not be written.
    NotSent(String),
}

impl<Req: Message + Clone + 'static, Resp: Message + 'static> Service<Req, Resp> {
    fn new(
        node: &mut Node,
        profile: &VehicleProfile,
        name: &str,
        (package, type_name): (&str, &str),
    ) -> Result<Self> {
        let parsed =
            Name::parse(name).map_err(|e| Error::Wire(format!("service {name:?}: {e}")))?;
        let qos = wire::command_qos();
        let client = node
            .create_client::<Req, Resp>(
                profile.rmw.mapping(),
                &parsed,
                &ServiceTypeName::new(package, type_name),
                qos.clone(),
                qos,
            )
            .map_err(|e| Error::Wire(format!("service client {name}: {e}")))?;
        Ok(Self {
            client,
            name: name.to_string(),
            request_topic: format!("rq{name}Request"),
        })
    }

    fn has_server(&self, context: &Context) -> bool {
        context
            .domain_participant()
            .discovered_readers()
            .iter()
            .any(|r| r.subscription_topic_data.topic_name == self.request_topic)
    }

    /// Sends `request` and waits up to `wait` for its reply, calling `idle` meanwhile.
    fn call(
        &self,
        context: &Context,
        request: Req,
        wait: Duration,
        idle: &mut dyn FnMut(),
    ) -> Call<Resp> {
        let deadline = Instant::now() + wait;
        // A server discovered only now gets the rest of the wait to match.
        while !self.has_server(context) {
            if Instant::now() >= deadline {
                return Call::NoServer;
            }
            idle();
            std::thread::sleep(Duration::from_millis(20));
        }
        // Replies to an earlier, timed-out request are not this one's.
        while let Ok(Some(_)) = self.client.receive_response() {}
        let id = match self.client.send_request(request) {
            Ok(id) => id,
            Err(e) => return Call::NotSent(e.to_string()),
        };
        loop {
            match self.client.receive_response() {
                Ok(Some((got, reply))) if got == id => return Call::Reply(reply),
                // Someone else's reply, or one that does not decode: keep waiting.
                Ok(Some(_)) | Err(_) => continue,
                Ok(None) => {}
            }
            if Instant::now() >= deadline {
                return Call::NoReply;
            }
            idle();
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// Why a call did not get a reply, in words.
    fn failure(&self, call: &Call<Resp>) -> String {
        match call {
            Call::Reply(_) => String::new(),
            Call::NoServer => format!(
                "no server of {} on the graph (is the driver running, on this domain, with \
                 this --rmw?)",
                self.name
            ),
            Call::NoReply => format!(
                "{} did not answer within {:.1} s",
                self.name,
                REPLY_WAIT.as_secs_f64()
            ),
            Call::NotSent(e) => format!("{}: the request could not be sent: {e}", self.name),
        }
    }
}

enum CommandWriter {
    Twist(Box<Publisher<Twist>>),
    Hover(Box<Publisher<Hover>>, f32),
}

enum Lander {
    Topic(Box<AcknowledgedPublisher<Empty>>),
    Tello,
    Tol(Box<Service<CommandTolRequest, CommandTolResponse>>),
    Crazyflie {
        stop: Box<Service<NotifySetpointsStopRequest, Empty>>,
        land: Box<Service<CrazyflieMoveRequest, Empty>>,
    },
}

enum Launcher {
    Topic(Box<AcknowledgedPublisher<Empty>>),
    Tello,
    Crazyflie(Box<Service<CrazyflieMoveRequest, Empty>>, f32),
}

/// tello_ros's one service for every command, and where the drone answers.
struct TelloLink {
    action: Service<TelloActionRequest, TelloActionResponse>,
    responses: Subscription<TelloResponse>,
}

/// How a land (or take-off) went.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Outcome {
    /// The driver said it took it (a reply, an acknowledgment).
    pub confirmed: bool,
    /// What happened, in one line.
    pub detail: String,
}

/// The command writer and land of one driver.
pub(crate) struct Driver {
    profile: VehicleProfile,
    context: Context,
    writer: CommandWriter,
    lander: Lander,
    launcher: Option<Launcher>,
    tello: Option<TelloLink>,
    /// The last command written and when, for drivers that need setpoints streamed.
    last: Option<(Instant, Decision)>,
}

impl Driver {
    /// Writers, clients and readers on `node` for `profile`; `takeoff` makes the take-off's too.
    pub(crate) fn new(
        context: &Context,
        node: &mut Node,
        profile: &VehicleProfile,
        takeoff: bool,
    ) -> Result<Self> {
        let qos = wire::command_qos();
        let pub_err = |what: &str, e: &dyn std::fmt::Display| {
            Error::Wire(format!("cannot publish {what}: {e}"))
        };
        let writer = match &profile.command {
            CommandOutput::Twist { topic, .. } => {
                let t = wire::topic(node, topic, types::TWIST, &qos)?;
                CommandWriter::Twist(Box::new(
                    node.create_publisher(&t, Some(qos.clone()))
                        .map_err(|e| pub_err(topic, &e))?,
                ))
            }
            CommandOutput::Hover {
                topic, height_m, ..
            } => {
                let t = wire::topic(node, topic, types::HOVER, &qos)?;
                CommandWriter::Hover(
                    Box::new(
                        node.create_publisher(&t, Some(qos.clone()))
                            .map_err(|e| pub_err(topic, &e))?,
                    ),
                    *height_m as f32,
                )
            }
        };
        let empty_writer =
            |node: &mut Node, topic: &str| -> Result<Box<AcknowledgedPublisher<Empty>>> {
                let t = wire::topic(node, topic, types::EMPTY, &qos)?;
                Ok(Box::new(AcknowledgedPublisher::new(
                    context, &t, topic, &qos,
                )?))
            };
        let mut tello_service = None;
        let lander = match &profile.land {
            LandRequest::Topic(topic) => Lander::Topic(empty_writer(node, topic)?),
            LandRequest::TelloAction {
                service,
                response_topic,
            } => {
                tello_service = Some((service.clone(), response_topic.clone()));
                Lander::Tello
            }
            LandRequest::CommandTol { service } => Lander::Tol(Box::new(Service::new(
                node,
                profile,
                service,
                ("mavros_msgs", "CommandTOL"),
            )?)),
            LandRequest::Crazyflie {
                stop_service,
                land_service,
            } => Lander::Crazyflie {
                stop: Box::new(Service::new(
                    node,
                    profile,
                    stop_service,
                    ("crazyflie_interfaces", "NotifySetpointsStop"),
                )?),
                land: Box::new(Service::new(
                    node,
                    profile,
                    land_service,
                    ("crazyflie_interfaces", "Land"),
                )?),
            },
        };
        let launcher = match (takeoff, &profile.takeoff) {
            (false, _) => None,
            (true, None) => {
                return Err(Error::Wire(format!(
                    "--takeoff: cbl does not take a {} off (arm it and switch it to offboard \
                     with the ground station, then fly)",
                    profile.vehicle.name()
                )));
            }
            (true, Some(TakeoffRequest::Topic(topic))) => {
                Some(Launcher::Topic(empty_writer(node, topic)?))
            }
            (
                true,
                Some(TakeoffRequest::TelloAction {
                    service,
                    response_topic,
                }),
            ) => {
                tello_service = Some((service.clone(), response_topic.clone()));
                Some(Launcher::Tello)
            }
            (true, Some(TakeoffRequest::Crazyflie { service, height_m })) => {
                Some(Launcher::Crazyflie(
                    Box::new(Service::new(
                        node,
                        profile,
                        service,
                        ("crazyflie_interfaces", "Takeoff"),
                    )?),
                    *height_m as f32,
                ))
            }
        };
        let tello = match tello_service {
            Some((service, response_topic)) => {
                let action = Service::new(node, profile, &service, ("tello_msgs", "TelloAction"))?;
                let t = wire::topic(node, &response_topic, types::TELLO_RESPONSE, &qos)?;
                let responses = node
                    .create_subscription(&t, Some(qos.clone()))
                    .map_err(|e| Error::Wire(format!("cannot subscribe {response_topic}: {e}")))?;
                Some(TelloLink { action, responses })
            }
            None => None,
        };
        Ok(Self {
            profile: profile.clone(),
            context: context.clone(),
            writer,
            lander,
            launcher,
            tello,
            last: None,
        })
    }

    /// Writes a decision's command; false when it could not be written.
    pub(crate) fn send(&mut self, decision: &Decision) -> bool {
        self.last = Some((Instant::now(), *decision));
        write(&self.writer, &self.profile.command, decision)
    }

    /// Writes the hover (every setpoint zero).
    pub(crate) fn hover(&mut self) -> bool {
        self.send(&hover_decision())
    }

    /// For a driver that needs setpoints streamed: the last command again once it is older
    /// than the profile's period.
    pub(crate) fn keepalive(&mut self) {
        let (Some(period), Some((at, decision))) = (self.profile.keepalive, &self.last) else {
            return;
        };
        if at.elapsed() >= period {
            let decision = *decision;
            self.send(&decision);
        }
    }

    /// Services the profile lands (and takes off) by that have no server on the graph yet.
    pub(crate) fn missing_services(&self) -> Vec<String> {
        let mut missing = Vec::new();
        let mut check = |has: bool, name: &str| {
            if !has {
                missing.push(name.to_string());
            }
        };
        match &self.lander {
            Lander::Tol(s) => check(s.has_server(&self.context), &s.name),
            Lander::Crazyflie { stop, land } => {
                check(stop.has_server(&self.context), &stop.name);
                check(land.has_server(&self.context), &land.name);
            }
            Lander::Topic(_) | Lander::Tello => {}
        }
        if let Some(t) = &self.tello {
            check(t.action.has_server(&self.context), &t.action.name);
        }
        if let Some(Launcher::Crazyflie(s, _)) = &self.launcher {
            check(s.has_server(&self.context), &s.name);
        }
        missing
    }

    /// Tells the vehicle to land: the hover first, then the profile's land, a service asked
    /// up to [`ATTEMPTS`] times (the hover kept streaming meanwhile where the driver needs it).
    pub(crate) fn land(&mut self) -> Outcome {
        let _ = self.hover();
        let Self {
            profile,
            context,
            writer,
            lander,
            tello,
            last,
            ..
        } = self;
        let period = profile.keepalive;
        let mut idle = || {
            if let (Some(period), Some((at, _))) = (period, last.as_ref())
                && at.elapsed() >= period
            {
                *last = Some((Instant::now(), hover_decision()));
                write(writer, &profile.command, &hover_decision());
            }
        };
        match lander {
            Lander::Topic(land) => topic_land(land, &profile.land, &mut idle),
            Lander::Tello => match tello {
                Some(t) => tello_command(t, context, "land", &mut idle),
                None => Outcome {
                    confirmed: false,
                    detail: "no tello_action client".into(),
                },
            },
            Lander::Tol(service) => {
                let mut why = Vec::new();
                for attempt in 1..=ATTEMPTS {
                    let request = CommandTolRequest {
                        min_pitch: 0.0,
                        yaw: f32::NAN,
                        latitude: f32::NAN,
                        longitude: f32::NAN,
                        altitude: 0.0,
                    };
                    match service.call(context, request, REPLY_WAIT, &mut idle) {
                        Call::Reply(r) if r.success => {
                            return Outcome {
                                confirmed: true,
                                detail: format!(
                                    "{} accepted the land (MAV_RESULT {} {}, attempt {attempt})",
                                    service.name,
                                    r.result,
                                    mav_result(r.result)
                                ),
                            };
                        }
                        Call::Reply(r) => why.push(format!(
                            "{} refused the land (MAV_RESULT {} {})",
                            service.name,
                            r.result,
                            mav_result(r.result)
                        )),
                        other => why.push(service.failure(&other)),
                    }
                    pause(attempt, &mut idle);
                }
                given_up(&why)
            }
            Lander::Crazyflie { stop, land } => {
                // Streamed setpoints outrank the high-level commander's land until told they
                // stopped.
                let stopped = retry(context, stop, &mut idle, || NotifySetpointsStopRequest {
                    group_mask: 0,
                    remain_valid_millisecs: 100,
                });
                let landed = retry(context, land, &mut idle, || CrazyflieMoveRequest {
                    group_mask: 0,
                    height: CF_LAND_HEIGHT_M,
                    duration: ros_duration(CF_MOVE_DURATION),
                });
                match (stopped, landed) {
                    (Ok(_), Ok(n)) => Outcome {
                        confirmed: true,
                        detail: format!("{} accepted the land (attempt {n})", land.name),
                    },
                    (Err(why), Ok(n)) => Outcome {
                        confirmed: true,
                        detail: format!(
                            "{} accepted the land (attempt {n}), but {}: the streamed hover \
                             may hold it until it times out",
                            land.name, why
                        ),
                    },
                    (_, Err(why)) => given_up(&[why]),
                }
            }
        }
    }

    /// Tells the vehicle to take off and waits until it says it is up (or a fixed settle for
    /// a topic); an error when it did not.
    pub(crate) fn takeoff(&mut self, settle: Duration) -> std::result::Result<String, String> {
        let Self {
            context,
            launcher,
            tello,
            ..
        } = self;
        let mut idle = || {};
        match launcher {
            None => Err("no take-off in this profile".into()),
            Some(Launcher::Topic(w)) => {
                let topic = match &self.profile.takeoff {
                    Some(TakeoffRequest::Topic(t)) => t.as_str(),
                    _ => "",
                };
                match w.deliver(Empty::default(), LAND_ACK_WAIT, &mut idle) {
                    Delivery::Acknowledged => {}
                    failed => return Err(delivery_failure(topic, "take-off", failed)),
                }
                std::thread::sleep(settle);
                Ok(format!(
                    "take-off acknowledged; flying after {:.1} s",
                    settle.as_secs_f64()
                ))
            }
            Some(Launcher::Tello) => match tello {
                Some(t) => {
                    let o = tello_command(t, context, "takeoff", &mut idle);
                    if o.confirmed {
                        Ok(o.detail)
                    } else {
                        Err(o.detail)
                    }
                }
                None => Err("no tello_action client".into()),
            },
            Some(Launcher::Crazyflie(service, height)) => {
                let height = *height;
                let n = retry(context, service, &mut idle, || CrazyflieMoveRequest {
                    group_mask: 0,
                    height,
                    duration: ros_duration(CF_MOVE_DURATION),
                })?;
                std::thread::sleep(CF_MOVE_DURATION + Duration::from_millis(500));
                Ok(format!(
                    "{} accepted the take-off to {height} m (attempt {n})",
                    service.name
                ))
            }
        }
    }
}

fn hover_decision() -> Decision {
    Decision {
        action: flightlog::messages::Action::Hover,
        pitch: 0.0,
        roll: 0.0,
        yaw: 0.0,
        out_of_bounds_s: 0.0,
    }
}

fn write(writer: &CommandWriter, output: &CommandOutput, decision: &Decision) -> bool {
    let twist = output.twist(decision);
    match writer {
        CommandWriter::Twist(w) => w.publish(twist).is_ok(),
        CommandWriter::Hover(w, height) => w
            .publish(Hover {
                header: Header::new(crate::source::wall_ns(), "base_link"),
                vx: twist.linear.x as f32,
                vy: twist.linear.y as f32,
                yaw_rate: twist.angular.z as f32,
                z_distance: *height,
            })
            .is_ok(),
    }
}

fn ros_duration(d: Duration) -> RosDuration {
    RosDuration {
        sec: i32::try_from(d.as_secs()).unwrap_or(i32::MAX),
        nanosec: d.subsec_nanos(),
    }
}

fn pause(attempt: u32, idle: &mut dyn FnMut()) {
    if attempt < ATTEMPTS {
        let until = Instant::now() + RETRY_PAUSE;
        while Instant::now() < until {
            idle();
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

fn given_up(why: &[String]) -> Outcome {
    let mut reasons: Vec<&str> = Vec::new();
    for w in why {
        if !reasons.contains(&w.as_str()) {
            reasons.push(w);
        }
    }
    Outcome {
        confirmed: false,
        detail: format!("asked {ATTEMPTS} times: {}", reasons.join("; ")),
    }
}

/// A service with an empty reply asked until it answers: the attempt that did, or why not.
fn retry<Req: Message + Clone + 'static>(
    context: &Context,
    service: &Service<Req, Empty>,
    idle: &mut dyn FnMut(),
    request: impl Fn() -> Req,
) -> std::result::Result<u32, String> {
    let mut why = Vec::new();
    for attempt in 1..=ATTEMPTS {
        match service.call(context, request(), REPLY_WAIT, idle) {
            Call::Reply(_) => return Ok(attempt),
            other => why.push(service.failure(&other)),
        }
        pause(attempt, idle);
    }
    Err(given_up(&why).detail)
}

/// A land on a topic: sent and waited on until the driver's reader acknowledged it (the flight
/// ends after a land, and the process soon after: reliable delivery, not only queued), sent
/// again up to [`ATTEMPTS`] times on a link that loses it, the hover streamed meanwhile.
fn topic_land(
    land: &AcknowledgedPublisher<Empty>,
    request: &LandRequest,
    idle: &mut dyn FnMut(),
) -> Outcome {
    let topic = request.topic().unwrap_or_default();
    let mut why = Vec::new();
    for attempt in 1..=ATTEMPTS {
        match land.deliver(Empty::default(), LAND_ACK_WAIT, idle) {
            Delivery::Acknowledged => {
                return Outcome {
                    confirmed: true,
                    detail: format!(
                        "land on {topic} acknowledged by the driver (attempt {attempt})"
                    ),
                };
            }
            failed => why.push(delivery_failure(topic, "land", failed)),
        }
    }
    given_up(&why)
}

/// Why a message on a topic did not get through, in words.
fn delivery_failure(topic: &str, what: &str, delivery: Delivery) -> String {
    let wait = LAND_ACK_WAIT.as_secs_f64();
    match delivery {
        Delivery::Acknowledged => String::new(),
        Delivery::NoReader => format!(
            "no reader of {topic} on the graph within {wait:.1} s (is the driver running, on \
             this domain?)"
        ),
        Delivery::NotAcknowledged => {
            format!("{topic}: the {what} was sent but not acknowledged within {wait:.1} s")
        }
        Delivery::NotSent => format!("{topic}: the {what} could not be published"),
    }
}

/// A Tello command through tello_action, retried while the driver is busy or not connected,
/// then the drone's own answer on tello_response.
fn tello_command(
    tello: &TelloLink,
    context: &Context,
    cmd: &str,
    idle: &mut dyn FnMut(),
) -> Outcome {
    let mut why = Vec::new();
    for attempt in 1..=ATTEMPTS {
        // Answers to earlier commands are not this one's.
        while let Ok(Some(_)) = tello.responses.take() {}
        let request = TelloActionRequest { cmd: cmd.into() };
        match tello.action.call(context, request, REPLY_WAIT, idle) {
            Call::Reply(r) if r.rc == 1 => {
                let deadline = Instant::now() + TELLO_DONE_WAIT;
                loop {
                    if let Ok(Some((answer, _))) = tello.responses.take() {
                        if answer.rc == 1 {
                            return Outcome {
                                confirmed: true,
                                detail: format!(
                                    "{} {cmd}: the drone answered {:?} (attempt {attempt})",
                                    tello.action.name,
                                    short(&answer.str)
                                ),
                            };
                        }
                        why.push(format!(
                            "the drone answered {cmd} with {} {:?}",
                            if answer.rc == 3 { "TIMEOUT" } else { "ERROR" },
                            short(&answer.str)
                        ));
                        break;
                    }
                    if Instant::now() >= deadline {
                        // Taken, but the drone never said it was done: not confirmed, and not
                        // asked again (a second `land` would be refused as busy).
                        return Outcome {
                            confirmed: false,
                            detail: format!(
                                "{} took {cmd} but no answer came on tello_response within {} s",
                                tello.action.name,
                                TELLO_DONE_WAIT.as_secs()
                            ),
                        };
                    }
                    idle();
                    std::thread::sleep(Duration::from_millis(10));
                }
            }
            Call::Reply(r) => why.push(format!(
                "{} answered {} ({})",
                tello.action.name,
                r.rc,
                tello_rc(r.rc)
            )),
            other => why.push(tello.action.failure(&other)),
        }
        pause(attempt, idle);
    }
    given_up(&why)
}

/// At most 80 characters of a driver's text (printed with `{:?}`, so escaped).
fn short(text: &str) -> String {
    text.chars().take(80).collect()
}
