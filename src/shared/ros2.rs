//! Where on a ROS 2 wire (`fly --source ros2:…`, `sim serve`): the domain and the network.

use anyhow::Result;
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
}

impl WireArgs {
    /// The wire options.
    pub fn wire(&self) -> Result<WireOptions> {
        Ok(WireOptions {
            domain: WireOptions::domain_from(self.domain)?,
            loopback_only: self.loopback,
        })
    }
}
