//! The `cbl.sim` record: what a simulated flight was made of, written so that a re-fly rebuilds
//! the same simulation bit for bit.

use flightlog::metadata::SimInfo;
use serde::{Deserialize, Serialize};
use sim::{Camera, CorridorFamily, JpegEncoder, LinkModel, Pose, SimConfig, VehicleParams};

/// A simulated flight's set-up: which corridor, and everything else the simulation needs.
#[derive(Debug, Clone, PartialEq)]
pub struct SimSetup {
    /// Corridor family seed.
    pub corridor_family: u64,
    /// Corridor index in the family.
    pub corridor_index: u32,
    /// The simulation (its corridor is `corridor_family` / `corridor_index`).
    pub config: SimConfig,
    /// JPEG quality of the frames.
    pub jpeg_quality: u8,
    /// The JPEG encoder of the frames.
    pub jpeg_encoder: JpegEncoder,
}

/// Everything of a [`SimConfig`] but the corridor, which is regenerated from family and index.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Params {
    corridor_seed: u64,
    camera: Camera,
    vehicle: VehicleParams,
    link: LinkModel,
    fps: f64,
    start: Pose,
    start_ns: u64,
    seed: u64,
    end_region_m: f64,
}

impl SimSetup {
    /// A set-up of corridor `index` of family `family` with the defaults of [`SimConfig::new`].
    pub fn new(family: u64, index: u32, jpeg_quality: u8) -> Self {
        let corridor = CorridorFamily { seed: family }.corridor(index);
        Self {
            corridor_family: family,
            corridor_index: index,
            config: SimConfig::new(corridor),
            jpeg_quality,
            jpeg_encoder: JpegEncoder::default(),
        }
    }

    /// One line for people: family, index, size.
    pub fn corridor_name(&self) -> String {
        let c = &self.config.corridor;
        format!(
            "family {} corridor {} (seed {}, {:.2} m wide, {:.1} m long)",
            self.corridor_family, self.corridor_index, c.seed, c.width_m, c.length_m
        )
    }

    /// The `cbl.sim` record.
    pub fn to_record(&self) -> SimInfo {
        let c = &self.config;
        let params = Params {
            corridor_seed: c.corridor.seed,
            camera: c.camera,
            vehicle: c.vehicle.clone(),
            link: c.link.clone(),
            fps: c.fps,
            start: c.start,
            start_ns: c.start_ns,
            seed: c.seed,
            end_region_m: c.end_region_m,
        };
        SimInfo {
            corridor_family: self.corridor_family.to_string(),
            corridor_index: self.corridor_index.to_string(),
            seed: c.seed.to_string(),
            wind_mps: c.vehicle.gust_sigma_mps.to_string(),
            start_x_m: c.start.x_m.to_string(),
            start_y_m: c.start.y_m.to_string(),
            start_yaw_rad: c.start.yaw_rad.to_string(),
            fps: c.fps.to_string(),
            jpeg_quality: self.jpeg_quality.to_string(),
            jpeg_encoder: self.jpeg_encoder.name().to_string(),
            config_toml: toml::to_string(&params).unwrap_or_default(),
            extra: Default::default(),
        }
    }

    /// Rebuilds the set-up from a `cbl.sim` record; the error says which field is unusable.
    pub fn from_record(info: &SimInfo) -> Result<Self, String> {
        let family: u64 = info.corridor_family.parse().map_err(|_| {
            format!(
                "cbl.sim: corridor_family {:?} is not a number",
                info.corridor_family
            )
        })?;
        let index: u32 = info.corridor_index.parse().map_err(|_| {
            format!(
                "cbl.sim: corridor_index {:?} is not a number",
                info.corridor_index
            )
        })?;
        let jpeg_quality: u8 = info
            .jpeg_quality
            .parse()
            .ok()
            .filter(|q| (1..=100).contains(q))
            .ok_or_else(|| {
                format!(
                    "cbl.sim: jpeg_quality {:?} is not in 1..=100",
                    info.jpeg_quality
                )
            })?;
        // Flights recorded before the record named the encoder were made with the `image` crate's.
        let jpeg_encoder = match info.jpeg_encoder.as_str() {
            "" => JpegEncoder::Image,
            name => JpegEncoder::from_name(name).ok_or_else(|| {
                format!(
                    "cbl.sim: jpeg_encoder {name:?} is not an encoder of this toolkit ({})",
                    JpegEncoder::ALL.map(JpegEncoder::name).join(", ")
                )
            })?,
        };
        let params: Params = toml::from_str(&info.config_toml)
            .map_err(|e| format!("cbl.sim: config_toml: {}", e.to_string().replace('\n', " ")))?;
        let corridor = CorridorFamily { seed: family }.corridor(index);
        if corridor.seed != params.corridor_seed {
            return Err(format!(
                "cbl.sim: corridor {index} of family {family} has seed {} here but {} in the flight (a different corridor generator)",
                corridor.seed, params.corridor_seed
            ));
        }
        Ok(Self {
            corridor_family: family,
            corridor_index: index,
            config: SimConfig {
                corridor,
                camera: params.camera,
                vehicle: params.vehicle,
                link: params.link,
                fps: params.fps,
                start: params.start,
                start_ns: params.start_ns,
                seed: params.seed,
                end_region_m: params.end_region_m,
            },
            jpeg_quality,
            jpeg_encoder,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_record_rebuilds_the_same_simulation_bit_for_bit() {
        let mut setup = SimSetup::new(0, 15, 85);
        setup.config.seed = 7;
        setup.config.vehicle.gust_sigma_mps = 0.1 + 0.2; // 0.30000000000000004
        setup.config.start = Pose {
            x_m: 1.0 / 3.0,
            y_m: -0.123456789012345,
            yaw_rad: (-8.0f64).to_radians(),
        };
        setup.config.link.frame_delay_mean_s = 1e-300;
        let back = SimSetup::from_record(&setup.to_record()).unwrap();
        assert_eq!(back, setup);
        assert_eq!(
            back.config.start.yaw_rad.to_bits(),
            setup.config.start.yaw_rad.to_bits()
        );
    }

    #[test]
    fn the_jpeg_encoder_is_recorded_and_a_record_without_one_means_the_image_crate() {
        let mut setup = SimSetup::new(0, 3, 90);
        assert_eq!(setup.jpeg_encoder, JpegEncoder::LibjpegTurbo);
        for encoder in JpegEncoder::ALL {
            setup.jpeg_encoder = encoder;
            let record = setup.to_record();
            assert_eq!(record.jpeg_encoder, encoder.name());
            assert_eq!(
                SimSetup::from_record(&record).unwrap().jpeg_encoder,
                encoder
            );
        }
        let mut old = setup.to_record();
        old.jpeg_encoder.clear();
        assert!(
            !old.to_map().contains_key("jpeg_encoder"),
            "written back as it was"
        );
        assert_eq!(
            SimSetup::from_record(&old).unwrap().jpeg_encoder,
            JpegEncoder::Image
        );
        old.jpeg_encoder = "libjpeg\u{1b}[31m".into();
        let error = SimSetup::from_record(&old).unwrap_err();
        assert!(
            error.contains("jpeg_encoder") && error.contains("image, libjpeg-turbo"),
            "{error}"
        );
    }

    #[test]
    fn a_foreign_corridor_generator_is_refused() {
        let mut info = SimSetup::new(0, 3, 90).to_record();
        info.config_toml = info
            .config_toml
            .replace("corridor_seed = ", "corridor_seed = 1");
        assert!(
            SimSetup::from_record(&info)
                .unwrap_err()
                .contains("corridor generator")
        );
    }
}
