//! Where on a ROS 2 wire (`fly --source ros2:…`, `sim serve`): the domain and the network, and
//! the vehicle's driver.

use anyhow::{Result, bail};

use crate::shared::terminal::errln;
use ros2link::WireOptions;

/// The ROS 2 domain and network.
#[derive(clap::Args, Clone)]
pub struct WireArgs {
    /// ROS 2 domain id (default: ROS_DOMAIN_ID, else 0).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u16).range(0..=232))]
    pub domain: Option<u16>,
    /// Discovery on 127.0.0.1 only (peers on this machine): nothing goes out of other
    /// interfaces.
    #[arg(long)]
    pub loopback: bool,
    /// Join a secured graph (SROS2) with this keystore, as `ros2 security` lays it out
    /// (default: ROS_SECURITY_KEYSTORE when ROS_SECURITY_ENABLE=true). Given here, security is
    /// enforced: a missing or bad enclave is an error, never an unsecured flight.
    #[arg(long, value_name = "DIR")]
    pub keystore: Option<std::path::PathBuf>,
    /// The enclave to join with, a ROS namespace (`/cbl/fly`: KEYSTORE/enclaves/cbl/fly;
    /// default: ROS_SECURITY_ENCLAVE_OVERRIDE, else `/`). Implies security, enforced.
    #[arg(long, value_name = "NAME")]
    pub enclave: Option<String>,
}

impl WireArgs {
    /// The wire options: the domain, the network, and security decided as rcl does
    /// (`ROS_SECURITY_ENABLE`, `ROS_SECURITY_STRATEGY`, `--keystore`, `--enclave`; a
    /// Permissive fall-back to unsecured is one warning on stderr).
    pub fn wire(&self) -> Result<WireOptions> {
        let env = |name: &str| std::env::var(name).ok();
        let security = match ros2link::security::decide(
            self.keystore.as_deref(),
            self.enclave.as_deref(),
            &env,
        )? {
            ros2link::SecurityDecision::Off => None,
            ros2link::SecurityDecision::Secured(security) => Some(security),
            ros2link::SecurityDecision::Unsecured { warning } => {
                errln!("cbl: warning: {warning}");
                None
            }
        };
        Ok(WireOptions {
            domain: WireOptions::domain_from(self.domain)?,
            loopback_only: self.loopback,
            security,
        })
    }
}

/// The vehicle's driver (`--vehicle` and what goes with it).
#[derive(clap::Args, Clone)]
pub struct VehicleArgs {
    /// The drone's driver, which sets the command topic and its units, the land and the
    /// take-off: `generic` (geometry_msgs/msg/Twist setpoints in [-1, 1] on /cmd_vel —
    /// linear.x pitch forward, linear.y roll left, angular.z yaw left, all zero hovers —
    /// std_msgs/msg/Empty on /land; what `cbl sim serve` takes by default), `ardrone` (ardrone_autonomy:
    /// /cmd_vel, /ardrone/land, camera /ardrone/front/image_raw), `tello` (tello_ros: /cmd_vel,
    /// land and take-off through the /tello_action service, camera /image_raw), `mavros`
    /// (MAVROS with setpoint_velocity's mav_frame BODY_NED: m/s and rad/s on
    /// /mavros/setpoint_velocity/cmd_vel_unstamped, streamed at 5 Hz at least, land through
    /// /mavros/cmd/land; arm and switch to offboard yourself) or `crazyflie` (Crazyswarm2:
    /// crazyflie_interfaces/msg/Hover on /cf231/cmd_hover streamed at 5 Hz at least,
    /// /cf231/notify_setpoints_stop then /cf231/land). A land service that refuses, times out
    /// or is absent is asked 3 times; a land not confirmed is a WARNING and exit 1. `cbl sim
    /// serve --vehicle` serves the same interface.
    #[arg(long, value_enum, default_value_t = VehicleArg::Generic)]
    pub vehicle: VehicleArg,
    /// The namespace of the driver's topics and services (default: none; /mavros for mavros,
    /// /cf231 for crazyflie).
    #[arg(long, value_name = "NS")]
    pub vehicle_ns: Option<String>,
    /// The ROS 2 middleware the driver runs on, which decides how services map to DDS:
    /// rmw_fastrtps_cpp (ROS 2's default) or rmw_cyclonedds_cpp [default: RMW_IMPLEMENTATION,
    /// else rmw_fastrtps_cpp].
    #[arg(long, value_name = "RMW")]
    pub rmw: Option<String>,
    /// Speed at setpoint 1 for the drivers that take velocities (mavros, crazyflie), m/s.
    #[arg(long, default_value_t = 1.0, value_name = "M_S")]
    pub max_speed: f64,
    /// Yaw rate at setpoint 1 for the drivers that take velocities, rad/s.
    #[arg(long, default_value_t = 1.0, value_name = "RAD_S")]
    pub max_yaw_rate: f64,
    /// The height a Crazyflie holds and takes off to, m.
    #[arg(long, default_value_t = 0.5, value_name = "M")]
    pub hover_height: f64,
}

impl VehicleArgs {
    /// The driver profile, with `cmd_topic` and `land_topic` over its own.
    pub fn profile(
        &self,
        cmd_topic: Option<&str>,
        land_topic: Option<&str>,
    ) -> Result<ros2link::VehicleProfile> {
        let mut options = ros2link::VehicleOptions::new(self.vehicle.vehicle());
        options.namespace = self.vehicle_ns.clone();
        options.max_speed_mps = self.max_speed;
        options.max_yaw_rate_rps = self.max_yaw_rate;
        options.height_m = self.hover_height;
        options.rmw = match &self.rmw {
            Some(name) => ros2link::Rmw::from_name(name)?,
            None => ros2link::Rmw::from_env()?,
        };
        let mut profile = options.profile()?;
        if let Some(topic) = cmd_topic {
            match &mut profile.command {
                ros2link::vehicle::CommandOutput::Twist { topic: t, .. }
                | ros2link::vehicle::CommandOutput::Hover { topic: t, .. } => *t = topic.into(),
            }
        }
        if let Some(topic) = land_topic {
            match &mut profile.land {
                ros2link::vehicle::LandRequest::Topic(t) => *t = topic.into(),
                other => bail!(
                    "--land-topic: a {} lands through {} (--vehicle-ns moves it)",
                    self.vehicle.vehicle().name(),
                    other.describe()
                ),
            }
        }
        Ok(profile)
    }
}

/// `--vehicle`.
#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum VehicleArg {
    Generic,
    Ardrone,
    Tello,
    Mavros,
    Crazyflie,
}

impl VehicleArg {
    /// The profile it names.
    pub fn vehicle(self) -> ros2link::Vehicle {
        match self {
            VehicleArg::Generic => ros2link::Vehicle::Generic,
            VehicleArg::Ardrone => ros2link::Vehicle::Ardrone,
            VehicleArg::Tello => ros2link::Vehicle::Tello,
            VehicleArg::Mavros => ros2link::Vehicle::Mavros,
            VehicleArg::Crazyflie => ros2link::Vehicle::Crazyflie,
        }
    }
}
