//! The lateral observer of `[observer]`: where the vehicle is across the corridor and how fast
//! it moves, from the θ estimates *and the roll commands already sent*.
//!
//! A θ estimate says where the vehicle was when its frame was captured, a loop latency ago,
//! and its noise makes a rate from successive frames jumpy. The vehicle's response to a roll
//! setpoint is known, though (the AR.Drone's: `docs/CONVENTIONS.md` "Vehicle"), and so are the
//! commands this controller sent. So the observer keeps a model of the lateral motion driven
//! by those commands, corrects it with each estimate (a second-order observer whose error
//! settles with time constant `settle_s`, the same at any frame rate), and predicts it to the
//! moment the next command acts: what the commands in flight will still do is in the
//! prediction, not left for a counter-command to undo.
//!
//! Lateral offset from θ: the camera `height_m` above the floor sees the CBL at
//! θ = atan2(h, y) (yaw left out), so y = h / tan θ, y > 0 left of the CBL. Every transcendental
//! function is `libm`'s, so a flight's decisions are the same bits on every CPU.

use std::collections::VecDeque;

use serde::{Deserialize, Serialize};

/// Beyond the paper, off by default: the observer's settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ObserverConfig {
    /// Judge θ from the observer's prediction instead of the frame's θ (with shaping's lead
    /// applied to the observed velocity).
    pub enabled: bool,
    /// Camera height above the floor, m.
    pub height_m: f64,
    /// Terminal lateral speed per unit of roll setpoint, m/s (the AR.Drone model: 17.8 m/s ×
    /// sin 0.25 rad).
    pub speed_per_roll_mps: f64,
    /// Drag: the lateral velocity relaxes toward the commanded one at this rate, 1/s.
    pub drag_per_s: f64,
    /// The attitude's lag behind the setpoint, s.
    pub tilt_lag_s: f64,
    /// From a frame's capture to its command acting on the vehicle, s (transmission,
    /// inference, command link).
    pub latency_s: f64,
    /// Time constant of the observer's correction by the estimates, s: shorter follows the
    /// estimates (and their noise) more closely, longer trusts the model more.
    pub settle_s: f64,
}

impl Default for ObserverConfig {
    fn default() -> Self {
        Self {
            enabled: false,
            height_m: 1.0,
            speed_per_roll_mps: 4.4,
            drag_per_s: 0.58,
            tilt_lag_s: 0.1,
            latency_s: 0.3,
            settle_s: 0.4,
        }
    }
}

impl ObserverConfig {
    /// Checks the values.
    pub fn validate(&self) -> Result<(), String> {
        let values = [
            ("height_m", self.height_m),
            ("speed_per_roll_mps", self.speed_per_roll_mps),
            ("drag_per_s", self.drag_per_s),
            ("tilt_lag_s", self.tilt_lag_s),
            ("latency_s", self.latency_s),
            ("settle_s", self.settle_s),
        ];
        for (name, v) in values {
            if !v.is_finite() || v < 0.0 {
                return Err(format!("observer.{name} = {v} must be a number ≥ 0"));
            }
        }
        if self.height_m <= 0.0 || self.settle_s <= 0.0 || self.latency_s > 5.0 {
            return Err("observer.height_m and settle_s must be > 0, latency_s ≤ 5".into());
        }
        Ok(())
    }
}

/// Integration step of the model, s.
const STEP_S: f64 = 0.005;

/// The model's state.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct State {
    /// Lateral offset, m (> 0 left).
    y: f64,
    /// Lateral velocity, m/s.
    v: f64,
    /// Roll setpoint the attitude has reached (lagged), setpoint units.
    roll: f64,
    /// What pushes the vehicle besides its commands (a steady wind), m/s².
    push: f64,
}

/// The observer.
#[derive(Debug, Clone)]
pub struct Observer {
    config: ObserverConfig,
    /// The state at `at_ns` (a frame's capture time).
    state: Option<(u64, State)>,
    /// Roll setpoints by the time they act on the vehicle, oldest first.
    commands: VecDeque<(u64, f64)>,
}

impl Observer {
    /// An observer at the start of a flight.
    pub fn new(config: ObserverConfig) -> Self {
        Self {
            config,
            state: None,
            commands: VecDeque::new(),
        }
    }

    /// The roll setpoint acting at `t_ns`.
    fn roll_at(&self, t_ns: u64) -> f64 {
        self.commands
            .iter()
            .rev()
            .find(|(at, _)| *at <= t_ns)
            .map_or(0.0, |(_, roll)| *roll)
    }

    /// `state` moved on from `from_ns` to `to_ns` under the commands.
    fn propagate(&self, mut s: State, from_ns: u64, to_ns: u64) -> State {
        let c = &self.config;
        let mut t = from_ns;
        while t < to_ns {
            let step_ns = (to_ns - t).min((STEP_S * 1e9) as u64);
            let dt = step_ns as f64 * 1e-9;
            let target = self.roll_at(t);
            let tilt = if c.tilt_lag_s > 0.0 {
                1.0 - libm::exp(-dt / c.tilt_lag_s)
            } else {
                1.0
            };
            s.roll += (target - s.roll) * tilt;
            let drag = 1.0 - libm::exp(-dt * c.drag_per_s);
            s.v += (c.speed_per_roll_mps * s.roll - s.v) * drag + s.push * dt;
            s.y += s.v * dt;
            t += step_ns;
        }
        s
    }

    /// The state at `t_ns` corrected by the estimate `angle_rad` (a non-finite θ moves the model
    /// on without correcting it), and the time it holds for.
    fn corrected(&self, t_ns: u64, angle_rad: f64) -> (u64, State) {
        let c = &self.config;
        let measured =
            (angle_rad.is_finite() && angle_rad > 0.0 && angle_rad < std::f64::consts::PI)
                .then(|| c.height_m / libm::tan(angle_rad));
        let state = match (self.state, measured) {
            (None, Some(y)) => State {
                y,
                ..State::default()
            },
            (None, None) => State::default(),
            (Some((at, s)), measured) => {
                let mut s = self.propagate(s, at, t_ns.max(at));
                if let Some(y) = measured {
                    // Position, velocity and push corrected so the error settles as (s + w)³,
                    // w = 1 / settle_s, gains scaled by the time since the last frame.
                    let dt = t_ns.saturating_sub(at) as f64 * 1e-9;
                    let error = y - s.y;
                    let w = 1.0 / c.settle_s;
                    s.y += error * (1.0 - libm::exp(-3.0 * w * dt));
                    s.v += error * (3.0 * w * w * dt).min(3.0 * w);
                    s.push += error * (w * w * w * dt).min(w * w);
                }
                s
            }
        };
        (t_ns.max(self.state.map_or(0, |(at, _)| at)), state)
    }

    /// `state` at `t_ns` predicted to when the command decided on that frame acts: `(y, v)`.
    fn ahead(&self, state: State, t_ns: u64) -> (f64, f64) {
        let ahead = self.propagate(state, t_ns, t_ns + (self.config.latency_s * 1e9) as u64);
        (ahead.y, ahead.v)
    }

    /// What [`Self::observe`] would return for this frame, without taking it in.
    pub fn peek(&self, t_ns: u64, angle_rad: f64) -> (f64, f64) {
        let (_, state) = self.corrected(t_ns, angle_rad);
        self.ahead(state, t_ns)
    }

    /// Takes the estimate of a frame captured at `t_ns` and returns the judged position and
    /// velocity when the command decided on it will act: `(y, v)`, m and m/s. A non-finite θ
    /// moves the model on without correcting it.
    pub fn observe(&mut self, t_ns: u64, angle_rad: f64) -> (f64, f64) {
        let (at, state) = self.corrected(t_ns, angle_rad);
        self.state = Some((at, state));
        // Forget commands that no longer act on anything this observer will propagate.
        let keep_from = t_ns.saturating_sub(1_000_000_000);
        while self.commands.len() > 1
            && self.commands.get(1).is_some_and(|(at, _)| *at <= keep_from)
        {
            self.commands.pop_front();
        }
        self.ahead(state, t_ns)
    }

    /// The roll setpoint decided on the frame captured at `t_ns` (it acts `latency_s` later).
    pub fn commanded(&mut self, t_ns: u64, roll: f64) {
        let at = t_ns + (self.config.latency_s * 1e9) as u64;
        if self.commands.back().is_some_and(|(last, _)| *last > at) {
            // Frames are decided in capture order; a stale one changes nothing.
            return;
        }
        self.commands.push_back((at, roll));
    }

    /// θ of a lateral offset `y` (m) as the camera sees it, rad.
    pub fn angle_of(&self, y: f64) -> f64 {
        libm::atan2(self.config.height_m, y)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const S: u64 = 1_000_000_000;

    fn observer() -> Observer {
        Observer::new(ObserverConfig {
            enabled: true,
            ..ObserverConfig::default()
        })
    }

    /// `peek` answers what `observe` will, bit for bit, and takes nothing in.
    #[test]
    fn peek_is_observe_without_taking_the_frame() {
        let mut o = observer();
        for k in 0..60u64 {
            let t = k * S / 20;
            let theta = std::f64::consts::FRAC_PI_2 + 0.1 * (k as f64 * 0.3).sin();
            o.commanded(t, if k % 10 < 5 { 0.2 } else { -0.2 });
            let (py, pv) = o.peek(t, theta);
            assert_eq!((py, pv), o.peek(t, theta));
            let (y, v) = o.observe(t, theta);
            assert_eq!(
                (py.to_bits(), pv.to_bits()),
                (y.to_bits(), v.to_bits()),
                "frame {k}"
            );
        }
    }

    #[test]
    fn a_still_vehicle_is_seen_where_it_is() {
        let mut o = observer();
        let theta = 1.0f64.atan2(0.2); // 0.2 m left
        for k in 0..20u64 {
            let (y, v) = o.observe(k * S / 20, theta);
            o.commanded(k * S / 20, 0.0);
            assert!((y - 0.2).abs() < 1e-9 && v.abs() < 1e-9, "{k}: {y} {v}");
        }
        assert!((o.angle_of(0.2) - theta).abs() < 1e-12);
    }

    #[test]
    fn commands_in_flight_are_in_the_prediction() {
        // A vehicle on the CBL that was told to roll left on the last frame: the command has
        // not moved it in any frame yet, but the prediction has it moving left.
        let centre = std::f64::consts::FRAC_PI_2;
        let (mut told, mut not_told) = (observer(), observer());
        for o in [&mut told, &mut not_told] {
            o.observe(0, centre);
        }
        told.commanded(0, 0.3);
        not_told.commanded(0, 0.0);
        let (y, v) = told.observe(S / 4, centre);
        let (y0, v0) = not_told.observe(S / 4, centre);
        assert!(y0.abs() < 1e-9 && v0.abs() < 1e-9, "{y0} {v0}");
        assert!(v > 0.05 && y > 0.0, "{y} {v}");
    }

    #[test]
    fn a_moving_vehicle_is_tracked_at_any_frame_rate() {
        // Drifting left at 0.3 m/s (a steady wind, no command): after 3 s the observed
        // velocity is the drift's, and the prediction is where the vehicle will be.
        for hz in [10u64, 20, 30] {
            let mut o = observer();
            let mut last = (0.0, 0.0);
            for k in 0..=3 * hz {
                let t = k as f64 / hz as f64;
                last = o.observe(k * S / hz, 1.0f64.atan2(0.3 * t));
                o.commanded(k * S / hz, 0.0);
            }
            let (y, v) = last;
            assert!((v - 0.3).abs() < 0.03, "{hz} Hz: v {v}");
            assert!((y - 0.3 * 3.3).abs() < 0.03, "{hz} Hz: y {y}");
        }
    }

    #[test]
    fn settings_are_checked() {
        let bad = ObserverConfig {
            settle_s: 0.0,
            ..ObserverConfig::default()
        };
        assert!(bad.validate().is_err());
        assert!(ObserverConfig::default().validate().is_ok());
    }
}
