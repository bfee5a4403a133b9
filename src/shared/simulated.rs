//! The simulated corridor flight of `fly` and `sim serve`: which corridor, the wind, the start
//! pose and the vehicle model.

use anyhow::{Result, bail};
use flightloop::sim_record::SimSetup;
use sim::Pose;

/// Which simulated flight (sim).
#[derive(clap::Args, Clone)]
pub struct SimArgs {
    /// Corridor family seed (sim).
    #[arg(long, default_value_t = 0)]
    pub corridor_family: u64,
    /// Corridor index in the family (sim; the default is one of the held-out test corridors).
    #[arg(long, default_value_t = 15)]
    pub corridor: u32,
    /// Seed of the wind gusts, turbulence and link jitter (sim).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Wind gust strength: standard deviation of the lateral gust velocity, m/s (sim).
    #[arg(long, default_value_t = 0.1)]
    pub wind: f64,
    /// Start position along the corridor, m (sim).
    #[arg(long, default_value_t = 1.0)]
    pub start_x: f64,
    /// Start lateral offset, m, > 0 left of the CBL (sim).
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    pub start_y: f64,
    /// Start yaw, degrees, > 0 turned left (sim).
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    pub start_yaw_deg: f64,
    /// Camera frame rate, frames per second (sim; recorded in `cbl.sim`, which a re-fly
    /// follows). With the modelled compute time (`--compute`) it sets the decision rate: the
    /// pilot takes the newest frame whenever it is free.
    #[arg(long, default_value_t = 30.0, value_name = "FPS")]
    pub camera_fps: f64,
    /// JPEG encoder of the camera frames (sim; recorded in `cbl.sim`, which a re-fly follows).
    #[arg(long, value_enum, default_value_t = JpegEncoderArg::LibjpegTurbo)]
    pub jpeg_encoder: JpegEncoderArg,
}

/// The JPEG encoder of simulated frames (sim).
#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum JpegEncoderArg {
    /// libjpeg-turbo, ≈ 5× faster (the default).
    LibjpegTurbo,
    /// The `image` crate's: every flight recorded before `cbl.sim` named its encoder.
    Image,
}

/// The vehicle response model (sim).
#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum VehicleModelArg {
    /// The AR.Drone: setpoints tilt the vehicle, drag sets the speed, all-zero hovers.
    Tilt,
    /// Setpoints are speeds (the first simulator's model).
    Velocity,
}

impl SimArgs {
    /// The simulation set-up, the start pose checked against the corridor.
    pub fn setup(&self, vehicle: VehicleModelArg, jpeg_quality: u8) -> Result<SimSetup> {
        let mut setup = SimSetup::new(self.corridor_family, self.corridor, jpeg_quality);
        let corridor = &setup.config.corridor;
        if self.start_y.abs() >= corridor.width_m / 2.0
            || self.start_x < 0.0
            || self.start_x >= corridor.length_m
        {
            bail!(
                "start x={} y={} is outside corridor {} ({:.2} m wide, {:.1} m long)",
                self.start_x,
                self.start_y,
                self.corridor,
                corridor.width_m,
                corridor.length_m
            );
        }
        if !(1.0..=240.0).contains(&self.camera_fps) {
            bail!(
                "--camera-fps {}: a frame rate from 1 to 240 is expected",
                self.camera_fps
            );
        }
        setup.config.fps = self.camera_fps;
        setup.jpeg_encoder = match self.jpeg_encoder {
            JpegEncoderArg::LibjpegTurbo => sim::JpegEncoder::LibjpegTurbo,
            JpegEncoderArg::Image => sim::JpegEncoder::Image,
        };
        setup.config.seed = self.seed;
        setup.config.vehicle.gust_sigma_mps = self.wind.max(0.0);
        setup.config.vehicle.model = match vehicle {
            VehicleModelArg::Tilt => sim::VehicleModel::Tilt,
            VehicleModelArg::Velocity => sim::VehicleModel::Velocity,
        };
        setup.config.start = Pose {
            x_m: self.start_x,
            y_m: self.start_y,
            yaw_rad: self.start_yaw_deg.to_radians(),
        };
        Ok(setup)
    }
}
