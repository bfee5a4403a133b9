//! A closed-loop simulation: corridor, camera, vehicle and link on one virtual flight clock.

use std::collections::VecDeque;

use image::RgbImage;
use serde::{Deserialize, Serialize};

use crate::camera::{Camera, Labels, Pose};
use crate::corridor::Corridor;
use crate::link::{Link, LinkModel};
use crate::render::Renderer;
use crate::vehicle::{Contact, Setpoint, Vehicle, VehicleParams, VehicleState};

/// Start of the virtual flight clock: 2020-01-01T00:00:00Z, in nanoseconds.
pub const SIM_EPOCH_NS: u64 = 1_577_836_800_000_000_000;

/// Everything a simulated flight is made of.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SimConfig {
    /// The corridor.
    pub corridor: Corridor,
    /// The camera.
    pub camera: Camera,
    /// The vehicle.
    pub vehicle: VehicleParams,
    /// The link.
    pub link: LinkModel,
    /// Camera frame rate.
    pub fps: f64,
    /// Where the vehicle starts.
    pub start: Pose,
    /// Flight clock at the start, ns.
    pub start_ns: u64,
    /// Seed of the disturbances and the link jitter.
    pub seed: u64,
    /// Depth of the end region before the front wall, m.
    pub end_region_m: f64,
}

impl SimConfig {
    /// Defaults for `corridor`: 30 fps, start on the CBL 1 m in, seed 0.
    pub fn new(corridor: Corridor) -> Self {
        Self {
            corridor,
            camera: Camera::default(),
            vehicle: VehicleParams::default(),
            link: LinkModel::default(),
            fps: 30.0,
            start: Pose {
                x_m: 1.0,
                y_m: 0.0,
                yaw_rad: 0.0,
            },
            start_ns: SIM_EPOCH_NS,
            seed: 0,
            end_region_m: 1.5,
        }
    }
}

/// The exact state when a frame was captured.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Truth {
    /// The vehicle.
    pub state: VehicleState,
    /// θ and d of its pose (none when it faces backwards).
    pub labels: Option<Labels>,
    /// Wall contact at that moment.
    pub contact: Contact,
}

/// One camera frame as the ground station gets it.
#[derive(Debug, Clone)]
pub struct SimFrame {
    /// Frame number from 0.
    pub seq: u64,
    /// Capture time on the vehicle, ns.
    pub capture_ns: u64,
    /// Arrival at the ground station, ns.
    pub arrival_ns: u64,
    /// The image.
    pub image: RgbImage,
    /// Ground truth at capture.
    pub truth: Truth,
}

enum Order {
    Fly(Setpoint),
    Land,
}

/// A running simulation. It never reads the wall clock: time moves only when asked.
pub struct Simulation {
    config: SimConfig,
    renderer: std::sync::Arc<Renderer>,
    vehicle: Vehicle,
    link: Link,
    next_seq: u64,
    /// Commands waiting to take effect, by effect time.
    pending: VecDeque<(u64, Order)>,
}

impl Simulation {
    /// A simulation at its start.
    pub fn new(config: SimConfig) -> Self {
        let renderer = std::sync::Arc::new(Renderer::new(&config.corridor));
        let vehicle = Vehicle::new(
            config.vehicle.clone(),
            config.start,
            config.start_ns,
            config.seed.wrapping_mul(2).wrapping_add(1),
        );
        let link = Link::new(
            config.link.clone(),
            config.seed.wrapping_mul(2).wrapping_add(2),
        );
        Self {
            config,
            renderer,
            vehicle,
            link,
            next_seq: 0,
            pending: VecDeque::new(),
        }
    }

    /// The configuration.
    pub fn config(&self) -> &SimConfig {
        &self.config
    }

    /// The vehicle.
    pub fn vehicle(&self) -> &Vehicle {
        &self.vehicle
    }

    /// Capture time of frame `seq`.
    pub fn capture_ns(&self, seq: u64) -> u64 {
        self.config.start_ns + (seq as f64 * 1e9 / self.config.fps).round() as u64
    }

    /// Capture time of the next frame.
    pub fn next_capture_ns(&self) -> u64 {
        self.capture_ns(self.next_seq)
    }

    fn schedule(&mut self, sent_ns: u64, order: Order) {
        let at = self.link.command_effect_ns(sent_ns);
        let index = self.pending.partition_point(|(t, _)| *t <= at);
        self.pending.insert(index, (at, order));
    }

    /// A command sent from the ground station at `sent_ns`; it takes effect after the link's
    /// command delay.
    pub fn send_command(&mut self, sent_ns: u64, setpoint: Setpoint) {
        self.schedule(sent_ns, Order::Fly(setpoint));
    }

    /// A land order sent at `sent_ns`.
    pub fn send_land(&mut self, sent_ns: u64) {
        self.schedule(sent_ns, Order::Land);
    }

    /// Integrates up to `t_ns`, applying due commands on the way.
    pub fn advance_to(&mut self, t_ns: u64) {
        while let Some((at, _)) = self.pending.front() {
            if *at > t_ns {
                break;
            }
            let Some((at, order)) = self.pending.pop_front() else {
                break;
            };
            self.vehicle.advance_to(at);
            match order {
                Order::Fly(setpoint) => self.vehicle.command(setpoint),
                Order::Land => self.vehicle.land(),
            }
        }
        self.vehicle.advance_to(t_ns);
    }

    /// Wall contact now.
    pub fn contact(&self) -> Contact {
        self.vehicle
            .contact(&self.config.corridor, self.config.end_region_m)
    }

    /// The ground truth now.
    pub fn truth(&self) -> Truth {
        let state = *self.vehicle.state();
        Truth {
            labels: self.config.camera.labels(&state.pose),
            contact: self.contact(),
            state,
        }
    }

    /// Advances to the next capture time and renders the frame.
    pub fn capture(&mut self) -> SimFrame {
        let (seq, capture_ns, arrival_ns, truth) = self.capture_unrendered();
        let image = self.render(&truth.state.pose, seq);
        SimFrame {
            seq,
            capture_ns,
            arrival_ns,
            image,
            truth,
        }
    }

    /// Advances to the next capture time like [`Simulation::capture`] but does not render:
    /// frame number, capture and arrival times, truth. [`Simulation::render`] with the truth's
    /// pose and the frame number makes the same image later.
    pub fn capture_unrendered(&mut self) -> (u64, u64, u64, Truth) {
        let seq = self.next_seq;
        let capture_ns = self.capture_ns(seq);
        self.advance_to(capture_ns);
        self.next_seq += 1;
        let truth = self.truth();
        (
            seq,
            capture_ns,
            self.link.frame_arrival_ns(capture_ns),
            truth,
        )
    }

    /// The image of frame `seq` taken at `pose` (a pure function of both).
    pub fn render(&self, pose: &Pose, seq: u64) -> RgbImage {
        self.renderer.render(&self.config.camera, pose, seq)
    }

    /// The renderer, to render frames on another thread: `renderer.render(&config.camera,
    /// pose, seq)` is [`Simulation::render`].
    pub fn renderer(&self) -> std::sync::Arc<Renderer> {
        self.renderer.clone()
    }

    /// The earliest a command sent at `sent_ns` takes effect: frames captured before then
    /// cannot depend on it, so they may be captured before it is sent.
    pub fn command_effect_ns(&self, sent_ns: u64) -> u64 {
        self.link.command_effect_ns(sent_ns)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fly(seed: u64) -> Vec<(u64, u64, Vec<u8>)> {
        let mut config = SimConfig::new(Corridor::generate(11));
        config.seed = seed;
        let mut sim = Simulation::new(config);
        (0..40)
            .map(|k| {
                let frame = sim.capture();
                let roll = if k % 20 < 10 { 0.4 } else { -0.4 };
                sim.send_command(
                    frame.arrival_ns + 80_000_000,
                    Setpoint {
                        pitch: 0.5,
                        roll,
                        yaw: 0.0,
                    },
                );
                (frame.capture_ns, frame.arrival_ns, frame.image.into_raw())
            })
            .collect()
    }

    #[test]
    fn same_seed_same_frames_and_times() {
        assert_eq!(fly(4), fly(4));
        assert_ne!(fly(4), fly(5));
    }

    #[test]
    fn commands_take_effect_after_their_delay() {
        let mut config = SimConfig::new(Corridor::generate(2));
        config.vehicle.gust_sigma_mps = 0.0;
        config.vehicle.turbulence_sigma_mps = 0.0;
        config.vehicle.turbulence_yaw_sigma_radps = 0.0;
        let mut sim = Simulation::new(config);
        let t0 = sim.next_capture_ns();
        sim.send_command(
            t0 + 500_000_000,
            Setpoint {
                pitch: 1.0,
                roll: 0.0,
                yaw: 0.0,
            },
        );
        sim.advance_to(t0 + 500_000_000);
        assert_eq!(sim.vehicle().state().forward_mps, 0.0);
        sim.advance_to(t0 + 600_000_000);
        assert!(sim.vehicle().state().forward_mps > 0.0);
        sim.send_land(t0 + 700_000_000);
        sim.advance_to(t0 + 2_000_000_000);
        assert!(sim.vehicle().state().landed);
        let x = sim.vehicle().state().pose.x_m;
        sim.advance_to(t0 + 3_000_000_000);
        assert_eq!(sim.vehicle().state().pose.x_m, x);
    }
}
