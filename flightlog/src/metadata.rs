//! The MCAP metadata records of a flight (DESIGN.md §5): `cbl.flight`, `cbl.pilot`,
//! `cbl.recorder` and, for replays, `cbl.replay`.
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

/// `cbl.pilot`: the models, the runtime, the preprocessing and the controller configuration.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct PilotInfo {
    /// The models, in the order they run.
    pub models: Vec<ModelInfo>,
    /// ONNX Runtime version.
    pub onnxruntime_version: String,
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

/// The metadata a flight log opens with.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct FlightMetadata {
    /// `cbl.flight`.
    pub flight: FlightInfo,
    /// `cbl.pilot`, absent for logs without a pilot (e.g. a bare camera recording).
    pub pilot: Option<PilotInfo>,
    /// `cbl.recorder`.
    pub recorder: RecorderInfo,
    /// Further records (e.g. `cbl.replay`), by name.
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
    fn records_round_trip() {
        let meta = FlightMetadata {
            flight: FlightInfo {
                id: "abc".into(),
                source: "sim".into(),
                vehicle: "sim-ardrone".into(),
                corridor: "family 0 / seed 7".into(),
                seed: "7".into(),
                start_time_ns: 1_577_836_800_000_000_000,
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
                preprocessing: String::new(),
                controller_toml: "delta_theta_deg = 5.0\n".into(),
                extra: BTreeMap::new(),
            }),
            recorder: RecorderInfo {
                toolkit_version: "0.1.0".into(),
                git_revision: String::new(),
                extra: BTreeMap::new(),
            },
            other: [(REPLAY.to_string(), BTreeMap::new())].into(),
        };
        assert_eq!(FlightMetadata::from_records(&meta.records()), meta);
    }
}
