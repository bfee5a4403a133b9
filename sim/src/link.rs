//! The radio link between the vehicle and the ground station: frames arrive late, in order.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

/// Delays of the link. The paper measured ≈0.21 s of image transmission delay over ROS.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct LinkModel {
    /// Mean delay from capture on the vehicle to arrival at the ground station, s.
    pub frame_delay_mean_s: f64,
    /// Standard deviation of that delay, s.
    pub frame_delay_jitter_s: f64,
    /// Delay from sending a command to the vehicle acting on it, s.
    pub command_delay_s: f64,
}

impl Default for LinkModel {
    fn default() -> Self {
        Self {
            frame_delay_mean_s: 0.21,
            frame_delay_jitter_s: 0.02,
            command_delay_s: 0.02,
        }
    }
}

/// A link with its own random stream; frames never overtake each other.
#[derive(Debug, Clone)]
pub struct Link {
    model: LinkModel,
    rng: ChaCha8Rng,
    last_arrival_ns: u64,
}

impl Link {
    /// A link drawing its jitter from `seed`.
    pub fn new(model: LinkModel, seed: u64) -> Self {
        Self {
            model,
            rng: ChaCha8Rng::seed_from_u64(seed),
            last_arrival_ns: 0,
        }
    }

    /// The model.
    pub fn model(&self) -> &LinkModel {
        &self.model
    }

    /// When a frame captured at `capture_ns` arrives at the ground station.
    pub fn frame_arrival_ns(&mut self, capture_ns: u64) -> u64 {
        let z: f64 = StandardNormal.sample(&mut self.rng);
        let delay_s =
            (self.model.frame_delay_mean_s + self.model.frame_delay_jitter_s * z).max(0.0);
        let arrival = capture_ns + (delay_s * 1e9).round() as u64;
        self.last_arrival_ns = arrival.max(self.last_arrival_ns);
        self.last_arrival_ns
    }

    /// When a command sent at `sent_ns` takes effect on the vehicle.
    pub fn command_effect_ns(&self, sent_ns: u64) -> u64 {
        sent_ns + (self.model.command_delay_s.max(0.0) * 1e9).round() as u64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn delays_have_the_configured_mean_and_keep_order() {
        let mut link = Link::new(LinkModel::default(), 3);
        let mut last = 0;
        let mut total = 0.0;
        let n = 2000;
        for k in 0..n {
            let capture = k * 33_333_333;
            let arrival = link.frame_arrival_ns(capture);
            assert!(arrival >= last && arrival >= capture);
            total += (arrival - capture) as f64 * 1e-9;
            last = arrival;
        }
        let mean = total / n as f64;
        assert!((mean - 0.21).abs() < 0.005, "{mean}");
    }
}
