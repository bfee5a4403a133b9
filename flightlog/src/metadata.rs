//! The MCAP metadata records of a flight (docs/FORMAT.md): `cbl.flight`, `cbl.pilot`,
//! `cbl.recorder`, for simulated flights `cbl.sim`, and for replays `cbl.replay`.
//!
//! MCAP metadata is a map of strings; each record here is a typed view of one such map, so the
//! keys are written down once. Unknown keys are kept (`extra`) so a newer file round-trips.

use std::collections::BTreeMap;

/// Name of the flight record.
pub const FLIGHT: &str = "cbl.flight";
/// Name of the pilot record.
pub const PILOT: &str = "cbl.pilot";
/// Name of the recorder record.
pub const RECORDER: &str = "cbl.recorder";
/// Name of the replay record.
pub const REPLAY: &str = "cbl.replay";
/// Name of the simulation record.
pub const SIM: &str = "cbl.sim";

/// Modelled stage durations of the pilot in virtual time, ns. The defaults add up to the
/// paper's 0.08 s for both networks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct VirtualCompute {
    /// JPEG decoding.
    pub decode_ns: u64,
    /// Preprocessing.
    pub preprocess_ns: u64,
    /// The angle network.
    pub angle_ns: u64,
    /// The distance network (when it runs).
    pub distance_ns: u64,
    /// The controller.
    pub control_ns: u64,
}

impl Default for VirtualCompute {
    fn default() -> Self {
        Self {
            decode_ns: 4_000_000,
            preprocess_ns: 4_000_000,
            angle_ns: 35_000_000,
            distance_ns: 35_000_000,
            control_ns: 2_000_000,
        }
    }
}

impl VirtualCompute {
    /// The defaults scaled so that all five stages add up to `total_ns`.
    pub fn scaled_to(total_ns: u64) -> Self {
        let base = Self::default();
        let scale = |v: u64| (v as f64 * total_ns as f64 / base.total_ns() as f64) as u64;
        Self {
            decode_ns: scale(base.decode_ns),
            preprocess_ns: scale(base.preprocess_ns),
            angle_ns: scale(base.angle_ns),
            distance_ns: scale(base.distance_ns),
            control_ns: scale(base.control_ns),
        }
    }

    /// All five stages, ns.
    pub fn total_ns(&self) -> u64 {
        self.decode_ns + self.preprocess_ns + self.angle_ns + self.distance_ns + self.control_ns
    }

    const KEYS: [&'static str; 5] = [
        "compute.decode_ns",
        "compute.preprocess_ns",
        "compute.angle_ns",
        "compute.distance_ns",
        "compute.control_ns",
    ];

    fn values(&self) -> [u64; 5] {
        [
            self.decode_ns,
            self.preprocess_ns,
            self.angle_ns,
            self.distance_ns,
            self.control_ns,
        ]
    }

    fn insert_into(&self, map: &mut BTreeMap<String, String>) {
        for (key, value) in Self::KEYS.iter().zip(self.values()) {
            map.insert(key.to_string(), value.to_string());
        }
    }

    /// Takes the five keys out of `map`; `None` unless all are there and are numbers.
    fn take_from(map: &mut BTreeMap<String, String>) -> Option<Self> {
        let values: Vec<Option<u64>> = Self::KEYS
            .iter()
            .map(|k| map.remove(*k).and_then(|v| v.parse().ok()))
            .collect();
        match values.as_slice() {
            [Some(d), Some(p), Some(a), Some(dist), Some(c)] => Some(Self {
                decode_ns: *d,
                preprocess_ns: *p,
                angle_ns: *a,
                distance_ns: *dist,
                control_ns: *c,
            }),
            _ => None,
        }
    }
}

/// Takes `key` out of `map`, or an empty string.
fn take(map: &mut BTreeMap<String, String>, key: &str) -> String {
    map.remove(key).unwrap_or_default()
}

/// `cbl.flight`: what was flown, where, and from which seed.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct FlightInfo {
    /// Flight id (also in the default file name).
    pub id: String,
    /// Where the frames came from: `sim`, `ros2-bag:PATH`, `images:DIR`, `synthetic`, …
    pub source: String,
    /// Vehicle model, e.g. `sim-ardrone`.
    pub vehicle: String,
    /// Corridor name or description.
    pub corridor: String,
    /// Seed of the corridor and the disturbances, as text (empty when not seeded).
    pub seed: String,
    /// Start of the flight on the flight clock, nanoseconds.
    pub start_time_ns: u64,
    /// `virtual` (modelled compute time, deterministic) or `measured`; empty in files written
    /// before it was recorded.
    pub time_mode: String,
    /// The modelled stage durations of a virtual-time flight.
    pub compute: Option<VirtualCompute>,
    /// The flight's time limit, ns, when it had one.
    pub duration_limit_ns: Option<u64>,
    /// Keys this version does not know.
    pub extra: BTreeMap<String, String>,
}

impl FlightInfo {
    /// The record's map.
    pub fn to_map(&self) -> BTreeMap<String, String> {
        let mut map = self.extra.clone();
        map.insert("id".into(), self.id.clone());
        map.insert("source".into(), self.source.clone());
        map.insert("vehicle".into(), self.vehicle.clone());
        map.insert("corridor".into(), self.corridor.clone());
        map.insert("seed".into(), self.seed.clone());
        map.insert("start_time_ns".into(), self.start_time_ns.to_string());
        if !self.time_mode.is_empty() {
            map.insert("time_mode".into(), self.time_mode.clone());
        }
        if let Some(compute) = &self.compute {
            compute.insert_into(&mut map);
        }
        if let Some(limit) = self.duration_limit_ns {
            map.insert("duration_limit_ns".into(), limit.to_string());
        }
        map
    }

    /// Reads the record from its map; a bad `start_time_ns` reads as 0.
    pub fn from_map(map: &BTreeMap<String, String>) -> Self {
        let mut map = map.clone();
        Self {
            id: take(&mut map, "id"),
            source: take(&mut map, "source"),
            vehicle: take(&mut map, "vehicle"),
            corridor: take(&mut map, "corridor"),
            seed: take(&mut map, "seed"),
            start_time_ns: take(&mut map, "start_time_ns").parse().unwrap_or(0),
            time_mode: take(&mut map, "time_mode"),
            compute: VirtualCompute::take_from(&mut map),
            duration_limit_ns: map.remove("duration_limit_ns").and_then(|v| v.parse().ok()),
            extra: map,
        }
    }
}

/// One model the pilot ran.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct ModelInfo {
    /// What it predicts: `angle`, `distance` or `angle+distance`.
    pub role: String,
    /// File name (no directory).
    pub file: String,
    /// sha256 of the file's bytes, lowercase hex: the model's identity.
    pub sha256: String,
    /// Input shape, e.g. `1x3x180x320`.
    pub input_shape: String,
    /// Output shape, e.g. `1x1`.
    pub output_shape: String,
}

/// The inference platform that computed a flight's estimates (`cbl.pilot`'s `inference.*`
/// keys): enough to know in advance whether another run gives the same bits.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct InferenceInfo {
    /// `cbl-exact` (the toolkit's fixed-order engine) or `onnxruntime`.
    pub engine: String,
    /// cbl-exact: its arithmetic version; ONNX Runtime: its release (`1.31.1`).
    pub version: String,
    /// The kernels the bits depend on. cbl-exact: `any` (its kernel paths, AVX2, SSE2, NEON,
    /// give the same bits). ONNX Runtime: the MLAS kernel family the CPU selected
    /// (`x86_64-avx512f`, `x86_64-fma3`, `x86_64-avx`, `x86_64-sse2`, `aarch64`).
    pub kernels: String,
    /// Threads per model.
    pub threads: u32,
    /// The host's CPU, for people (model name, the features that select kernels, the exact
    /// engine's kernel path): only in measured flights, empty (and not written) in virtual
    /// flights and replays, whose bytes must not depend on the host.
    pub cpu: String,
    /// What the estimates' bits are a function of, besides the model and input bytes: two runs
    /// whose `bits` are equal give the same estimates bit for bit (`cbl-exact/1`,
    /// `onnxruntime/1.31.1/x86_64-fma3/threads=1`).
    pub bits: String,
}

impl InferenceInfo {
    const KEYS: [&'static str; 6] = [
        "inference.engine",
        "inference.version",
        "inference.kernels",
        "inference.threads",
        "inference.bits",
        "inference.cpu",
    ];

    fn insert_into(&self, map: &mut BTreeMap<String, String>) {
        if !self.cpu.is_empty() {
            map.insert("inference.cpu".into(), self.cpu.clone());
        }
        let values = [
            self.engine.clone(),
            self.version.clone(),
            self.kernels.clone(),
            self.threads.to_string(),
            self.bits.clone(),
        ];
        for (key, value) in Self::KEYS.iter().zip(values) {
            map.insert((*key).to_string(), value);
        }
    }

    fn take_from(map: &mut BTreeMap<String, String>) -> Option<Self> {
        let present = Self::KEYS.iter().any(|k| map.contains_key(*k));
        let mut field = |key: &str| take(map, key);
        let info = Self {
            engine: field("inference.engine"),
            version: field("inference.version"),
            kernels: field("inference.kernels"),
            threads: field("inference.threads").parse().unwrap_or(0),
            cpu: field("inference.cpu"),
            bits: field("inference.bits"),
        };
        present.then_some(info)
    }

    /// One line for people: `cbl-exact 1 (any kernels, 1 thread)`.
    pub fn describe(&self) -> String {
        format!(
            "{} {} ({} kernels, {} thread{})",
            self.engine,
            self.version,
            self.kernels,
            self.threads,
            if self.threads == 1 { "" } else { "s" }
        )
    }
}

/// Whether a run on `now` gives the bits a run on `recorded` gave: `Ok` when it does, otherwise
/// why not (so estimates can only be compared within a tolerance). A flight recorded before
/// the platform was recorded (`recorded` None) ran ONNX Runtime `recorded_onnxruntime` on a CPU
/// nobody wrote down.
pub fn same_bits(
    recorded: Option<&InferenceInfo>,
    recorded_onnxruntime: &str,
    now: &InferenceInfo,
) -> Result<(), String> {
    match recorded {
        None => Err(format!(
            "the flight does not record its inference platform (ONNX Runtime {}, CPU kernels \
             unknown); this run: {}",
            if recorded_onnxruntime.is_empty() {
                "of an unknown version"
            } else {
                recorded_onnxruntime
            },
            now.bits
        )),
        Some(r) if !r.bits.is_empty() && r.bits == now.bits => Ok(()),
        Some(r) => Err(format!(
            "its estimates were computed by {} and this run's by {}",
            r.bits, now.bits
        )),
    }
}

/// `cbl.pilot`: the models, the runtime, the preprocessing and the controller configuration.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct PilotInfo {
    /// The models, in the order they run.
    pub models: Vec<ModelInfo>,
    /// ONNX Runtime version (empty when the exact engine ran the models).
    pub onnxruntime_version: String,
    /// The inference platform (absent in flights recorded before it was recorded).
    pub inference: Option<InferenceInfo>,
    /// Preprocessing, one line (size, channel order, mean, std).
    pub preprocessing: String,
    /// The controller configuration as TOML.
    pub controller_toml: String,
    /// Keys this version does not know.
    pub extra: BTreeMap<String, String>,
}

impl PilotInfo {
    /// The record's map; model `i` goes under `model.i.*`.
    pub fn to_map(&self) -> BTreeMap<String, String> {
        let mut map = self.extra.clone();
        map.insert("model_count".into(), self.models.len().to_string());
        for (i, model) in self.models.iter().enumerate() {
            let key = |field: &str| format!("model.{i}.{field}");
            map.insert(key("role"), model.role.clone());
            map.insert(key("file"), model.file.clone());
            map.insert(key("sha256"), model.sha256.clone());
            map.insert(key("input_shape"), model.input_shape.clone());
            map.insert(key("output_shape"), model.output_shape.clone());
        }
        map.insert(
            "onnxruntime_version".into(),
            self.onnxruntime_version.clone(),
        );
        if let Some(inference) = &self.inference {
            inference.insert_into(&mut map);
        }
        map.insert("preprocessing".into(), self.preprocessing.clone());
        map.insert("controller_toml".into(), self.controller_toml.clone());
        map
    }

    /// Reads the record from its map.
    pub fn from_map(map: &BTreeMap<String, String>) -> Self {
        let mut map = map.clone();
        let count: usize = take(&mut map, "model_count").parse().unwrap_or(0);
        let models = (0..count.min(64))
            .map(|i| {
                let mut field = |name: &str| take(&mut map, &format!("model.{i}.{name}"));
                ModelInfo {
                    role: field("role"),
                    file: field("file"),
                    sha256: field("sha256"),
                    input_shape: field("input_shape"),
                    output_shape: field("output_shape"),
                }
            })
            .collect();
        Self {
            models,
            onnxruntime_version: take(&mut map, "onnxruntime_version"),
            inference: InferenceInfo::take_from(&mut map),
            preprocessing: take(&mut map, "preprocessing"),
            controller_toml: take(&mut map, "controller_toml"),
            extra: map,
        }
    }
}

/// `cbl.recorder`: which toolkit wrote the file.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct RecorderInfo {
    /// Toolkit version (`cbl --version`).
    pub toolkit_version: String,
    /// Git revision the toolkit was built from, or empty.
    pub git_revision: String,
    /// Keys this version does not know.
    pub extra: BTreeMap<String, String>,
}

impl RecorderInfo {
    /// The record's map.
    pub fn to_map(&self) -> BTreeMap<String, String> {
        let mut map = self.extra.clone();
        map.insert("toolkit_version".into(), self.toolkit_version.clone());
        map.insert("git_revision".into(), self.git_revision.clone());
        map
    }

    /// Reads the record from its map.
    pub fn from_map(map: &BTreeMap<String, String>) -> Self {
        let mut map = map.clone();
        Self {
            toolkit_version: take(&mut map, "toolkit_version"),
            git_revision: take(&mut map, "git_revision"),
            extra: map,
        }
    }
}

/// `cbl.sim`: everything a re-fly of a simulated flight needs. Numbers are written in their
/// shortest round-trip form, so they read back bit for bit.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct SimInfo {
    /// Corridor family seed.
    pub corridor_family: String,
    /// Corridor index in the family.
    pub corridor_index: String,
    /// Seed of the disturbances (wind gusts, turbulence) and the link jitter.
    pub seed: String,
    /// Wind gust strength (standard deviation of the lateral gust velocity), m/s.
    pub wind_mps: String,
    /// Start pose: x along the corridor, m.
    pub start_x_m: String,
    /// Start pose: lateral offset, m, > 0 left of the CBL.
    pub start_y_m: String,
    /// Start pose: yaw, rad, > 0 turned left.
    pub start_yaw_rad: String,
    /// Camera frame rate, Hz.
    pub fps: String,
    /// JPEG quality of the recorded frames.
    pub jpeg_quality: String,
    /// The JPEG encoder of the frames (`image`, `jpeg-encoder`); empty in flights recorded before
    /// the key existed, whose frames the `image` crate encoded.
    pub jpeg_encoder: String,
    /// The simulation parameters (camera, vehicle, link, start, clock, seeds) as TOML: what a
    /// re-fly rebuilds the simulation from, with the corridor regenerated from its family and
    /// index.
    pub config_toml: String,
    /// Keys this version does not know.
    pub extra: BTreeMap<String, String>,
}

impl SimInfo {
    const KEYS: [&'static str; 11] = [
        "corridor_family",
        "corridor_index",
        "seed",
        "wind_mps",
        "start_x_m",
        "start_y_m",
        "start_yaw_rad",
        "fps",
        "jpeg_quality",
        "jpeg_encoder",
        "config_toml",
    ];

    fn fields(&self) -> [&String; 11] {
        [
            &self.corridor_family,
            &self.corridor_index,
            &self.seed,
            &self.wind_mps,
            &self.start_x_m,
            &self.start_y_m,
            &self.start_yaw_rad,
            &self.fps,
            &self.jpeg_quality,
            &self.jpeg_encoder,
            &self.config_toml,
        ]
    }

    /// The record's map.
    pub fn to_map(&self) -> BTreeMap<String, String> {
        let mut map = self.extra.clone();
        for (key, value) in Self::KEYS.iter().zip(self.fields()) {
            map.insert(key.to_string(), value.clone());
        }
        // A record from before the key existed is written back as it was.
        if self.jpeg_encoder.is_empty() {
            map.remove("jpeg_encoder");
        }
        map
    }

    /// Reads the record from its map.
    pub fn from_map(map: &BTreeMap<String, String>) -> Self {
        let mut map = map.clone();
        Self {
            corridor_family: take(&mut map, "corridor_family"),
            corridor_index: take(&mut map, "corridor_index"),
            seed: take(&mut map, "seed"),
            wind_mps: take(&mut map, "wind_mps"),
            start_x_m: take(&mut map, "start_x_m"),
            start_y_m: take(&mut map, "start_y_m"),
            start_yaw_rad: take(&mut map, "start_yaw_rad"),
            fps: take(&mut map, "fps"),
            jpeg_quality: take(&mut map, "jpeg_quality"),
            jpeg_encoder: take(&mut map, "jpeg_encoder"),
            config_toml: take(&mut map, "config_toml"),
            extra: map,
        }
    }
}

/// The parts of a `cbl.sim` record's `config_toml` that readers other than the simulator use,
/// as typed values (unknown keys are ignored: the simulator reads the whole table, see
/// docs/FORMAT.md). Integers are read as what they are, so a corridor seed past `i64::MAX` (half
/// of them) reads, where a generic TOML table, whose integers are `i64`, refuses it.
#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
pub struct SimParams {
    /// The corridor's own seed, derived from its family and index.
    pub corridor_seed: u64,
    /// Seed of the disturbances and the link jitter.
    pub seed: u64,
    /// Camera frame rate, Hz.
    pub fps: f64,
    /// The vehicle.
    pub vehicle: SimVehicle,
}

/// The vehicle of a [`SimParams`].
#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
pub struct SimVehicle {
    /// The response model, `tilt` or `velocity`; a record without the key was made with
    /// `velocity`, the only model then.
    #[serde(default = "SimVehicle::legacy_model")]
    pub model: String,
    /// Wind gust strength (standard deviation of the lateral gust velocity), m/s.
    pub gust_sigma_mps: f64,
}

impl SimVehicle {
    fn legacy_model() -> String {
        "velocity".into()
    }
}

impl SimInfo {
    /// The typed view of `config_toml`; the error says what is wrong with it, on one line.
    pub fn params(&self) -> Result<SimParams, String> {
        toml::from_str(&self.config_toml)
            .map_err(|e| format!("cbl.sim: config_toml: {}", e.to_string().replace('\n', " ")))
    }
}

/// `cbl.replay`: where a replayed or re-flown flight came from and what differed.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct ReplayInfo {
    /// `replay` (open loop through the pilot), `controller-only` (Algorithm 1 on the recorded
    /// estimates) or `refly` (closed loop in the simulator).
    pub mode: String,
    /// Which frames were processed: `recorded`, `schedule` or `every-frame` (replay only).
    pub selection: String,
    /// The source flight's file name.
    pub source_file: String,
    /// sha256 of the source flight file.
    pub source_sha256: String,
    /// The source flight's id.
    pub source_flight_id: String,
    /// Whether the camera images are in this file (`false`: they are in the source file).
    pub frames_included: bool,
    /// Everything that was overridden, `key=value`, in the order given.
    pub overrides: Vec<String>,
    /// Defaults assumed for values the source flight did not record.
    pub assumed: Vec<String>,
    /// The models that actually ran (file and sha256 of the bytes loaded).
    pub models: Vec<ModelInfo>,
    /// Keys this version does not know.
    pub extra: BTreeMap<String, String>,
}

impl ReplayInfo {
    /// The record's map; lists are one entry per line.
    pub fn to_map(&self) -> BTreeMap<String, String> {
        let mut map = self.extra.clone();
        map.insert("mode".into(), self.mode.clone());
        map.insert("selection".into(), self.selection.clone());
        map.insert("source_file".into(), self.source_file.clone());
        map.insert("source_sha256".into(), self.source_sha256.clone());
        map.insert("source_flight_id".into(), self.source_flight_id.clone());
        map.insert("frames_included".into(), self.frames_included.to_string());
        map.insert("overrides".into(), self.overrides.join("\n"));
        map.insert("assumed".into(), self.assumed.join("\n"));
        map.insert("model_count".into(), self.models.len().to_string());
        for (i, model) in self.models.iter().enumerate() {
            map.insert(format!("model.{i}.role"), model.role.clone());
            map.insert(format!("model.{i}.file"), model.file.clone());
            map.insert(format!("model.{i}.sha256"), model.sha256.clone());
        }
        map
    }

    /// Reads the record from its map.
    pub fn from_map(map: &BTreeMap<String, String>) -> Self {
        let mut map = map.clone();
        let lines = |text: String| -> Vec<String> {
            text.lines()
                .filter(|l| !l.is_empty())
                .map(str::to_string)
                .collect()
        };
        let count: usize = take(&mut map, "model_count").parse().unwrap_or(0);
        let models = (0..count.min(64))
            .map(|i| ModelInfo {
                role: take(&mut map, &format!("model.{i}.role")),
                file: take(&mut map, &format!("model.{i}.file")),
                sha256: take(&mut map, &format!("model.{i}.sha256")),
                ..ModelInfo::default()
            })
            .collect();
        Self {
            mode: take(&mut map, "mode"),
            selection: take(&mut map, "selection"),
            source_file: take(&mut map, "source_file"),
            source_sha256: take(&mut map, "source_sha256"),
            source_flight_id: take(&mut map, "source_flight_id"),
            frames_included: take(&mut map, "frames_included") != "false",
            overrides: lines(take(&mut map, "overrides")),
            assumed: lines(take(&mut map, "assumed")),
            models,
            extra: map,
        }
    }
}

/// The metadata a flight log opens with.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct FlightMetadata {
    /// `cbl.flight`.
    pub flight: FlightInfo,
    /// `cbl.pilot`, absent for logs without a pilot (e.g. a bare camera recording).
    pub pilot: Option<PilotInfo>,
    /// `cbl.recorder`.
    pub recorder: RecorderInfo,
    /// `cbl.sim`, for simulated flights.
    pub sim: Option<SimInfo>,
    /// `cbl.replay`, for replayed and re-flown flights.
    pub replay: Option<ReplayInfo>,
    /// Further records, by name.
    pub other: BTreeMap<String, BTreeMap<String, String>>,
}

impl FlightMetadata {
    /// Every record as (name, map), in the order they are written.
    pub fn records(&self) -> Vec<(String, BTreeMap<String, String>)> {
        let mut records = vec![(FLIGHT.to_string(), self.flight.to_map())];
        if let Some(pilot) = &self.pilot {
            records.push((PILOT.to_string(), pilot.to_map()));
        }
        records.push((RECORDER.to_string(), self.recorder.to_map()));
        if let Some(sim) = &self.sim {
            records.push((SIM.to_string(), sim.to_map()));
        }
        if let Some(replay) = &self.replay {
            records.push((REPLAY.to_string(), replay.to_map()));
        }
        records.extend(self.other.iter().map(|(k, v)| (k.clone(), v.clone())));
        records
    }

    /// Builds the typed view from the records of a file (later records of one name win).
    pub fn from_records(records: &[(String, BTreeMap<String, String>)]) -> Self {
        let mut meta = Self::default();
        for (name, map) in records {
            match name.as_str() {
                FLIGHT => meta.flight = FlightInfo::from_map(map),
                PILOT => meta.pilot = Some(PilotInfo::from_map(map)),
                RECORDER => meta.recorder = RecorderInfo::from_map(map),
                SIM => meta.sim = Some(SimInfo::from_map(map)),
                REPLAY => meta.replay = Some(ReplayInfo::from_map(map)),
                _ => {
                    meta.other.insert(name.clone(), map.clone());
                }
            }
        }
        meta
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sim_params_read_a_corridor_seed_past_i64_and_the_legacy_vehicle_model() {
        let sim = |toml: &str| SimInfo {
            config_toml: toml.into(),
            ..SimInfo::default()
        };
        let legacy = sim(
            "corridor_seed = 18446744073709551615\nseed = 3\nfps = 30.0\n\
                          [vehicle]\ngust_sigma_mps = 0.1\nmax_tilt_rad = 0.2\n",
        )
        .params()
        .unwrap();
        assert_eq!(legacy.corridor_seed, u64::MAX);
        assert_eq!(legacy.vehicle.model, "velocity");
        assert_eq!(legacy.vehicle.gust_sigma_mps, 0.1);
        let tilt = sim("corridor_seed = 1\nseed = 0\nfps = 30.0\n[vehicle]\nmodel = \"tilt\"\ngust_sigma_mps = 0.0\n")
            .params()
            .unwrap();
        assert_eq!(tilt.vehicle.model, "tilt");
        let broken = sim("corridor_seed = -1\n").params().unwrap_err();
        assert!(
            broken.starts_with("cbl.sim: config_toml: ") && !broken.contains('\n'),
            "{broken}"
        );
    }

    #[test]
    fn records_round_trip() {
        let meta = FlightMetadata {
            flight: FlightInfo {
                id: "abc".into(),
                source: "sim".into(),
                vehicle: "sim-ardrone".into(),
                corridor: "family 0 / seed 7".into(),
                seed: "7".into(),
                start_time_ns: 1_577_836_800_000_000_000,
                time_mode: "virtual".into(),
                compute: Some(VirtualCompute::default()),
                duration_limit_ns: Some(40_000_000_000),
                extra: [("wind".to_string(), "0.3".to_string())].into(),
            },
            pilot: Some(PilotInfo {
                models: vec![
                    ModelInfo {
                        role: "angle".into(),
                        file: "angle_v1.onnx".into(),
                        sha256: "00ff".into(),
                        input_shape: "1x3x180x320".into(),
                        output_shape: "1x1".into(),
                    },
                    ModelInfo::default(),
                ],
                onnxruntime_version: "1.31.1".into(),
                inference: Some(InferenceInfo {
                    engine: "onnxruntime".into(),
                    version: "1.31.1".into(),
                    kernels: "x86_64-fma3".into(),
                    threads: 1,
                    cpu: "a CPU (x86_64: avx2 fma)".into(),
                    bits: "onnxruntime/1.31.1/x86_64-fma3/threads=1".into(),
                }),
                preprocessing: String::new(),
                controller_toml: "delta_theta_deg = 5.0\n".into(),
                extra: BTreeMap::new(),
            }),
            recorder: RecorderInfo {
                toolkit_version: "0.1.0".into(),
                git_revision: String::new(),
                extra: BTreeMap::new(),
            },
            sim: Some(SimInfo {
                corridor_family: "0".into(),
                config_toml: "{}".into(),
                ..SimInfo::default()
            }),
            replay: Some(ReplayInfo {
                mode: "replay".into(),
                frames_included: false,
                overrides: vec!["delta_theta_deg=3".into(), "roll=0.2".into()],
                assumed: vec!["time mode: virtual".into()],
                models: vec![ModelInfo {
                    role: "angle".into(),
                    file: "a.onnx".into(),
                    sha256: "ab".into(),
                    ..ModelInfo::default()
                }],
                ..ReplayInfo::default()
            }),
            other: [("my.record".to_string(), BTreeMap::new())].into(),
        };
        assert_eq!(FlightMetadata::from_records(&meta.records()), meta);
    }
}
