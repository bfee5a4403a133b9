//! AR.Drone-like vehicle response to [pitch, roll, yaw] setpoints, with wind gusts and rotor
//! turbulence, integrated in fixed sub-steps so the same seed and commands give the same
//! trajectory bit for bit.
//!
//! Each setpoint in [−1, 1] asks for a fraction of a speed limit (forward speed, leftward speed,
//! counter-clockwise yaw rate, all in the body frame); the vehicle approaches it with a
//! first-order lag, as the AR.Drone's own attitude and velocity loops do. Wind gusts are an
//! Ornstein–Uhlenbeck process on the lateral velocity in the corridor frame; rotor turbulence a
//! faster one on the body velocities and yaw rate.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::camera::Pose;
use crate::corridor::Corridor;

/// Vehicle parameters. Defaults follow the AR.Drone 2.0 indoors (hull on).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct VehicleParams {
    /// Forward speed at pitch = 1, m/s.
    pub max_forward_mps: f64,
    /// Leftward speed at roll = 1, m/s.
    pub max_lateral_mps: f64,
    /// Counter-clockwise yaw rate at yaw = 1, rad/s.
    pub max_yaw_rate_radps: f64,
    /// Time constant of the velocity response, s.
    pub velocity_tau_s: f64,
    /// Time constant of the yaw-rate response, s.
    pub yaw_tau_s: f64,
    /// Half the vehicle's width with hull: closer than this to a wall is a crash, m.
    pub radius_m: f64,
    /// Stationary standard deviation of the lateral wind gust velocity, m/s (0: no wind).
    pub gust_sigma_mps: f64,
    /// Correlation time of gusts, s.
    pub gust_tau_s: f64,
    /// Standard deviation of rotor turbulence on the body velocities, m/s.
    pub turbulence_sigma_mps: f64,
    /// Standard deviation of rotor turbulence on the yaw rate, rad/s.
    pub turbulence_yaw_sigma_radps: f64,
    /// Correlation time of turbulence, s.
    pub turbulence_tau_s: f64,
    /// Integration step, s.
    pub substep_s: f64,
}

impl Default for VehicleParams {
    fn default() -> Self {
        Self {
            max_forward_mps: 1.0,
            max_lateral_mps: 0.6,
            max_yaw_rate_radps: 0.6,
            velocity_tau_s: 0.35,
            yaw_tau_s: 0.2,
            radius_m: 0.3,
            gust_sigma_mps: 0.1,
            gust_tau_s: 2.0,
            turbulence_sigma_mps: 0.03,
            turbulence_yaw_sigma_radps: 0.02,
            turbulence_tau_s: 0.2,
            substep_s: 1.0 / 240.0,
        }
    }
}

/// Setpoints in [−1, 1]: pitch + forward, roll + left, yaw + counter-clockwise.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Setpoint {
    /// Forward.
    pub pitch: f64,
    /// Leftward.
    pub roll: f64,
    /// Counter-clockwise.
    pub yaw: f64,
}

impl Setpoint {
    /// Clamped to [−1, 1]; a non-finite component becomes 0.
    pub fn sanitized(self) -> Self {
        let clean = |v: f64| {
            if v.is_finite() {
                v.clamp(-1.0, 1.0)
            } else {
                0.0
            }
        };
        Self {
            pitch: clean(self.pitch),
            roll: clean(self.roll),
            yaw: clean(self.yaw),
        }
    }
}

/// The vehicle's full state.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct VehicleState {
    /// Time on the flight clock, ns.
    pub t_ns: u64,
    /// Camera pose.
    pub pose: Pose,
    /// Forward speed in the body frame, m/s.
    pub forward_mps: f64,
    /// Leftward speed in the body frame, m/s.
    pub lateral_mps: f64,
    /// Yaw rate, rad/s.
    pub yaw_rate_radps: f64,
    /// Wind gust velocity along the corridor's y, m/s.
    pub gust_mps: f64,
    /// Whether the vehicle has landed (it then stays put).
    pub landed: bool,
}

impl VehicleState {
    /// Velocity in the corridor frame (x, y), m/s, including the gust.
    pub fn velocity_mps(&self) -> (f64, f64) {
        let (sin, cos) = libm::sincos(self.pose.yaw_rad);
        (
            self.forward_mps * cos - self.lateral_mps * sin,
            self.forward_mps * sin + self.lateral_mps * cos + self.gust_mps,
        )
    }
}

/// Where the vehicle is relative to the corridor's walls.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Contact {
    /// Clear of every wall.
    Clear,
    /// Touched the left wall.
    LeftWall,
    /// Touched the right wall.
    RightWall,
    /// Touched the front (end) wall.
    FrontWall,
    /// Inside the end region before the front wall: the corridor is done.
    EndRegion,
}

/// A simulated vehicle.
#[derive(Debug, Clone)]
pub struct Vehicle {
    params: VehicleParams,
    state: VehicleState,
    setpoint: Setpoint,
    turbulence: [f64; 3],
    rng: ChaCha8Rng,
}

impl Vehicle {
    /// A vehicle hovering at `start` at time `t_ns`, disturbances drawn from `seed`.
    pub fn new(params: VehicleParams, start: Pose, t_ns: u64, seed: u64) -> Self {
        Self {
            params,
            state: VehicleState {
                t_ns,
                pose: start,
                ..VehicleState::default()
            },
            setpoint: Setpoint::default(),
            turbulence: [0.0; 3],
            rng: ChaCha8Rng::seed_from_u64(seed),
        }
    }

    /// The state now.
    pub fn state(&self) -> &VehicleState {
        &self.state
    }

    /// The parameters.
    pub fn params(&self) -> &VehicleParams {
        &self.params
    }

    /// The setpoint being flown.
    pub fn setpoint(&self) -> Setpoint {
        self.setpoint
    }

    /// Flies `setpoint` from now on (sanitised).
    pub fn command(&mut self, setpoint: Setpoint) {
        self.setpoint = setpoint.sanitized();
    }

    /// Lands: from now on the vehicle does not move.
    pub fn land(&mut self) {
        self.state.landed = true;
        self.state.forward_mps = 0.0;
        self.state.lateral_mps = 0.0;
        self.state.yaw_rate_radps = 0.0;
        self.state.gust_mps = 0.0;
    }

    /// Where the vehicle is relative to the walls; `end_region_m` is the depth of the end region
    /// before the front wall.
    pub fn contact(&self, corridor: &Corridor, end_region_m: f64) -> Contact {
        let pose = &self.state.pose;
        let half = corridor.width_m / 2.0 - self.params.radius_m;
        if pose.y_m >= half {
            Contact::LeftWall
        } else if pose.y_m <= -half {
            Contact::RightWall
        } else if pose.x_m >= corridor.length_m - self.params.radius_m {
            Contact::FrontWall
        } else if pose.x_m >= corridor.length_m - end_region_m {
            Contact::EndRegion
        } else {
            Contact::Clear
        }
    }

    /// Integrates up to `t_ns` (no-op for times already passed).
    pub fn advance_to(&mut self, t_ns: u64) {
        let step_ns = (self.params.substep_s * 1e9).round().max(1.0) as u64;
        while self.state.t_ns < t_ns {
            let dt_ns = step_ns.min(t_ns - self.state.t_ns);
            self.substep(dt_ns as f64 * 1e-9);
            self.state.t_ns += dt_ns;
        }
    }

    fn normal(&mut self) -> f64 {
        StandardNormal.sample(&mut self.rng)
    }

    /// One Ornstein–Uhlenbeck step of `value` with stationary deviation `sigma`.
    fn ou(&mut self, value: f64, sigma: f64, tau: f64, dt: f64) -> f64 {
        if sigma <= 0.0 || tau <= 0.0 {
            return 0.0;
        }
        let decay = libm::exp(-dt / tau);
        value * decay + sigma * libm::sqrt(1.0 - decay * decay) * self.normal()
    }

    fn substep(&mut self, dt: f64) {
        if self.state.landed {
            return;
        }
        let p = self.params.clone();
        let velocity = 1.0 - libm::exp(-dt / p.velocity_tau_s);
        let yaw = 1.0 - libm::exp(-dt / p.yaw_tau_s);
        let s = &mut self.state;
        s.forward_mps += (self.setpoint.pitch * p.max_forward_mps - s.forward_mps) * velocity;
        s.lateral_mps += (self.setpoint.roll * p.max_lateral_mps - s.lateral_mps) * velocity;
        s.yaw_rate_radps += (self.setpoint.yaw * p.max_yaw_rate_radps - s.yaw_rate_radps) * yaw;
        let gust = self.state.gust_mps;
        self.state.gust_mps = self.ou(gust, p.gust_sigma_mps, p.gust_tau_s, dt);
        let t = self.turbulence;
        self.turbulence = [
            self.ou(t[0], p.turbulence_sigma_mps, p.turbulence_tau_s, dt),
            self.ou(t[1], p.turbulence_sigma_mps, p.turbulence_tau_s, dt),
            self.ou(t[2], p.turbulence_yaw_sigma_radps, p.turbulence_tau_s, dt),
        ];
        let s = &mut self.state;
        let (sin, cos) = libm::sincos(s.pose.yaw_rad);
        let forward = s.forward_mps + self.turbulence[0];
        let lateral = s.lateral_mps + self.turbulence[1];
        s.pose.x_m += (forward * cos - lateral * sin) * dt;
        s.pose.y_m += (forward * sin + lateral * cos + s.gust_mps) * dt;
        s.pose.yaw_rad += (s.yaw_rate_radps + self.turbulence[2]) * dt;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn still_air() -> VehicleParams {
        VehicleParams {
            gust_sigma_mps: 0.0,
            turbulence_sigma_mps: 0.0,
            turbulence_yaw_sigma_radps: 0.0,
            ..VehicleParams::default()
        }
    }

    #[test]
    fn first_order_lag_toward_the_speed_limit() {
        let mut v = Vehicle::new(still_air(), Pose::default(), 0, 1);
        v.command(Setpoint {
            pitch: 1.0,
            roll: 0.0,
            yaw: 0.0,
        });
        v.advance_to(350_000_000); // one time constant
        let reached = v.state().forward_mps / still_air().max_forward_mps;
        assert!(
            (reached - (1.0 - (-1.0f64).exp())).abs() < 0.01,
            "{reached}"
        );
        v.advance_to(5_000_000_000);
        assert!((v.state().forward_mps - 1.0).abs() < 1e-6);
        assert!(v.state().pose.y_m.abs() < 1e-12 && v.state().pose.yaw_rad == 0.0);
    }

    #[test]
    fn signs_follow_rep_103() {
        let mut v = Vehicle::new(still_air(), Pose::default(), 0, 1);
        v.command(Setpoint {
            pitch: 0.0,
            roll: 1.0,
            yaw: 1.0,
        });
        v.advance_to(1_000_000_000);
        assert!(v.state().pose.y_m > 0.0, "roll + moves left");
        assert!(
            v.state().pose.yaw_rad > 0.0,
            "yaw + turns counter-clockwise"
        );
        let mut v = Vehicle::new(still_air(), Pose::default(), 0, 1);
        v.command(Setpoint {
            pitch: f64::NAN,
            roll: -3.0,
            yaw: 0.0,
        });
        assert_eq!(
            v.setpoint(),
            Setpoint {
                pitch: 0.0,
                roll: -1.0,
                yaw: 0.0
            }
        );
    }

    #[test]
    fn same_seed_same_trajectory_bit_for_bit() {
        let fly = |seed| {
            let mut v = Vehicle::new(VehicleParams::default(), Pose::default(), 0, seed);
            let mut trace = Vec::new();
            for k in 0..300u64 {
                v.command(Setpoint {
                    pitch: 0.5,
                    roll: if k % 40 < 20 { 0.3 } else { -0.3 },
                    yaw: 0.1,
                });
                v.advance_to(k * 33_333_333);
                let s = v.state();
                trace.push([s.pose.x_m, s.pose.y_m, s.pose.yaw_rad].map(f64::to_bits));
            }
            trace
        };
        assert_eq!(fly(5), fly(5));
        assert_ne!(fly(5), fly(6), "the seed drives the disturbances");
    }

    #[test]
    fn walls_and_end_region() {
        let corridor = Corridor::generate(1);
        let at = |x_m, y_m| {
            Vehicle::new(
                still_air(),
                Pose {
                    x_m,
                    y_m,
                    yaw_rad: 0.0,
                },
                0,
                0,
            )
            .contact(&corridor, 1.5)
        };
        let half = corridor.width_m / 2.0;
        assert_eq!(at(1.0, 0.0), Contact::Clear);
        assert_eq!(at(1.0, half - 0.1), Contact::LeftWall);
        assert_eq!(at(1.0, -half + 0.1), Contact::RightWall);
        assert_eq!(at(corridor.length_m - 1.0, 0.0), Contact::EndRegion);
        assert_eq!(at(corridor.length_m - 0.1, 0.0), Contact::FrontWall);
    }
}
