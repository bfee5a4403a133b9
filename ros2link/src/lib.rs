//! `cbl` on a ROS 2 wire, in pure Rust (RustDDS through `ros2-client`; no ROS installation):
//!
//! * [`Ros2Source`]: a live camera topic (`sensor_msgs/msg/CompressedImage` or
//!   `sensor_msgs/msg/Image`) as a [`flightloop::Source`], whose decisions go out as
//!   `geometry_msgs/msg/Twist` on the command topic and `std_msgs/msg/Empty` on the land
//!   topic; frames out of order, duplicated, stamped in the future, too big or undecodable
//!   are reported, never processed; a silent camera makes the vehicle hover, then land;
//! * [`serve()`]: the simulator as a ROS 2 drone (`cbl sim serve`);
//! * [`state`]: the navigator's estimates, decisions, the CBL as Foxglove image annotations
//!   and `/diagnostics` on the graph during a live flight;
//! * [`wire`]: the participant (domain, loopback-only discovery), rmw's QoS profiles, the
//!   message types the flight log does not define.
//!
//! The rest of the toolkit does not depend on this crate; only the `cbl` binary does.
#![deny(missing_docs)]
// Library code reads untrusted frames: no hidden panics (tests may unwrap).
#![cfg_attr(
    not(test),
    deny(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)
)]

pub mod driver;
pub mod security;
pub mod serve;
pub mod source;
pub mod state;
pub mod vehicle;
pub mod wire;

pub use security::{Decision as SecurityDecision, Security, Strategy};
pub use serve::{ServeOptions, ServeReport, serve};
pub use source::{CameraType, LinkOptions, Ros2Source};
pub use state::{StateOptions, StatePublisher, StateSummary, StateTap};
pub use vehicle::{Rmw, Vehicle, VehicleOptions, VehicleProfile};
pub use wire::{CameraQos, WireOptions};

/// The topic `cbl sim serve` publishes its ground truth on (`cbl_msgs/msg/TruthState`).
pub const TRUTH_TOPIC: &str = "/cbl/sim/truth";
/// The topic `cbl sim serve` publishes its crash or end of corridor on
/// (`cbl_msgs/msg/FlightEvent`).
pub const EVENT_TOPIC: &str = "/cbl/sim/event";

/// Everything that can go wrong on the wire.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// Joining the wire, a topic, a publisher or a subscription.
    #[error("ROS 2: {0}")]
    Wire(String),
    /// No frame came.
    #[error("{0}")]
    NoFrames(String),
    /// A secured graph cannot be joined (the keystore, the enclave, the strategy).
    #[error("ROS 2 security: {0}")]
    Security(String),
}

/// Result with this crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;
