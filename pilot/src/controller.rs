//! Algorithm 1 of the paper as a pure state machine over (time, θ, d). It never reads a clock:
//! time is handed to it.
//!
//! ```text
//! if θ outside [θ_min, θ_max] (or not finite) continuously for ≥ land_after_s:  LAND
//! elif |θ − π/2| ≤ δ_θ:
//!     |d − 0.5| ≤ δ_d  → FORWARD
//!     d < 0.5 − δ_d    → YAW_LEFT
//!     otherwise        → YAW_RIGHT
//! elif θ < π/2 − δ_θ   → ROLL_RIGHT   (left of the CBL)
//! else                 → ROLL_LEFT
//! ```
//!
//! Where the paper is silent: a non-finite θ (or a non-finite d when d is needed) gives HOVER
//! while the land timer runs; LAND, once given, is kept. Beyond the paper and off by default:
//! hysteresis (narrower bands to become centred or aligned than to stay so) and a minimum dwell
//! time per action, both against the oscillation flight analysis counts; and setpoint shaping
//! ([`Shaping`]): θ judged where it will be after the loop's latency (extrapolated with its
//! smoothed rate), a roll setpoint proportional to the error, and pitch kept while correcting.

use std::f64::consts::FRAC_PI_2;

use flightlog::messages::Action;
use serde::{Deserialize, Serialize};

use crate::observer::{Observer, ObserverConfig};

/// Controller configuration, as in `samples/configs/paper.toml`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerConfig {
    /// δ_θ: |θ − 90°| within this is "centred", degrees.
    pub delta_theta_deg: f64,
    /// δ_d: |d − 0.5| within this is "aligned", image widths.
    pub delta_d: f64,
    /// θ below this is out of bounds, degrees.
    pub theta_min_deg: f64,
    /// θ above this is out of bounds, degrees.
    pub theta_max_deg: f64,
    /// Out of bounds continuously this long → LAND, seconds.
    pub land_after_s: f64,
    /// Pitch setpoint for FORWARD, in (0, 1].
    pub pitch_forward: f64,
    /// Roll setpoint magnitude for ROLL_LEFT / ROLL_RIGHT, in (0, 1].
    pub roll: f64,
    /// Yaw setpoint magnitude for YAW_LEFT / YAW_RIGHT, in (0, 1].
    pub yaw: f64,
    /// Run the distance model on every frame (both logged), not only when centred.
    pub always_run_distance: bool,
    /// Beyond the paper: hysteresis and dwell time.
    pub hysteresis: Hysteresis,
    /// Beyond the paper: setpoint shaping (lead, proportional roll, pitch while correcting).
    pub shaping: Shaping,
    /// Beyond the paper: θ judged from a lateral observer that knows the commands sent.
    pub observer: ObserverConfig,
    /// Beyond the paper: how the networks' outputs become the estimates. Not the controller's,
    /// but in its file so that a flight records it and replay and re-fly follow it. Written
    /// only when it differs from the default (the paper's: each frame's outputs as they are),
    /// so the records of flights without it stay as they were.
    #[serde(skip_serializing_if = "Estimates::is_default")]
    pub estimates: Estimates,
}

/// Beyond the paper, off by default: how the networks' outputs become θ and d.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Estimates {
    /// Mirror averaging: every network also reads the frame mirrored left-right, and the
    /// estimate is the mean of the two, the mirror's mapped back (θ → π − θ, d → 1 − d, the
    /// exact symmetry of the labels): the part of a network's error that is not symmetric
    /// averages out. Twice the inference per frame. NaN when either output is not finite.
    pub mirror_average: bool,
}

impl Estimates {
    /// The default: each frame's network outputs as they are.
    pub fn is_default(&self) -> bool {
        *self == Self::default()
    }
}

/// Beyond the paper, off by default: how the setpoints are shaped. The actions are still
/// Algorithm 1's; only which band θ is judged in and how hard each action pushes change.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Shaping {
    /// Use the values below.
    pub enabled: bool,
    /// Latency compensation: judge θ where it will be this many seconds after the frame,
    /// extrapolated with its smoothed rate of change (0: the frame's θ, as the paper), s.
    pub lead_s: f64,
    /// Time constant of the exponential smoothing of θ's rate of change, s.
    pub rate_smoothing_s: f64,
    /// θ smoothed over frames (0: the frame's θ, as before): the time constant, s, of Holt's
    /// double exponential smoothing — a level that follows θ and a trend (its rate, smoothed
    /// over `rate_smoothing_s`) that follows the level's change, each weighted by the time
    /// between frames, so the same motion gives the same judged θ at any frame rate. The lead
    /// extrapolates the level with the trend.
    pub theta_smoothing_s: f64,
    /// Proportional roll: the roll setpoint is this times |θ − 90°| (in degrees, after the
    /// lead), between `roll_min` and the configuration's `roll` (0: always `roll`).
    pub roll_per_deg: f64,
    /// The smallest roll setpoint of proportional roll.
    pub roll_min: f64,
    /// Pitch setpoint kept during ROLL_* and YAW_* (0: stop pitching, as the paper).
    pub pitch_while_correcting: f64,
    /// Brake after a roll: once a ROLL correction ends, HOVER (every setpoint zero — the
    /// AR.Drone's auto-hover, a velocity hold at zero over the floor; zero velocity for a
    /// velocity-commanded vehicle) for this long instead of FORWARD, so the sideways speed the
    /// correction built up is taken off before the CBL is overshot (0: off), s. A new
    /// correction ends the brake. Written only when set, so the records of flights without
    /// it stay as they were.
    #[serde(skip_serializing_if = "is_zero")]
    pub brake_s: f64,
}

fn is_zero(v: &f64) -> bool {
    *v == 0.0
}

impl Default for Shaping {
    fn default() -> Self {
        Self {
            enabled: false,
            lead_s: 0.0,
            rate_smoothing_s: 0.3,
            theta_smoothing_s: 0.0,
            roll_per_deg: 0.0,
            roll_min: 0.02,
            pitch_while_correcting: 0.0,
            brake_s: 0.0,
        }
    }
}

/// Beyond the paper, off by default.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Hysteresis {
    /// Use the narrower entry bands below.
    pub enabled: bool,
    /// Becoming centred needs |θ − 90°| within this (staying centred: `delta_theta_deg`).
    pub enter_delta_theta_deg: f64,
    /// Becoming aligned needs |d − 0.5| within this (staying aligned: `delta_d`).
    pub enter_delta_d: f64,
    /// An action is kept at least this long before another replaces it (LAND excepted), s.
    pub min_dwell_s: f64,
    /// No reversal within this long (0: off), s: once a ROLL (YAW) correction ends, the
    /// opposite one is held back for this long — the vehicle flies FORWARD meanwhile — unless
    /// θ is judged more than `reverse_override_deg` off 90°. A correction that would flip
    /// directly to the opposite one ends there instead.
    pub reverse_hold_s: f64,
    /// The error beyond which a reversal is never held back, degrees.
    pub reverse_override_deg: f64,
}

impl Default for Hysteresis {
    fn default() -> Self {
        Self {
            enabled: false,
            enter_delta_theta_deg: 3.0,
            enter_delta_d: 0.03,
            min_dwell_s: 0.0,
            reverse_hold_s: 0.0,
            reverse_override_deg: 10.0,
        }
    }
}

impl Default for ControllerConfig {
    fn default() -> Self {
        Self {
            delta_theta_deg: 5.0,
            delta_d: 0.05,
            theta_min_deg: 20.0,
            theta_max_deg: 160.0,
            land_after_s: 1.0,
            pitch_forward: 0.3,
            roll: 0.3,
            yaw: 0.3,
            always_run_distance: false,
            hysteresis: Hysteresis::default(),
            shaping: Shaping::default(),
            observer: ObserverConfig::default(),
            estimates: Estimates::default(),
        }
    }
}

impl ControllerConfig {
    /// Reads a TOML configuration (missing keys take the defaults, unknown keys are errors).
    pub fn from_toml(text: &str) -> Result<Self, String> {
        let config: Self = toml::from_str(text).map_err(|e| e.to_string().replace('\n', " "))?;
        config.validate()?;
        Ok(config)
    }

    /// Reads and checks a configuration file (TOML); the error names the file.
    pub fn from_file(path: &std::path::Path) -> Result<Self, String> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| format!("{}: cannot read: {e}", path.display()))?;
        Self::from_toml(&text).map_err(|e| format!("{}: {e}", path.display()))
    }

    /// The configuration as a TOML value with every table present (also those left out of
    /// [`Self::to_toml`] at their defaults).
    fn as_value(&self) -> Result<toml::Value, String> {
        let mut root = toml::Value::try_from(self.clone()).map_err(|e| e.to_string())?;
        if let Some(table) = root.as_table_mut() {
            if !table.contains_key("estimates") {
                let estimates =
                    toml::Value::try_from(self.estimates.clone()).map_err(|e| e.to_string())?;
                table.insert("estimates".into(), estimates);
            }
            if let Some(shaping) = table.get_mut("shaping").and_then(|v| v.as_table_mut()) {
                shaping
                    .entry("brake_s")
                    .or_insert(toml::Value::Float(self.shaping.brake_s));
            }
        }
        Ok(root)
    }

    /// The keys `--set` accepts, with dots for the hysteresis table (`hysteresis.min_dwell_s`).
    pub fn keys() -> Vec<String> {
        let mut keys = Vec::new();
        if let Ok(toml::Value::Table(table)) = Self::default().as_value() {
            for (key, value) in table {
                match value {
                    toml::Value::Table(inner) => {
                        keys.extend(inner.keys().map(|k| format!("{key}.{k}")));
                    }
                    _ => keys.push(key),
                }
            }
        }
        keys
    }

    /// This configuration with one value replaced: `key` as in the TOML file (dots into the
    /// hysteresis table), `value` parsed as that key's type. Unknown keys, values of the wrong
    /// type and configurations that fail [`Self::validate`] are errors.
    pub fn with_override(&self, key: &str, value: &str) -> Result<Self, String> {
        let unknown = || {
            format!(
                "unknown controller key {key:?} (known: {})",
                Self::keys().join(", ")
            )
        };
        let mut root = self.as_value()?;
        let mut slot = &mut root;
        for part in key.split('.') {
            slot = slot
                .as_table_mut()
                .and_then(|t| t.get_mut(part))
                .ok_or_else(unknown)?;
        }
        *slot = match slot {
            toml::Value::Float(_) => toml::Value::Float(
                value
                    .trim()
                    .parse::<f64>()
                    .map_err(|_| format!("{key} = {value:?}: a number is expected"))?,
            ),
            toml::Value::Boolean(_) => toml::Value::Boolean(
                value
                    .trim()
                    .parse::<bool>()
                    .map_err(|_| format!("{key} = {value:?}: true or false is expected"))?,
            ),
            _ => return Err(unknown()),
        };
        let config: Self = root
            .try_into()
            .map_err(|e: toml::de::Error| e.to_string().replace('\n', " "))?;
        config
            .validate()
            .map_err(|e| format!("{key} = {value}: {e}"))?;
        Ok(config)
    }

    /// The configuration as TOML (for the flight log's `cbl.pilot` record).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).unwrap_or_default()
    }

    /// Checks that the values make sense together.
    pub fn validate(&self) -> Result<(), String> {
        let finite = [
            self.delta_theta_deg,
            self.delta_d,
            self.theta_min_deg,
            self.theta_max_deg,
            self.land_after_s,
            self.pitch_forward,
            self.roll,
            self.yaw,
            self.hysteresis.enter_delta_theta_deg,
            self.hysteresis.enter_delta_d,
            self.hysteresis.min_dwell_s,
            self.hysteresis.reverse_hold_s,
            self.hysteresis.reverse_override_deg,
            self.shaping.lead_s,
            self.shaping.rate_smoothing_s,
            self.shaping.theta_smoothing_s,
            self.shaping.roll_per_deg,
            self.shaping.roll_min,
            self.shaping.pitch_while_correcting,
            self.shaping.brake_s,
        ];
        if finite.iter().any(|v| !v.is_finite()) {
            return Err("every controller value must be a finite number".into());
        }
        if !(0.0..90.0).contains(&self.delta_theta_deg) || !(0.0..0.5).contains(&self.delta_d) {
            return Err("delta_theta_deg must be in [0, 90) and delta_d in [0, 0.5)".into());
        }
        if !(0.0 <= self.theta_min_deg
            && self.theta_min_deg < self.theta_max_deg
            && self.theta_max_deg <= 180.0)
        {
            return Err("need 0 ≤ theta_min_deg < theta_max_deg ≤ 180".into());
        }
        if self.land_after_s < 0.0
            || self.hysteresis.min_dwell_s < 0.0
            || self.hysteresis.reverse_hold_s < 0.0
            || self.hysteresis.reverse_override_deg < 0.0
        {
            return Err(
                "land_after_s, min_dwell_s, reverse_hold_s and reverse_override_deg must not be negative"
                    .into(),
            );
        }
        for (name, v) in [
            ("pitch_forward", self.pitch_forward),
            ("roll", self.roll),
            ("yaw", self.yaw),
        ] {
            if !(0.0..=1.0).contains(&v) {
                return Err(format!("{name} = {v} is outside [0, 1]"));
            }
        }
        let sh = &self.shaping;
        if sh.lead_s < 0.0
            || sh.rate_smoothing_s < 0.0
            || sh.theta_smoothing_s < 0.0
            || sh.roll_per_deg < 0.0
            || sh.brake_s < 0.0
        {
            return Err(
                "shaping.lead_s, rate_smoothing_s, theta_smoothing_s, roll_per_deg and brake_s must not be negative"
                    .into(),
            );
        }
        for (name, v) in [
            ("shaping.roll_min", sh.roll_min),
            ("shaping.pitch_while_correcting", sh.pitch_while_correcting),
        ] {
            if !(0.0..=1.0).contains(&v) {
                return Err(format!("{name} = {v} is outside [0, 1]"));
            }
        }
        self.observer.validate()?;
        let h = &self.hysteresis;
        if h.enabled
            && (h.enter_delta_theta_deg > self.delta_theta_deg || h.enter_delta_d > self.delta_d)
        {
            return Err(
                "hysteresis entry bands must not be wider than delta_theta_deg / delta_d".into(),
            );
        }
        Ok(())
    }
}

/// What the controller decided for one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decision {
    /// The action.
    pub action: Action,
    /// Forward setpoint.
    pub pitch: f64,
    /// Leftward setpoint.
    pub roll: f64,
    /// Counter-clockwise setpoint.
    pub yaw: f64,
    /// The land timer: seconds θ has been out of bounds.
    pub out_of_bounds_s: f64,
}

/// The state machine.
#[derive(Debug, Clone)]
pub struct Controller {
    config: ControllerConfig,
    out_of_bounds_since_ns: Option<u64>,
    landed: bool,
    centred: bool,
    aligned: bool,
    current: Option<(Action, u64)>,
    /// The last ROLL and YAW correction that ended, and when (the reversal hold).
    ended: [Option<(Action, u64)>; 2],
    /// The last finite θ and when (shaping's rate estimate); with θ smoothing, the level.
    last_angle: Option<(u64, f64)>,
    /// Smoothed dθ/dt, rad/s.
    angle_rate: f64,
    /// θ as judged for the last decision (after the lead), rad.
    judged_angle: f64,
    /// The lateral observer (used when `observer.enabled`).
    observer: Observer,
    /// Until when the brake after a roll lasts (`shaping.brake_s`), ns.
    brake_until_ns: Option<u64>,
}

impl Controller {
    /// A controller at the start of a flight.
    pub fn new(config: ControllerConfig) -> Self {
        let config_observer = config.observer.clone();
        Self {
            config,
            out_of_bounds_since_ns: None,
            landed: false,
            centred: false,
            aligned: false,
            current: None,
            ended: [None, None],
            last_angle: None,
            angle_rate: 0.0,
            judged_angle: FRAC_PI_2,
            observer: Observer::new(config_observer),
            brake_until_ns: None,
        }
    }

    /// θ judged from the observer's predicted position `y` and velocity `v`, with shaping's lead
    /// on the velocity.
    fn observed_angle(&self, y: f64, v: f64) -> f64 {
        let lead = if self.config.shaping.enabled {
            self.config.shaping.lead_s
        } else {
            0.0
        };
        self.observer.angle_of(y + lead * v)
    }

    /// θ as shaping judges it at `t_ns`: extrapolated `lead_s` ahead with the smoothed rate
    /// (the frame's θ when shaping or the lead is off, or θ is not finite).
    fn judge(&mut self, t_ns: u64, angle_rad: f64) -> f64 {
        if self.config.observer.enabled && angle_rad.is_finite() {
            // Where the vehicle will be when this frame's command acts, with shaping's lead on
            // the observed velocity.
            let (y, v) = self.observer.observe(t_ns, angle_rad);
            return self.observed_angle(y, v);
        }
        let s = &self.config.shaping;
        if !s.enabled || !angle_rad.is_finite() {
            return angle_rad;
        }
        // libm, not the platform's exp: the same bits on every CPU (docs/DETERMINISM.md).
        let keep = |dt: f64, tau: f64| if tau > 0.0 { libm::exp(-dt / tau) } else { 0.0 };
        if s.theta_smoothing_s > 0.0 {
            // Holt: the level follows θ, the trend the level's change.
            let level = match self.last_angle {
                Some((t0, level)) if t_ns > t0 => {
                    let dt = (t_ns - t0) as f64 * 1e-9;
                    let predicted = level + self.angle_rate * dt;
                    let k = keep(dt, s.theta_smoothing_s);
                    let next = k * predicted + (1.0 - k) * angle_rad;
                    let r = keep(dt, s.rate_smoothing_s);
                    self.angle_rate = r * self.angle_rate + (1.0 - r) * (next - level) / dt;
                    next
                }
                Some((_, level)) => level,
                None => angle_rad,
            };
            self.last_angle = Some((t_ns, level));
            return level + s.lead_s * self.angle_rate;
        }
        if let Some((t0, a0)) = self.last_angle
            && t_ns > t0
        {
            let dt = (t_ns - t0) as f64 * 1e-9;
            let rate = (angle_rad - a0) / dt;
            let k = keep(dt, s.rate_smoothing_s);
            self.angle_rate = k * self.angle_rate + (1.0 - k) * rate;
        }
        self.last_angle = Some((t_ns, angle_rad));
        angle_rad + s.lead_s * self.angle_rate
    }

    /// Its configuration.
    pub fn config(&self) -> &ControllerConfig {
        &self.config
    }

    fn centred_band(&self, angle_rad: f64) -> bool {
        let band = if self.config.hysteresis.enabled && !self.centred {
            self.config.hysteresis.enter_delta_theta_deg
        } else {
            self.config.delta_theta_deg
        };
        (angle_rad - FRAC_PI_2).abs() <= band.to_radians()
    }

    fn aligned_band(&self, distance: f64) -> bool {
        let band = if self.config.hysteresis.enabled && !self.aligned {
            self.config.hysteresis.enter_delta_d
        } else {
            self.config.delta_d
        };
        (distance - 0.5).abs() <= band
    }

    /// Whether the distance model should run on a frame captured at `t_ns` whose angle is
    /// `angle_rad` (the paper runs it only when θ ≈ 90°; `always_run_distance` runs it always;
    /// with shaping, also when θ as `decide` will judge it is centred).
    pub fn wants_distance(&self, t_ns: u64, angle_rad: f64) -> bool {
        let s = &self.config.shaping;
        // With a lead, `decide` judges θ ahead; this estimate uses the rate before this frame.
        let ahead = angle_rad
            + if s.enabled {
                s.lead_s * self.angle_rate
            } else {
                0.0
            };
        // With the observer, this frame's judgement exactly as `decide` will make it: a
        // correction that ends on this frame finds its distance.
        let ahead = if self.config.observer.enabled && angle_rad.is_finite() {
            let (y, v) = self.observer.peek(t_ns, angle_rad);
            self.observed_angle(y, v)
        } else {
            ahead
        };
        self.config.always_run_distance
            || (angle_rad.is_finite()
                && !self.landed
                && (self.centred_band(angle_rad) || self.centred_band(ahead)))
    }

    /// Decides for a frame at `t_ns` with angle `angle_rad` and, when it was computed, distance.
    pub fn decide(&mut self, t_ns: u64, angle_rad: f64, distance: Option<f64>) -> Decision {
        let c = &self.config;
        let in_bounds = angle_rad.is_finite()
            && angle_rad >= c.theta_min_deg.to_radians()
            && angle_rad <= c.theta_max_deg.to_radians();
        if in_bounds {
            self.out_of_bounds_since_ns = None;
        } else if self.out_of_bounds_since_ns.is_none() {
            self.out_of_bounds_since_ns = Some(t_ns);
        }
        let out_of_bounds_s = self
            .out_of_bounds_since_ns
            .map(|since| t_ns.saturating_sub(since) as f64 * 1e-9)
            .unwrap_or(0.0);
        // Nanosecond timing: 1.0 s is 1_000_000_000 ns exactly, compared in integers.
        let land_after_ns = (c.land_after_s * 1e9).round() as u64;
        let timer_expired = self
            .out_of_bounds_since_ns
            .is_some_and(|since| t_ns.saturating_sub(since) >= land_after_ns);
        if self.landed || timer_expired {
            self.landed = true;
            return self.finish(Action::Land, t_ns, out_of_bounds_s);
        }
        // The land rule above sees the frame's θ; the bands below see it as shaping judges it.
        let angle_rad = self.judge(t_ns, angle_rad);
        self.judged_angle = angle_rad;
        let proposal = if !angle_rad.is_finite() {
            Action::Hover
        } else if self.centred_band(angle_rad) {
            self.centred = true;
            match distance.filter(|d| d.is_finite()) {
                // Shaping's lead judged θ centred where the raw θ was not, so the distance
                // model did not run: keep going if the vehicle was aligned.
                None if self.config.shaping.enabled && self.aligned => Action::Forward,
                None => Action::Hover,
                Some(d) if self.aligned_band(d) => {
                    self.aligned = true;
                    Action::Forward
                }
                Some(d) => {
                    self.aligned = false;
                    if d < 0.5 {
                        Action::YawLeft
                    } else {
                        Action::YawRight
                    }
                }
            }
        } else {
            self.centred = false;
            self.aligned = false;
            if angle_rad < FRAC_PI_2 {
                Action::RollRight
            } else {
                Action::RollLeft
            }
        };
        let proposal = self.hold_reversal(proposal, t_ns, angle_rad);
        let proposal = self.brake(proposal, t_ns);
        let action = match self.current {
            Some((current, since))
                if current != proposal
                    && t_ns.saturating_sub(since)
                        < (self.config.hysteresis.min_dwell_s * 1e9) as u64 =>
            {
                current
            }
            _ => proposal,
        };
        self.finish(action, t_ns, out_of_bounds_s)
    }

    /// `proposal`, or FORWARD where it would reverse a correction that ended less than
    /// `reverse_hold_s` ago (or is still going) while θ is judged within
    /// `reverse_override_deg` of 90°.
    fn hold_reversal(&self, proposal: Action, t_ns: u64, angle_rad: f64) -> Action {
        let h = &self.config.hysteresis;
        let Some((axis, opposite)) = correction_axis(proposal) else {
            return proposal;
        };
        if h.reverse_hold_s <= 0.0
            || (angle_rad - FRAC_PI_2).abs() > h.reverse_override_deg.to_radians()
        {
            return proposal;
        }
        let flipping = self.current.is_some_and(|(a, _)| a == opposite);
        let recent = self
            .ended
            .get(axis)
            .copied()
            .flatten()
            .is_some_and(|(a, at)| {
                a == opposite && t_ns.saturating_sub(at) < (h.reverse_hold_s * 1e9) as u64
            });
        if flipping || recent {
            Action::Forward
        } else {
            proposal
        }
    }

    /// The brake after a roll (`shaping.brake_s`): FORWARD becomes HOVER from the end of a
    /// ROLL correction until `brake_s` later; any other action ends the brake.
    fn brake(&mut self, proposal: Action, t_ns: u64) -> Action {
        let s = &self.config.shaping;
        if !s.enabled || s.brake_s <= 0.0 || proposal != Action::Forward {
            self.brake_until_ns = None;
            return proposal;
        }
        let rolling = matches!(
            self.current,
            Some((Action::RollLeft | Action::RollRight, _))
        );
        if rolling {
            self.brake_until_ns = Some(t_ns.saturating_add((s.brake_s * 1e9).round() as u64));
        }
        match self.brake_until_ns {
            Some(until) if t_ns < until => Action::Hover,
            _ => {
                self.brake_until_ns = None;
                proposal
            }
        }
    }

    fn finish(&mut self, action: Action, t_ns: u64, out_of_bounds_s: f64) -> Decision {
        if let Some((previous, _)) = self.current
            && previous != action
            && let Some((axis, _)) = correction_axis(previous)
            && let Some(slot) = self.ended.get_mut(axis)
        {
            *slot = Some((previous, t_ns));
        }
        if self.current.map(|(a, _)| a) != Some(action) {
            self.current = Some((action, t_ns));
        }
        let c = &self.config;
        let (along, roll) = if c.shaping.enabled {
            let s = &c.shaping;
            let roll = if s.roll_per_deg > 0.0 {
                let error_deg = (self.judged_angle - FRAC_PI_2).abs().to_degrees();
                (s.roll_per_deg * error_deg).clamp(s.roll_min.min(c.roll), c.roll)
            } else {
                c.roll
            };
            (s.pitch_while_correcting, roll)
        } else {
            (0.0, c.roll)
        };
        let (pitch, roll, yaw) = match action {
            Action::Forward => (c.pitch_forward, 0.0, 0.0),
            Action::YawLeft => (along, 0.0, c.yaw),
            Action::YawRight => (along, 0.0, -c.yaw),
            Action::RollLeft => (along, roll, 0.0),
            Action::RollRight => (along, -roll, 0.0),
            Action::Hover | Action::Land => (0.0, 0.0, 0.0),
        };
        if c.observer.enabled {
            self.observer.commanded(t_ns, roll);
        }
        Decision {
            action,
            pitch,
            roll,
            yaw,
            out_of_bounds_s,
        }
    }
}

/// The axis of a correction (0 roll, 1 yaw) and its opposite.
fn correction_axis(action: Action) -> Option<(usize, Action)> {
    match action {
        Action::RollLeft => Some((0, Action::RollRight)),
        Action::RollRight => Some((0, Action::RollLeft)),
        Action::YawLeft => Some((1, Action::YawRight)),
        Action::YawRight => Some((1, Action::YawLeft)),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const S: u64 = 1_000_000_000;

    fn deg(d: f64) -> f64 {
        d.to_radians()
    }

    fn paper() -> Controller {
        Controller::new(ControllerConfig::default())
    }

    #[test]
    fn overrides_by_key() {
        let c = ControllerConfig::default();
        let changed = c.with_override("delta_theta_deg", "3").unwrap();
        assert_eq!(changed.delta_theta_deg, 3.0);
        assert!(
            c.with_override("hysteresis.enabled", "true")
                .unwrap()
                .hysteresis
                .enabled
        );
        assert!(
            c.with_override("delta_theta", "3")
                .unwrap_err()
                .contains("unknown controller key")
        );
        assert!(
            c.with_override("hysteresis", "3")
                .unwrap_err()
                .contains("unknown")
        );
        assert!(
            c.with_override("roll", "fast")
                .unwrap_err()
                .contains("a number")
        );
        assert!(
            c.with_override("roll", "1.5")
                .unwrap_err()
                .contains("outside [0, 1]")
        );
        assert!(ControllerConfig::keys().contains(&"hysteresis.min_dwell_s".to_string()));
    }

    #[test]
    fn every_branch_of_algorithm_1() {
        let mut c = paper();
        let d = |c: &mut Controller, theta: f64, dist: Option<f64>| {
            c.decide(0, deg(theta), dist).action
        };
        assert_eq!(d(&mut c, 90.0, Some(0.5)), Action::Forward);
        assert_eq!(d(&mut c, 94.9, Some(0.549)), Action::Forward);
        assert_eq!(
            d(&mut c, 90.0, Some(0.40)),
            Action::YawLeft,
            "d < 0.5 − δ: turned right, yaw left"
        );
        assert_eq!(d(&mut c, 90.0, Some(0.60)), Action::YawRight);
        assert_eq!(
            d(&mut c, 80.0, None),
            Action::RollRight,
            "θ acute: left of the CBL, roll right"
        );
        assert_eq!(d(&mut c, 100.0, None), Action::RollLeft);
        assert_eq!(
            d(&mut c, 90.0, None),
            Action::Hover,
            "centred but no distance"
        );
        assert_eq!(d(&mut c, 90.0, Some(f64::NAN)), Action::Hover);
        assert_eq!(d(&mut c, f64::NAN, Some(0.5)), Action::Hover);
    }

    #[test]
    fn setpoints_follow_the_sign_conventions() {
        let mut c = paper();
        let forward = c.decide(0, deg(90.0), Some(0.5));
        assert_eq!((forward.pitch, forward.roll, forward.yaw), (0.3, 0.0, 0.0));
        let yaw_left = c.decide(0, deg(90.0), Some(0.3));
        assert!(yaw_left.yaw > 0.0, "yaw + is counter-clockwise");
        let roll_right = c.decide(0, deg(60.0), None);
        assert!(roll_right.roll < 0.0, "roll + is left");
        let roll_left = c.decide(0, deg(120.0), None);
        assert!(roll_left.roll > 0.0);
    }

    #[test]
    fn land_timer() {
        // Out of bounds for 0.99 s: no land.
        let mut c = paper();
        let mut last = Action::Hover;
        for k in 0..=99u64 {
            last = c.decide(k * S / 100, deg(10.0), None).action;
        }
        assert_ne!(last, Action::Land);
        assert_eq!(
            last,
            Action::RollRight,
            "θ finite out of bounds still steers"
        );
        // 1.0 s continuously: land.
        let land = c.decide(S, deg(10.0), None);
        assert_eq!(land.action, Action::Land);
        assert!((land.out_of_bounds_s - 1.0).abs() < 1e-12);
        // Once landed, it stays landed.
        assert_eq!(c.decide(2 * S, deg(90.0), Some(0.5)).action, Action::Land);

        // An in-bounds frame resets the timer.
        let mut c = paper();
        c.decide(0, deg(170.0), None);
        c.decide(S * 9 / 10, deg(170.0), None);
        assert_eq!(
            c.decide(S * 95 / 100, deg(90.0), Some(0.5)).action,
            Action::Forward
        );
        let again = c.decide(S * 105 / 100, deg(170.0), None);
        assert_eq!(again.action, Action::RollLeft);
        assert_eq!(again.out_of_bounds_s, 0.0);
        assert_ne!(
            c.decide(S * 204 / 100, deg(170.0), None).action,
            Action::Land
        );
        assert_eq!(
            c.decide(S * 205 / 100, deg(170.0), None).action,
            Action::Land
        );
    }

    #[test]
    fn nan_counts_as_out_of_bounds() {
        let mut c = paper();
        assert_eq!(c.decide(0, f64::NAN, None).action, Action::Hover);
        assert_eq!(c.decide(S / 2, f64::INFINITY, None).action, Action::Hover);
        assert_eq!(c.decide(S, f64::NAN, None).action, Action::Land);
    }

    #[test]
    fn distance_model_gating() {
        let c = paper();
        assert!(c.wants_distance(0, deg(90.0)));
        assert!(c.wants_distance(0, deg(94.99)));
        assert!(c.wants_distance(0, deg(85.01)));
        assert!(!c.wants_distance(0, deg(95.01)));
        assert!(!c.wants_distance(0, f64::NAN));
        let always = Controller::new(ControllerConfig {
            always_run_distance: true,
            ..ControllerConfig::default()
        });
        assert!(always.wants_distance(0, deg(40.0)));
    }

    /// With the observer (smooth.toml), the distance model runs on the frames `decide` judges
    /// centred: a correction that ends while the frame's own θ is still outside the
    /// band gets its distance, so no HOVER (all-zero setpoints, the AR.Drone's braking
    /// auto-hover) comes between a correction and FORWARD.
    #[test]
    fn the_observer_asks_for_the_distance_where_it_judges_centred() {
        let mut config =
            ControllerConfig::from_toml(include_str!("../../samples/configs/smooth.toml")).unwrap();
        assert!(config.observer.enabled);
        // Without the brake after a roll, whose HOVER is meant (tested on its own).
        config.shaping.brake_s = 0.0;
        let mut c = Controller::new(config);
        let (mut hovers, mut centred_outside_band) = (0, 0);
        for k in 0..400u64 {
            // 20 frames/s, θ swinging ±8° with a 3 s period: corrections start and end.
            let t_ns = k * 50_000_000;
            let theta = deg(90.0 + 8.0 * (k as f64 * 0.05 * std::f64::consts::TAU / 3.0).sin());
            let wants = c.wants_distance(t_ns, theta);
            let decision = c.decide(t_ns, theta, wants.then_some(0.5));
            hovers += usize::from(decision.action == Action::Hover);
            centred_outside_band +=
                usize::from(wants && (theta - FRAC_PI_2).abs() > 5f64.to_radians());
        }
        assert_eq!(hovers, 0);
        assert!(
            centred_outside_band > 0,
            "the case where the judgement leads the frame's θ"
        );
    }

    #[test]
    fn hysteresis_and_dwell() {
        let config = ControllerConfig {
            hysteresis: Hysteresis {
                enabled: true,
                enter_delta_theta_deg: 2.0,
                enter_delta_d: 0.02,
                min_dwell_s: 0.5,
                ..Hysteresis::default()
            },
            ..ControllerConfig::default()
        };
        let mut c = Controller::new(config.clone());
        // 4° off is inside δθ = 5° but outside the 2° entry band: not centred yet.
        assert!(!c.wants_distance(0, deg(94.0)));
        assert_eq!(c.decide(0, deg(94.0), None).action, Action::RollLeft);
        assert_eq!(c.decide(S, deg(91.0), Some(0.5)).action, Action::Forward);
        // Once centred, 4° off keeps it centred.
        assert!(c.wants_distance(0, deg(94.0)));
        assert_eq!(
            c.decide(2 * S, deg(94.0), Some(0.54)).action,
            Action::Forward
        );
        // Dwell: a new action within 0.5 s of the last change is held back.
        let t = 3 * S;
        assert_eq!(c.decide(t, deg(90.0), Some(0.3)).action, Action::YawLeft);
        assert_eq!(
            c.decide(t + S / 10, deg(70.0), None).action,
            Action::YawLeft
        );
        assert_eq!(
            c.decide(t + S * 6 / 10, deg(70.0), None).action,
            Action::RollRight
        );
        let mut plain = Controller::new(ControllerConfig::default());
        assert_eq!(
            plain.decide(0, deg(94.0), Some(0.54)).action,
            Action::Forward
        );
    }

    #[test]
    fn toml_round_trip_and_validation() {
        let text = std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../samples/configs/paper.toml"
        ))
        .unwrap();
        let config = ControllerConfig::from_toml(&text).unwrap();
        assert_eq!(
            config,
            ControllerConfig::default(),
            "paper.toml holds the defaults"
        );
        assert_eq!(
            ControllerConfig::from_toml(&config.to_toml()).unwrap(),
            config
        );
        assert!(ControllerConfig::from_toml("delta_d = 0.7").is_err());
        assert!(
            ControllerConfig::from_toml("speed = 3")
                .unwrap_err()
                .contains("speed")
        );
        assert!(ControllerConfig::from_toml("theta_min_deg = 120\ntheta_max_deg = 60").is_err());
    }

    #[test]
    fn a_reversal_is_held_back_unless_the_error_is_large() {
        let config = ControllerConfig {
            hysteresis: Hysteresis {
                reverse_hold_s: 1.0,
                reverse_override_deg: 12.0,
                ..Hysteresis::default()
            },
            ..ControllerConfig::default()
        };
        let mut c = Controller::new(config.clone());
        assert_eq!(c.decide(0, deg(80.0), None).action, Action::RollRight);
        // A direct flip to the other side ends the correction instead.
        let flip = c.decide(S / 10, deg(98.0), None);
        assert_eq!(
            (flip.action, flip.roll, flip.pitch),
            (Action::Forward, 0.0, 0.3)
        );
        assert_eq!(c.decide(S / 2, deg(98.0), None).action, Action::Forward);
        // The same side again is never held back.
        let mut same = Controller::new(config.clone());
        same.decide(0, deg(80.0), None);
        same.decide(S / 10, deg(90.0), Some(0.5));
        assert_eq!(
            same.decide(S / 5, deg(80.0), None).action,
            Action::RollRight
        );
        // After the hold, the opposite correction comes.
        assert_eq!(
            c.decide(S + S / 10 + 1, deg(98.0), None).action,
            Action::RollLeft
        );
        // A large error is corrected at once.
        let mut big = Controller::new(config);
        big.decide(0, deg(80.0), None);
        assert_eq!(
            big.decide(S / 10, deg(103.0), None).action,
            Action::RollLeft
        );
        // Off (the default): the paper's immediate reversal.
        let mut paper = paper();
        paper.decide(0, deg(80.0), None);
        assert_eq!(
            paper.decide(S / 10, deg(98.0), None).action,
            Action::RollLeft
        );
        assert!(ControllerConfig::from_toml("[hysteresis]\nreverse_hold_s = -1").is_err());
    }

    #[test]
    fn smoothed_theta_is_judged_the_same_at_any_frame_rate() {
        // The same swing of θ (±8° at a 3 s period) seen at 10, 20 and 30 frames/s: with θ
        // smoothed over 0.15 s and its trend over 0.3 s, θ as judged 0.4 s ahead agrees at the
        // instants the three share (every 0.1 s) once the filter has settled.
        let mut config = shaped(0.4, 0.0, 0.3);
        config.shaping.theta_smoothing_s = 0.15;
        config.shaping.rate_smoothing_s = 0.3;
        let swing = |t: f64| deg(90.0 + 8.0 * (std::f64::consts::TAU * t / 3.0).sin());
        let judged_at = |hz: u64| {
            let mut c = Controller::new(config.clone());
            let mut out = std::collections::BTreeMap::new();
            for k in 0..=6 * hz {
                let t_ns = k * S / hz;
                c.decide(t_ns, swing(t_ns as f64 * 1e-9), Some(0.5));
                if (t_ns / 1_000_000).is_multiple_of(100) {
                    out.insert(t_ns / 1_000_000, c.judged_angle.to_degrees());
                }
            }
            out
        };
        let (ten, twenty, thirty) = (judged_at(10), judged_at(20), judged_at(30));
        let mut compared = 0;
        for (ms, a) in ten.iter().filter(|(ms, _)| **ms >= 2_000) {
            for other in [&twenty, &thirty] {
                let b = other[ms];
                assert!((a - b).abs() < 0.5, "{ms} ms: {a:.2}° vs {b:.2}°");
                compared += 1;
            }
        }
        assert_eq!(compared, 2 * 41);
        // And it leads: at the zero crossing of a rising θ, θ is judged above 90°.
        assert!(ten[&3_000] > 91.0, "{}", ten[&3_000]);
    }

    #[test]
    fn smoothing_quiets_a_noisy_estimate_at_the_band_edge() {
        // θ hovering at the band's edge (5.2°) with ±1° of frame-to-frame noise at 30 frames/s:
        // unsmoothed, the action flickers between FORWARD and ROLL; smoothed, it rarely does.
        let noisy = |k: u64| {
            let n = ((k.wrapping_mul(2654435761) % 1000) as f64 / 1000.0 - 0.5) * 2.0;
            deg(95.2 + n)
        };
        let changes = |theta_smoothing_s: f64| {
            let mut config = shaped(0.0, 0.0, 0.3);
            config.shaping.theta_smoothing_s = theta_smoothing_s;
            config.shaping.rate_smoothing_s = 0.3;
            let mut c = Controller::new(config);
            let mut last = None;
            let mut n = 0;
            for k in 0..300u64 {
                let a = c.decide(k * S / 30, noisy(k), Some(0.5)).action;
                if last.is_some_and(|l| l != a) {
                    n += 1;
                }
                last = Some(a);
            }
            n
        };
        let (raw, smoothed) = (changes(0.0), changes(0.3));
        assert!(raw > 40, "{raw}");
        assert!(smoothed * 5 < raw, "{smoothed} vs {raw}");
    }

    fn shaped(lead_s: f64, roll_per_deg: f64, pitch_while_correcting: f64) -> ControllerConfig {
        ControllerConfig {
            shaping: Shaping {
                enabled: true,
                lead_s,
                rate_smoothing_s: 0.0,
                theta_smoothing_s: 0.0,
                roll_per_deg,
                roll_min: 0.02,
                pitch_while_correcting,
                brake_s: 0.0,
            },
            ..ControllerConfig::default()
        }
    }

    /// The brake after a roll: FORWARD becomes HOVER (every setpoint zero) for `brake_s` of
    /// flight time after a ROLL correction ends, the same at 10 and 40 frames/s; a correction
    /// during the brake ends it; a YAW is never braked; off, nothing changes; the key is written
    /// only when set and `--set` knows it.
    #[test]
    fn the_brake_after_a_roll_hovers_for_its_time_at_any_rate() {
        let mut config = shaped(0.0, 0.0, 0.3);
        config.shaping.brake_s = 0.2;
        for hz in [10u64, 40] {
            let dt = 1_000_000_000 / hz;
            let mut c = Controller::new(config.clone());
            let mut t = 0;
            for _ in 0..hz / 2 {
                assert_eq!(c.decide(t, deg(80.0), None).action, Action::RollRight);
                t += dt;
            }
            let ended = t;
            let mut hovered_ns = 0;
            loop {
                let d = c.decide(t, deg(90.0), Some(0.5));
                if d.action != Action::Hover {
                    assert_eq!(d.action, Action::Forward);
                    break;
                }
                assert_eq!((d.pitch, d.roll, d.yaw), (0.0, 0.0, 0.0));
                t += dt;
                hovered_ns = t - ended;
            }
            assert_eq!(hovered_ns, 200_000_000, "{hz} Hz");
            // A new correction during the brake ends it; FORWARD after it is braked again.
            assert_eq!(c.decide(t, deg(80.0), None).action, Action::RollRight);
            assert_eq!(c.decide(t + dt, deg(100.0), None).action, Action::RollLeft);
            assert_eq!(
                c.decide(t + 2 * dt, deg(90.0), Some(0.5)).action,
                Action::Hover
            );
        }
        // A YAW correction is not braked.
        let mut c = Controller::new(config.clone());
        assert_eq!(c.decide(0, deg(90.0), Some(0.2)).action, Action::YawLeft);
        assert_eq!(
            c.decide(S / 10, deg(90.0), Some(0.5)).action,
            Action::Forward
        );
        // Off: the same as without the key.
        let mut off = Controller::new(shaped(0.0, 0.0, 0.3));
        off.decide(0, deg(80.0), None);
        assert_eq!(
            off.decide(S / 10, deg(90.0), Some(0.5)).action,
            Action::Forward
        );
        assert!(!shaped(0.0, 0.0, 0.3).to_toml().contains("brake_s"));
        assert!(config.to_toml().contains("brake_s = 0.2"));
        assert!(ControllerConfig::keys().contains(&"shaping.brake_s".to_string()));
        let set = shaped(0.0, 0.0, 0.3)
            .with_override("shaping.brake_s", "0.1")
            .unwrap();
        assert_eq!(set.shaping.brake_s, 0.1);
        assert!(set.with_override("shaping.brake_s", "-1").is_err());
    }

    #[test]
    fn shaping_off_is_the_paper() {
        // Every shaping value set but `enabled` false: the same decisions as the defaults.
        let mut config = shaped(0.5, 0.02, 0.3);
        config.shaping.enabled = false;
        let mut shaped_off = Controller::new(config);
        let mut paper = Controller::new(ControllerConfig::default());
        for k in 0..40u64 {
            let angle = deg(90.0 + 12.0 * ((k as f64) * 0.4).sin());
            let d = Some(0.5 + 0.08 * ((k as f64) * 0.3).cos());
            assert_eq!(
                shaped_off.decide(k * S / 10, angle, d),
                paper.decide(k * S / 10, angle, d)
            );
        }
    }

    #[test]
    fn lead_counter_rolls_before_the_centre_is_crossed() {
        // θ rising 10°/s toward 90° from the left side: at 84° the paper still rolls right;
        // a 1.2 s lead sees 96° and counter-rolls left.
        let mut paper = Controller::new(ControllerConfig::default());
        let mut lead = Controller::new(shaped(1.2, 0.0, 0.0));
        let mut last = (None, None);
        for (k, a) in [78.0, 80.0, 82.0, 84.0].into_iter().enumerate() {
            let t = k as u64 * S / 5;
            last = (
                Some(paper.decide(t, deg(a), None).action),
                Some(lead.decide(t, deg(a), Some(0.5)).action),
            );
        }
        assert_eq!(last.0, Some(Action::RollRight));
        assert_eq!(last.1, Some(Action::RollLeft));
    }

    #[test]
    fn proportional_roll_and_pitch_while_correcting() {
        let mut c = Controller::new(shaped(0.0, 0.02, 0.25));
        let small = c.decide(0, deg(84.0), None);
        assert_eq!(small.action, Action::RollRight);
        assert!((small.roll + 0.12).abs() < 1e-9, "{small:?}");
        assert_eq!(small.pitch, 0.25);
        let big = c.decide(S, deg(60.0), None);
        assert_eq!(big.roll, -0.3, "capped at `roll`");
        let tiny = Controller::new(shaped(0.0, 0.001, 0.0)).decide(0, deg(80.0), None);
        assert_eq!(tiny.roll, -0.02, "at least roll_min");
        let forward = c.decide(2 * S, deg(90.0), Some(0.5));
        assert_eq!(
            (forward.action, forward.pitch, forward.roll),
            (Action::Forward, 0.3, 0.0)
        );
        assert!(ControllerConfig::from_toml("[shaping]\nroll_min = 2").is_err());
        assert!(ControllerConfig::from_toml("[shaping]\nlead_s = -1").is_err());
        assert!(
            ControllerConfig::keys().contains(&"shaping.lead_s".to_string()),
            "--set reaches shaping"
        );
    }
}
