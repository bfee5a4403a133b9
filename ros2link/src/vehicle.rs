//! Driver profiles: how the drone drivers people fly take a live flight's commands, its land
//! and its take-off (`cbl fly --vehicle`). Each profile is read from its driver's own sources
//! (docs/CONVENTIONS.md names them):
//!
//! | `--vehicle` | commands | land | take-off |
//! |---|---|---|---|
//! | `generic` | Twist setpoints in [−1, 1] on `/cmd_vel` | `std_msgs/Empty` on `/land` | `/takeoff` |
//! | `ardrone` (ardrone_autonomy) | Twist setpoints on `/cmd_vel` | Empty on `/ardrone/land` | `/ardrone/takeoff` |
//! | `tello` (tello_ros) | Twist setpoints on `/cmd_vel` | service `/tello_action` `land` | `takeoff` |
//! | `mavros` (MAVROS) | Twist in m/s, rad/s on `/mavros/setpoint_velocity/cmd_vel_unstamped` | service `/mavros/cmd/land` | — |
//! | `crazyflie` (Crazyswarm2) | `crazyflie_interfaces/Hover` on `/cf231/cmd_hover` | `/cf231/notify_setpoints_stop`, then `/cf231/land` | `/cf231/takeoff` |

use std::time::Duration;

use pilot::Decision;
use ros2_client::dds::ServiceMapping;

use crate::source::CameraType;
use crate::wire::Twist;
use crate::{Error, Result};

/// The driver a live flight flies through.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Vehicle {
    /// `/cmd_vel` setpoints and a land topic (what `cbl sim serve` takes).
    Generic,
    /// The Parrot AR.Drone through ardrone_autonomy (ROS 1, through ros1_bridge).
    Ardrone,
    /// DJI/Ryze Tello through tello_ros.
    Tello,
    /// PX4 or ArduPilot through MAVROS.
    Mavros,
    /// Bitcraze Crazyflie through Crazyswarm2.
    Crazyflie,
}

impl Vehicle {
    /// Every profile, in the order `--help` lists them.
    pub const ALL: [Vehicle; 5] = [
        Vehicle::Generic,
        Vehicle::Ardrone,
        Vehicle::Tello,
        Vehicle::Mavros,
        Vehicle::Crazyflie,
    ];

    /// The profile's name (`--vehicle NAME`, recorded in `cbl.flight`).
    pub fn name(self) -> &'static str {
        match self {
            Vehicle::Generic => "generic",
            Vehicle::Ardrone => "ardrone",
            Vehicle::Tello => "tello",
            Vehicle::Mavros => "mavros",
            Vehicle::Crazyflie => "crazyflie",
        }
    }

    /// The namespace the driver's names live in by default (`--vehicle-ns`).
    pub fn default_namespace(self) -> &'static str {
        match self {
            Vehicle::Generic | Vehicle::Ardrone | Vehicle::Tello => "",
            Vehicle::Mavros => "/mavros",
            // Crazyswarm2's first robot in crazyflies.yaml.
            Vehicle::Crazyflie => "/cf231",
        }
    }
}

/// Which ROS 2 middleware the vehicle's driver runs on: services map to DDS differently.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rmw {
    /// eProsima Fast DDS (`rmw_fastrtps_cpp`, ROS 2's default): the request's sample identity
    /// travels in the reply's inline QoS.
    FastDds,
    /// Eclipse Cyclone DDS (`rmw_cyclonedds_cpp`): a 16-byte header in the payload.
    CycloneDds,
}

impl Rmw {
    /// `RMW_IMPLEMENTATION` as ROS 2 reads it (unset: Fast DDS, ROS 2's default); an
    /// implementation that is not DDS, or not known, is an error.
    pub fn from_env() -> Result<Self> {
        match std::env::var("RMW_IMPLEMENTATION") {
            Ok(name) if !name.trim().is_empty() => Self::from_name(name.trim()),
            _ => Ok(Rmw::FastDds),
        }
    }

    /// `rmw_fastrtps_cpp`, `rmw_fastrtps_dynamic_cpp`, `rmw_cyclonedds_cpp`, or the short
    /// `fastdds`, `cyclonedds`.
    pub fn from_name(name: &str) -> Result<Self> {
        match name {
            "rmw_fastrtps_cpp" | "rmw_fastrtps_dynamic_cpp" | "fastdds" | "fastrtps" => {
                Ok(Rmw::FastDds)
            }
            "rmw_cyclonedds_cpp" | "cyclonedds" => Ok(Rmw::CycloneDds),
            other => Err(Error::Wire(format!(
                "RMW_IMPLEMENTATION={other:?}: cbl speaks DDS and maps services as \
                 rmw_fastrtps_cpp or rmw_cyclonedds_cpp (--rmw)"
            ))),
        }
    }

    /// The name ROS 2 gives it.
    pub fn name(self) -> &'static str {
        match self {
            Rmw::FastDds => "rmw_fastrtps_cpp",
            Rmw::CycloneDds => "rmw_cyclonedds_cpp",
        }
    }

    pub(crate) fn mapping(self) -> ServiceMapping {
        match self {
            Rmw::FastDds => ServiceMapping::Enhanced,
            Rmw::CycloneDds => ServiceMapping::Cyclone,
        }
    }
}

/// What a user sets about the vehicle (`cbl fly --vehicle …`).
#[derive(Debug, Clone)]
pub struct VehicleOptions {
    /// The driver.
    pub vehicle: Vehicle,
    /// The namespace of the driver's topics and services (`None`: the profile's).
    pub namespace: Option<String>,
    /// Speed at setpoint 1 for a driver that takes velocities (MAVROS, Crazyflie), m/s.
    pub max_speed_mps: f64,
    /// Yaw rate at setpoint 1 for a driver that takes velocities, rad/s.
    pub max_yaw_rate_rps: f64,
    /// Height a Crazyflie holds and takes off to, m.
    pub height_m: f64,
    /// The driver's middleware.
    pub rmw: Rmw,
}

impl VehicleOptions {
    /// `vehicle` with the defaults: 1 m/s and 1 rad/s at setpoint 1, 0.5 m high (Crazyswarm2's
    /// vel_mux), Fast DDS.
    pub fn new(vehicle: Vehicle) -> Self {
        Self {
            vehicle,
            namespace: None,
            max_speed_mps: 1.0,
            max_yaw_rate_rps: 1.0,
            height_m: 0.5,
            rmw: Rmw::FastDds,
        }
    }

    /// The profile these options give: every topic and service by its full name.
    pub fn profile(&self) -> Result<VehicleProfile> {
        let ns = self
            .namespace
            .clone()
            .unwrap_or_else(|| self.vehicle.default_namespace().to_string());
        let ns = ns.trim_end_matches('/');
        if !ns.is_empty() && !ns.starts_with('/') {
            return Err(Error::Wire(format!(
                "--vehicle-ns {ns:?}: a namespace starts with '/'"
            )));
        }
        for (what, v) in [
            ("--max-speed", self.max_speed_mps),
            ("--max-yaw-rate", self.max_yaw_rate_rps),
            ("--hover-height", self.height_m),
        ] {
            if !(v.is_finite() && v > 0.0 && v <= 10.0) {
                return Err(Error::Wire(format!("{what} must be in (0, 10]")));
            }
        }
        let name = |relative: &str| format!("{ns}/{relative}");
        let velocity = Scale::Velocity {
            max_speed_mps: self.max_speed_mps,
            max_yaw_rate_rps: self.max_yaw_rate_rps,
        };
        let profile = match self.vehicle {
            Vehicle::Generic => VehicleProfile {
                vehicle: self.vehicle,
                camera: None,
                command: CommandOutput::Twist {
                    topic: name("cmd_vel"),
                    scale: Scale::Fractions,
                },
                land: LandRequest::Topic(name("land")),
                takeoff: Some(TakeoffRequest::Topic(name("takeoff"))),
                keepalive: None,
                rmw: self.rmw,
            },
            Vehicle::Ardrone => VehicleProfile {
                vehicle: self.vehicle,
                camera: Some((name("ardrone/front/image_raw"), CameraType::Raw)),
                command: CommandOutput::Twist {
                    topic: name("cmd_vel"),
                    scale: Scale::Fractions,
                },
                land: LandRequest::Topic(name("ardrone/land")),
                takeoff: Some(TakeoffRequest::Topic(name("ardrone/takeoff"))),
                keepalive: None,
                rmw: self.rmw,
            },
            Vehicle::Tello => VehicleProfile {
                vehicle: self.vehicle,
                camera: Some((name("image_raw"), CameraType::Raw)),
                // tello_driver maps [-1, 1] to the SDK's `rc` [-100, 100].
                command: CommandOutput::Twist {
                    topic: name("cmd_vel"),
                    scale: Scale::Fractions,
                },
                land: LandRequest::TelloAction {
                    service: name("tello_action"),
                    response_topic: name("tello_response"),
                },
                takeoff: Some(TakeoffRequest::TelloAction {
                    service: name("tello_action"),
                    response_topic: name("tello_response"),
                }),
                keepalive: None,
                rmw: self.rmw,
            },
            Vehicle::Mavros => VehicleProfile {
                vehicle: self.vehicle,
                camera: None,
                // The setpoint_velocity plugin with mav_frame BODY_NED: x forward, y left,
                // yaw rate counter-clockwise (REP 103), m/s and rad/s.
                command: CommandOutput::Twist {
                    topic: name("setpoint_velocity/cmd_vel_unstamped"),
                    scale: velocity,
                },
                land: LandRequest::CommandTol {
                    service: name("cmd/land"),
                },
                // Arming and OFFBOARD/GUIDED are the operator's (a ground station).
                takeoff: None,
                // PX4 leaves OFFBOARD below 2 Hz of setpoints.
                keepalive: Some(Duration::from_millis(200)),
                rmw: self.rmw,
            },
            Vehicle::Crazyflie => VehicleProfile {
                vehicle: self.vehicle,
                camera: None,
                command: CommandOutput::Hover {
                    topic: name("cmd_hover"),
                    scale: velocity,
                    height_m: self.height_m,
                },
                land: LandRequest::Crazyflie {
                    stop_service: name("notify_setpoints_stop"),
                    land_service: name("land"),
                },
                takeoff: Some(TakeoffRequest::Crazyflie {
                    service: name("takeoff"),
                    height_m: self.height_m,
                }),
                // The firmware levels out after 0.5 s without a setpoint and stops the
                // motors after 2 s.
                keepalive: Some(Duration::from_millis(200)),
                rmw: self.rmw,
            },
        };
        Ok(profile)
    }
}

/// How setpoints in [−1, 1] become the driver's numbers.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Scale {
    /// As they are: fractions of the vehicle's limits (ardrone_autonomy, tello_ros).
    Fractions,
    /// Velocities: pitch and roll times `max_speed_mps`, yaw times `max_yaw_rate_rps`.
    Velocity {
        /// m/s at setpoint 1.
        max_speed_mps: f64,
        /// rad/s at setpoint 1.
        max_yaw_rate_rps: f64,
    },
}

impl Scale {
    /// (forward, left, yaw-left) in the driver's units.
    pub fn apply(self, pitch: f64, roll: f64, yaw: f64) -> (f64, f64, f64) {
        match self {
            Scale::Fractions => (pitch, roll, yaw),
            Scale::Velocity {
                max_speed_mps,
                max_yaw_rate_rps,
            } => (
                pitch * max_speed_mps,
                roll * max_speed_mps,
                yaw * max_yaw_rate_rps,
            ),
        }
    }
}

/// Where decisions go.
#[derive(Debug, Clone, PartialEq)]
pub enum CommandOutput {
    /// `geometry_msgs/msg/Twist`: `linear.x` forward, `linear.y` left, `angular.z` yaw left.
    Twist {
        /// The topic.
        topic: String,
        /// Its units.
        scale: Scale,
    },
    /// `crazyflie_interfaces/msg/Hover`: `vx`, `vy` (m/s), `yaw_rate` (rad/s), and the height
    /// to hold.
    Hover {
        /// The topic.
        topic: String,
        /// Its units.
        scale: Scale,
        /// `z_distance`, m.
        height_m: f64,
    },
}

impl CommandOutput {
    /// The topic commands go to.
    pub fn topic(&self) -> &str {
        match self {
            CommandOutput::Twist { topic, .. } | CommandOutput::Hover { topic, .. } => topic,
        }
    }

    /// The Twist a decision is (for a Hover output: the Twist of the same velocities, as
    /// recorded and compared).
    pub fn twist(&self, decision: &Decision) -> Twist {
        let scale = match self {
            CommandOutput::Twist { scale, .. } | CommandOutput::Hover { scale, .. } => *scale,
        };
        let (x, y, yaw) = scale.apply(decision.pitch, decision.roll, decision.yaw);
        Twist::from_setpoints(x, y, yaw)
    }
}

/// How the vehicle is told to land.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum LandRequest {
    /// `std_msgs/msg/Empty` on a topic, waited on until the driver's reader acknowledged it
    /// (sent again up to 3 times).
    Topic(String),
    /// tello_ros: `tello_msgs/srv/TelloAction` `{cmd: "land"}`, then the drone's answer on
    /// `tello_msgs/msg/TelloResponse`.
    TelloAction {
        /// The service.
        service: String,
        /// Where the drone's answer comes.
        response_topic: String,
    },
    /// MAVROS: `mavros_msgs/srv/CommandTOL` (MAV_CMD_NAV_LAND where the vehicle is).
    CommandTol {
        /// The service.
        service: String,
    },
    /// Crazyswarm2: `crazyflie_interfaces/srv/NotifySetpointsStop` (the streamed setpoints
    /// end), then `crazyflie_interfaces/srv/Land`.
    Crazyflie {
        /// notify_setpoints_stop.
        stop_service: String,
        /// land.
        land_service: String,
    },
}

impl LandRequest {
    /// How it is asked, for the flight's record and messages.
    pub fn describe(&self) -> String {
        match self {
            LandRequest::Topic(t) => format!("std_msgs/msg/Empty on {t}"),
            LandRequest::TelloAction {
                service,
                response_topic,
            } => format!(
                "service {service} (tello_msgs/srv/TelloAction \"land\"), answer on \
                 {response_topic}"
            ),
            LandRequest::CommandTol { service } => {
                format!("service {service} (mavros_msgs/srv/CommandTOL)")
            }
            LandRequest::Crazyflie {
                stop_service,
                land_service,
            } => format!(
                "services {stop_service} (crazyflie_interfaces/srv/NotifySetpointsStop), then \
                 {land_service} (crazyflie_interfaces/srv/Land)"
            ),
        }
    }

    /// The topic a shadow flight watches for lands (only a topic can be watched).
    pub fn topic(&self) -> Option<&str> {
        match self {
            LandRequest::Topic(t) => Some(t),
            _ => None,
        }
    }
}

/// How the vehicle is told to take off (`cbl fly --takeoff`).
#[derive(Debug, Clone, PartialEq)]
pub enum TakeoffRequest {
    /// `std_msgs/msg/Empty` on a topic.
    Topic(String),
    /// tello_ros: `{cmd: "takeoff"}`, then the answer on `tello_response`.
    TelloAction {
        /// The service.
        service: String,
        /// Where the drone's answer comes.
        response_topic: String,
    },
    /// Crazyswarm2: `crazyflie_interfaces/srv/Takeoff` to a height.
    Crazyflie {
        /// takeoff.
        service: String,
        /// The height, m.
        height_m: f64,
    },
}

impl TakeoffRequest {
    /// How it is asked.
    pub fn describe(&self) -> String {
        match self {
            TakeoffRequest::Topic(t) => format!("std_msgs/msg/Empty on {t}"),
            TakeoffRequest::TelloAction { service, .. } => {
                format!("service {service} (tello_msgs/srv/TelloAction \"takeoff\")")
            }
            TakeoffRequest::Crazyflie { service, height_m } => {
                format!("service {service} (crazyflie_interfaces/srv/Takeoff to {height_m} m)")
            }
        }
    }
}

/// A driver's interface, every name resolved.
#[derive(Debug, Clone, PartialEq)]
pub struct VehicleProfile {
    /// Which driver.
    pub vehicle: Vehicle,
    /// The camera the driver publishes, when it has one (`--source ros2` without a topic).
    pub camera: Option<(String, CameraType)>,
    /// Where decisions go.
    pub command: CommandOutput,
    /// How it lands.
    pub land: LandRequest,
    /// How it takes off (`None`: the operator does).
    pub takeoff: Option<TakeoffRequest>,
    /// A driver that needs setpoints streamed: the last command is sent again after this long
    /// without one.
    pub keepalive: Option<Duration>,
    /// The middleware its services are mapped by.
    pub rmw: Rmw,
}

impl VehicleProfile {
    /// The generic driver with its defaults: Twist setpoints on `/cmd_vel`, Empty on `/land`
    /// and `/takeoff`, Fast DDS.
    pub fn generic() -> Self {
        VehicleProfile {
            vehicle: Vehicle::Generic,
            camera: None,
            command: CommandOutput::Twist {
                topic: "/cmd_vel".into(),
                scale: Scale::Fractions,
            },
            land: LandRequest::Topic("/land".into()),
            takeoff: Some(TakeoffRequest::Topic("/takeoff".into())),
            keepalive: None,
            rmw: Rmw::FastDds,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use flightlog::messages::Action;

    fn decision(pitch: f64, roll: f64, yaw: f64) -> Decision {
        Decision {
            action: Action::Forward,
            pitch,
            roll,
            yaw,
            out_of_bounds_s: 0.0,
        }
    }

    #[test]
    fn each_profile_names_its_drivers_topics_and_services() {
        let p = VehicleOptions::new(Vehicle::Tello).profile().unwrap();
        assert_eq!(p.command.topic(), "/cmd_vel");
        assert_eq!(p.camera, Some(("/image_raw".into(), CameraType::Raw)));
        assert!(
            matches!(&p.land, LandRequest::TelloAction { service, .. } if service == "/tello_action")
        );
        let p = VehicleOptions::new(Vehicle::Mavros).profile().unwrap();
        assert_eq!(
            p.command.topic(),
            "/mavros/setpoint_velocity/cmd_vel_unstamped"
        );
        assert_eq!(
            p.land,
            LandRequest::CommandTol {
                service: "/mavros/cmd/land".into()
            }
        );
        assert!(p.takeoff.is_none());
        let mut o = VehicleOptions::new(Vehicle::Crazyflie);
        o.namespace = Some("/cf5/".into());
        let p = o.profile().unwrap();
        assert_eq!(p.command.topic(), "/cf5/cmd_hover");
        assert!(
            matches!(&p.land, LandRequest::Crazyflie { stop_service, land_service }
                if stop_service == "/cf5/notify_setpoints_stop" && land_service == "/cf5/land")
        );
        let p = VehicleOptions::new(Vehicle::Ardrone).profile().unwrap();
        assert_eq!(p.land.topic(), Some("/ardrone/land"));
        let p = VehicleOptions::new(Vehicle::Generic).profile().unwrap();
        assert_eq!(
            (p.command.topic(), p.land.topic()),
            ("/cmd_vel", Some("/land"))
        );
        assert_eq!(p, VehicleProfile::generic());
        o.namespace = Some("cf5".into());
        assert!(o.profile().is_err());
    }

    #[test]
    fn velocity_drivers_get_setpoints_scaled_fraction_drivers_as_they_are() {
        let d = decision(0.3, -0.5, 0.25);
        let tello = VehicleOptions::new(Vehicle::Tello).profile().unwrap();
        assert_eq!(
            tello.command.twist(&d),
            Twist::from_setpoints(0.3, -0.5, 0.25)
        );
        let mut o = VehicleOptions::new(Vehicle::Mavros);
        o.max_speed_mps = 2.0;
        o.max_yaw_rate_rps = 0.5;
        let mavros = o.profile().unwrap();
        assert_eq!(
            mavros.command.twist(&d),
            Twist::from_setpoints(0.6, -1.0, 0.125)
        );
        o.max_speed_mps = f64::NAN;
        assert!(o.profile().is_err());
    }

    #[test]
    fn the_middleware_comes_from_its_ros_name() {
        assert_eq!(
            Rmw::from_name("rmw_cyclonedds_cpp").unwrap(),
            Rmw::CycloneDds
        );
        assert_eq!(Rmw::from_name("rmw_fastrtps_cpp").unwrap(), Rmw::FastDds);
        assert!(Rmw::from_name("rmw_zenoh_cpp").is_err());
    }
}
