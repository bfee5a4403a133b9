//! AR.Drone-like vehicle response to [pitch, roll, yaw] setpoints, with wind gusts and rotor
//! turbulence, integrated in fixed sub-steps so the same seed and commands give the same
//! trajectory bit for bit.
//!
//! Two response models ([`VehicleModel`]):
//!
//! - [`VehicleModel::Tilt`] (the default): what the AR.Drone does with `cmd_vel`. Pitch and roll
//!   setpoints in [−1, 1] are fractions of the maximum tilt (`euler_angle_max`); the attitude
//!   follows with a fast first-order lag and the horizontal velocity follows the tilt through
//!   drag, `v̇ = c₁ (c₂ sin φ + w − v)` with the constants identified for the AR.Drone 2.0 by
//!   tum_ardrone (c₁ = 0.58 s⁻¹, c₂ = 17.8 m/s), where `w` is the air's velocity (the gust): the
//!   vehicle coasts for seconds after a command ends. All setpoints zero is the AR.Drone's
//!   auto-hover, which brakes to a stop over the ground (optical-flow velocity hold).
//! - [`VehicleModel::Velocity`]: the first simulator's model, kept so that flights recorded
//!   with it re-fly bit for bit (a `cbl.sim` record without `model` means this one). Each
//!   setpoint asks for a fraction of a speed limit and the body velocity approaches it with a
//!   first-order lag; gusts add to the ground velocity directly.
//!
//! Wind gusts are an Ornstein–Uhlenbeck process on the air's velocity across the corridor;
//! rotor turbulence a faster one on the body velocities and yaw rate. The yaw rate is a
//! first-order lag toward a fraction of the yaw-rate limit in both models.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::camera::Pose;
use crate::corridor::Corridor;

/// How setpoints move the vehicle (see the module documentation).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum VehicleModel {
    /// Setpoints are fractions of the maximum tilt; velocity follows through drag; all zero
    /// hovers (the AR.Drone).
    #[default]
    Tilt,
    /// Setpoints are fractions of a speed limit, reached with a first-order lag (the first
    /// simulator's model).
    Velocity,
}

fn legacy_model() -> VehicleModel {
    VehicleModel::Velocity
}

/// Vehicle parameters. Defaults follow the AR.Drone 2.0 indoors (hull on).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct VehicleParams {
    /// The response model. A record without this key was made with
    /// [`VehicleModel::Velocity`], the only model then.
    #[serde(default = "legacy_model")]
    pub model: VehicleModel,
    /// Tilt at pitch or roll = 1 (`euler_angle_max`), rad (tilt model).
    pub max_tilt_rad: f64,
    /// Time constant of the attitude response, s (tilt model).
    pub tilt_tau_s: f64,
    /// Drag rate c₁: the velocity relaxes toward c₂ sin(tilt) + wind at this rate, 1/s (tilt
    /// model).
    pub drag_per_s: f64,
    /// Velocity per unit sin(tilt) at equilibrium, c₂, m/s (tilt model).
    pub tilt_speed_mps: f64,
    /// Time constant of the auto-hover brake when every setpoint is zero, s (tilt model).
    pub hover_tau_s: f64,
    /// Forward speed at pitch = 1, m/s (velocity model).
    pub max_forward_mps: f64,
    /// Leftward speed at roll = 1, m/s (velocity model).
    pub max_lateral_mps: f64,
    /// Counter-clockwise yaw rate at yaw = 1, rad/s.
    pub max_yaw_rate_radps: f64,
    /// Time constant of the velocity response, s (velocity model).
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
            model: VehicleModel::Tilt,
            max_tilt_rad: 0.25,
            tilt_tau_s: 0.1,
            drag_per_s: 0.58,
            tilt_speed_mps: 17.8,
            hover_tau_s: 0.5,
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
    /// Pitch tilt, rad, > 0 nose down (forward); tilt model only.
    pub pitch_rad: f64,
    /// Roll tilt, rad, > 0 toward the left; tilt model only.
    pub roll_rad: f64,
    /// Whether the velocities are over the ground (tilt model) or through the air with the
    /// gust on top (velocity model).
    pub ground_velocity: bool,
    /// Whether the vehicle has landed (it then stays put).
    pub landed: bool,
}

impl VehicleState {
    /// Velocity over the ground in the corridor frame (x, y), m/s, including the gust.
    pub fn velocity_mps(&self) -> (f64, f64) {
        let (sin, cos) = libm::sincos(self.pose.yaw_rad);
        let gust = if self.ground_velocity {
            0.0
        } else {
            self.gust_mps
        };
        (
            self.forward_mps * cos - self.lateral_mps * sin,
            self.forward_mps * sin + self.lateral_mps * cos + gust,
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
        let ground_velocity = params.model == VehicleModel::Tilt;
        Self {
            params,
            state: VehicleState {
                t_ns,
                pose: start,
                ground_velocity,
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
        self.state.pitch_rad = 0.0;
        self.state.roll_rad = 0.0;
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
        match self.params.model {
            VehicleModel::Velocity => self.substep_velocity(dt),
            VehicleModel::Tilt => self.substep_tilt(dt),
        }
    }

    /// Wind gust and rotor turbulence, one step on.
    fn disturb(&mut self, dt: f64) {
        let p = &self.params;
        let (gust_sigma, gust_tau) = (p.gust_sigma_mps, p.gust_tau_s);
        let (turb, turb_yaw, turb_tau) = (
            p.turbulence_sigma_mps,
            p.turbulence_yaw_sigma_radps,
            p.turbulence_tau_s,
        );
        let gust = self.state.gust_mps;
        self.state.gust_mps = self.ou(gust, gust_sigma, gust_tau, dt);
        let t = self.turbulence;
        self.turbulence = [
            self.ou(t[0], turb, turb_tau, dt),
            self.ou(t[1], turb, turb_tau, dt),
            self.ou(t[2], turb_yaw, turb_tau, dt),
        ];
    }

    fn substep_tilt(&mut self, dt: f64) {
        let p = &self.params;
        let tilt = 1.0 - libm::exp(-dt / p.tilt_tau_s);
        let drag = 1.0 - libm::exp(-dt * p.drag_per_s);
        let hover = 1.0 - libm::exp(-dt / p.hover_tau_s);
        let yaw = 1.0 - libm::exp(-dt / p.yaw_tau_s);
        let sp = self.setpoint;
        let hovering = sp.pitch == 0.0 && sp.roll == 0.0 && sp.yaw == 0.0;
        let s = &mut self.state;
        s.pitch_rad += (sp.pitch * p.max_tilt_rad - s.pitch_rad) * tilt;
        s.roll_rad += (sp.roll * p.max_tilt_rad - s.roll_rad) * tilt;
        s.yaw_rate_radps += (sp.yaw * p.max_yaw_rate_radps - s.yaw_rate_radps) * yaw;
        if hovering {
            // Auto-hover: the AR.Drone's own loop holds zero velocity over the ground.
            s.forward_mps -= s.forward_mps * hover;
            s.lateral_mps -= s.lateral_mps * hover;
        } else {
            // The air moves across the corridor at the gust velocity; in the body frame:
            let (sin, cos) = libm::sincos(s.pose.yaw_rad);
            let (air_forward, air_lateral) = (s.gust_mps * sin, s.gust_mps * cos);
            let forward_eq = p.tilt_speed_mps * libm::sin(s.pitch_rad) + air_forward;
            let lateral_eq = p.tilt_speed_mps * libm::sin(s.roll_rad) + air_lateral;
            s.forward_mps += (forward_eq - s.forward_mps) * drag;
            s.lateral_mps += (lateral_eq - s.lateral_mps) * drag;
        }
        self.disturb(dt);
        let s = &mut self.state;
        let (sin, cos) = libm::sincos(s.pose.yaw_rad);
        let forward = s.forward_mps + self.turbulence[0];
        let lateral = s.lateral_mps + self.turbulence[1];
        s.pose.x_m += (forward * cos - lateral * sin) * dt;
        s.pose.y_m += (forward * sin + lateral * cos) * dt;
        s.pose.yaw_rad += (s.yaw_rate_radps + self.turbulence[2]) * dt;
    }

    fn substep_velocity(&mut self, dt: f64) {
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

    fn still_air_velocity_model() -> VehicleParams {
        VehicleParams {
            model: VehicleModel::Velocity,
            ..still_air()
        }
    }

    #[test]
    fn tilt_model_reaches_the_drag_limited_speed_and_coasts() {
        let p = still_air();
        let mut v = Vehicle::new(p.clone(), Pose::default(), 0, 1);
        v.command(Setpoint {
            pitch: 0.3,
            roll: 0.0,
            yaw: 0.0,
        });
        v.advance_to(20_000_000_000);
        let terminal = p.tilt_speed_mps * (0.3 * p.max_tilt_rad).sin();
        assert!((v.state().forward_mps - terminal).abs() < 1e-3, "{v:?}");
        assert!((1.2..1.4).contains(&terminal), "{terminal}");
        // A yaw command is not all-zero: no hover, the vehicle coasts on drag alone.
        v.command(Setpoint {
            pitch: 0.0,
            roll: 0.0,
            yaw: 0.1,
        });
        v.advance_to(21_000_000_000);
        let after_1s = v.state().forward_mps / terminal;
        assert!(
            (0.5..0.6).contains(&after_1s),
            "drag alone keeps e^-0.58 ≈ 56 % after 1 s: {after_1s}"
        );
        // All zero: auto-hover brakes within a second or two.
        v.command(Setpoint::default());
        v.advance_to(23_000_000_000);
        assert!(v.state().forward_mps.abs() < 0.02 * terminal, "{v:?}");
    }

    #[test]
    fn tilt_model_drifts_with_the_air_unless_hovering() {
        let mut p = still_air();
        // A steady wind for the length of the test: the gust decorrelates over 30 years.
        p.gust_tau_s = 1e9;
        p.gust_sigma_mps = 0.2;
        let mut v = Vehicle::new(p, Pose::default(), 0, 1);
        v.state.gust_mps = 0.2;
        v.command(Setpoint {
            pitch: 0.2,
            roll: 0.0,
            yaw: 0.0,
        });
        v.advance_to(15_000_000_000);
        let (_, vy) = v.state().velocity_mps();
        assert!((vy - 0.2).abs() < 1e-3, "drifts at the wind speed: {vy}");
        v.command(Setpoint::default());
        v.advance_to(20_000_000_000);
        let (vx, vy) = v.state().velocity_mps();
        assert!(vx.abs() < 1e-3 && vy.abs() < 1e-3, "hover holds: {vx} {vy}");
    }

    #[test]
    fn a_record_without_model_is_the_velocity_model() {
        let old: VehicleParams = toml::from_str("max_forward_mps = 1.0").unwrap();
        assert_eq!(old.model, VehicleModel::Velocity);
        assert_eq!(VehicleParams::default().model, VehicleModel::Tilt);
        let new: VehicleParams =
            toml::from_str(&toml::to_string(&VehicleParams::default()).unwrap()).unwrap();
        assert_eq!(new, VehicleParams::default());
    }

    #[test]
    fn first_order_lag_toward_the_speed_limit() {
        let still_air = still_air_velocity_model;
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
