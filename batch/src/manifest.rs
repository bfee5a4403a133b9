//! The frozen plan of a run: which flights (by sha256), which variants (models by sha256), how
//! many shards and which shard does what.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::variants::{Mode, VariantSpec};
use crate::{Error, Result, io_error, write_atomic};

/// The manifest's format version.
pub const FORMAT: u32 = 1;

/// How work is spread when shards are balanced by size, as the manifest says it.
pub const SHARDING_BY_SIZE: &str = "size-balanced: each flight (with all its variants) goes to \
the shard with the fewest bytes so far, largest flights first (ties to the lower shard); \
`shard` of each flight";

/// How work is spread over shards, as the manifest says it.
pub const SHARDING: &str = "index mod N: item k = flight_index × variant_count + variant_index \
(flights in path order, variants in file order) belongs to shard k mod shards";

/// A file the plan depends on, by content.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct FileRef {
    /// Absolute path at plan time.
    pub path: PathBuf,
    /// sha256 of its bytes.
    pub sha256: String,
}

/// A flight of the run.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct PlannedFlight {
    /// Absolute path at plan time.
    pub path: PathBuf,
    /// sha256 of its bytes (a run refuses a file that changed).
    pub sha256: String,
    /// Size, bytes.
    pub size: u64,
    /// Its flight id (`cbl.flight`), empty when the file could not be read at plan time.
    pub flight_id: String,
    /// The name of its outputs: the flight id made safe for a file name, unique in the run
    /// (a collision gets the first 8 hex digits of the sha256).
    pub name: String,
    /// Its shard when the run is size-balanced (every variant of it there); absent: index mod N.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shard: Option<u32>,
}

/// A variant of the run, resolved.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct PlannedVariant {
    /// Its name (a directory `variant=NAME`).
    pub name: String,
    /// How it runs.
    pub mode: Mode,
    /// The angle (or combined) model; `None`: the flight's own.
    pub angle_model: Option<FileRef>,
    /// The distance model; `None`: the flight's own.
    pub distance_model: Option<FileRef>,
    /// The controller configuration; `None`: the flight's own.
    pub config: Option<FileRef>,
    /// `key=value` settings applied last.
    pub set: Vec<String>,
    /// Where a flight's own models are looked for by sha256 (besides the flight's directory).
    pub model_dirs: Vec<PathBuf>,
}

/// The plan.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Manifest {
    /// Format version ([`FORMAT`]).
    pub format: u32,
    /// The toolkit that planned it.
    pub toolkit: String,
    /// How work is spread ([`SHARDING`]).
    pub sharding: String,
    /// Shard count.
    pub shards: u32,
    /// The flights, sorted by path.
    pub flights: Vec<PlannedFlight>,
    /// The variants, in file order.
    pub variants: Vec<PlannedVariant>,
    /// The inference engine every variant runs (`exact` or `onnxruntime`); absent in runs
    /// planned before it was recorded: each flight's own.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub engine: Option<String>,
    /// The inference platform (`inference.bits`, e.g. `cbl-exact/1`) every shard must compute
    /// on; a shard on another refuses to start. Absent: any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub require_platform: Option<String>,
}

impl Manifest {
    /// The engine the run's variants use (`None`: each flight's own).
    pub fn engine(&self) -> Result<Option<pilot::EngineKind>> {
        self.engine
            .as_deref()
            .map(|e| e.parse().map_err(Error::Input))
            .transpose()
    }

    /// `RUN/manifest.json`.
    pub fn path(run: &Path) -> PathBuf {
        run.join("manifest.json")
    }

    /// Reads `RUN/manifest.json`.
    pub fn read(run: &Path) -> Result<Self> {
        let path = Self::path(run);
        let text = std::fs::read_to_string(&path).map_err(|e| {
            Error::Input(format!(
                "{}: cannot read the run's manifest: {e} (plan it with `cbl batch plan`)",
                path.display()
            ))
        })?;
        let m: Manifest = serde_json::from_str(&text)
            .map_err(|e| Error::Input(format!("{}: not a run manifest: {e}", path.display())))?;
        if m.format != FORMAT {
            return Err(Error::Input(format!(
                "{}: manifest format {} (this toolkit reads {FORMAT})",
                path.display(),
                m.format
            )));
        }
        if m.shards == 0 || m.variants.is_empty() {
            return Err(Error::Input(format!(
                "{}: no shards or no variants",
                path.display()
            )));
        }
        // Names come from a file: a hand-edited manifest must not name paths either.
        let flights = m.flights.iter().map(|f| &f.name);
        let bad_flight = flights
            .clone()
            .find(|n| **n != flightlog::safe_file_name(n));
        let bad_variant = m
            .variants
            .iter()
            .map(|v| &v.name)
            .find(|n| !crate::variants::is_plain_name(n));
        if let Some(name) = bad_flight.or(bad_variant) {
            {
                return Err(Error::Input(format!(
                    "{}: {name:?} cannot name an output",
                    path.display()
                )));
            }
        }
        Ok(m)
    }

    /// Work items: (flight index, variant index), in item order.
    pub fn items(&self) -> impl Iterator<Item = (usize, usize)> + '_ {
        let v = self.variants.len();
        (0..self.flights.len() * v).map(move |k| (k / v, k % v))
    }

    /// The shard of item (`flight`, `variant`).
    pub fn shard_of(&self, flight: usize, variant: usize) -> u32 {
        if let Some(s) = self.flights.get(flight).and_then(|f| f.shard) {
            return s;
        }
        let k = flight * self.variants.len() + variant;
        (k % self.shards as usize) as u32
    }
}

fn planned_sizes(flights: &[PlannedFlight]) -> Vec<u64> {
    flights.iter().map(|f| f.size).collect()
}

/// Longest-processing-time-first: each size, largest first (ties in input order), to the shard
/// with the least total so far (ties to the lower shard); the shard of each size, in input order.
pub fn balance_by_size(sizes: &[u64], shards: u32) -> Vec<u32> {
    let mut order: Vec<usize> = (0..sizes.len()).collect();
    order.sort_by_key(|&i| (std::cmp::Reverse(sizes.get(i).copied().unwrap_or(0)), i));
    let mut load = vec![0u64; shards.max(1) as usize];
    let mut out = vec![0u32; sizes.len()];
    for i in order {
        let (s, _) = load
            .iter()
            .enumerate()
            .min_by_key(|(s, l)| (**l, *s))
            .unwrap_or((0, &0));
        if let (Some(l), Some(o)) = (load.get_mut(s), out.get_mut(i)) {
            *l += sizes.get(i).copied().unwrap_or(0);
            *o = s as u32;
        }
    }
    out
}

fn absolute(path: &Path) -> Result<PathBuf> {
    std::fs::canonicalize(path).map_err(|e| Error::Input(format!("{}: {e}", path.display())))
}

fn file_ref(path: &Path) -> Result<FileRef> {
    let path = absolute(path)?;
    let sha256 = flightlog::sha256_file(&path)
        .map_err(|e| Error::Input(format!("{}: {e}", path.display())))?;
    Ok(FileRef { path, sha256 })
}

/// The one `PREFIX*.onnx` in `dir`.
fn model_in(dir: &Path, prefix: &str) -> Result<PathBuf> {
    let entries = std::fs::read_dir(dir)
        .map_err(|e| Error::Input(format!("{}: models directory: {e}", dir.display())))?;
    let found: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.extension().is_some_and(|x| x == "onnx")
                && p.file_name()
                    .is_some_and(|n| n.to_string_lossy().starts_with(prefix))
        })
        .collect();
    match found.as_slice() {
        [one] => Ok(one.clone()),
        [] => Err(Error::Input(format!(
            "{}: no {prefix}*.onnx in the models directory",
            dir.display()
        ))),
        _ => Err(Error::Input(format!(
            "{}: {} {prefix}*.onnx files: name the model with {prefix}_model",
            dir.display(),
            found.len()
        ))),
    }
}

fn resolve_variant(v: &VariantSpec, model_dirs: &[PathBuf]) -> Result<PlannedVariant> {
    let (angle, distance) = match &v.models {
        Some(dir) => (
            Some(model_in(dir, "angle")?),
            Some(model_in(dir, "distance")?),
        ),
        None => (v.angle_model.clone(), v.distance_model.clone()),
    };
    let named = |what: &str, r: Result<FileRef>| {
        r.map_err(|e| Error::Input(format!("variant {:?}: {what}: {e}", v.name)))
    };
    Ok(PlannedVariant {
        name: v.name.clone(),
        mode: v.mode,
        angle_model: angle
            .map(|p| named("angle_model", file_ref(&p)))
            .transpose()?,
        distance_model: distance
            .map(|p| named("distance_model", file_ref(&p)))
            .transpose()?,
        config: v
            .config
            .as_ref()
            .map(|p| named("config", file_ref(p)))
            .transpose()?,
        set: v.set.clone(),
        model_dirs: model_dirs.to_vec(),
    })
}

/// How a run is planned.
#[derive(Debug, Clone, Copy)]
pub struct PlanOptions<'a> {
    /// Shard count.
    pub shards: u32,
    /// Balance shards by flight size ([`SHARDING_BY_SIZE`]) instead of index mod N.
    pub balance_by_size: bool,
    /// Where flights' own models are looked for by sha256.
    pub model_dirs: &'a [PathBuf],
    /// The toolkit planning it (recorded in the manifest).
    pub toolkit: &'a str,
    /// The inference engine of every variant.
    pub engine: pilot::EngineKind,
    /// The platform every shard must compute on (`inference.bits`).
    pub require_platform: Option<&'a str>,
}

/// Plans a run of `flights` × `variants` in `shards` shards into `run` (made if absent) and
/// writes `RUN/manifest.json`. A run directory that already has a different manifest is
/// refused: a plan is frozen. `progress` sees each flight hashed.
pub fn plan(
    flights: &[PathBuf],
    variants: &[VariantSpec],
    options: &PlanOptions,
    run: &Path,
    progress: &mut dyn FnMut(usize),
) -> Result<Manifest> {
    let PlanOptions {
        shards,
        balance_by_size: by_size,
        model_dirs,
        toolkit,
        engine,
        require_platform,
    } = *options;
    if shards == 0 {
        return Err(Error::Input("--shards must be at least 1".into()));
    }
    if flights.is_empty() {
        return Err(Error::Input("no flights to plan".into()));
    }
    let variants = variants
        .iter()
        .map(|v| resolve_variant(v, model_dirs))
        .collect::<Result<Vec<_>>>()?;
    let mut paths = flights
        .iter()
        .map(|p| absolute(p))
        .collect::<Result<Vec<_>>>()?;
    paths.sort();
    paths.dedup();
    let mut planned = Vec::with_capacity(paths.len());
    let mut names = BTreeSet::new();
    for (i, path) in paths.into_iter().enumerate() {
        let size = std::fs::metadata(&path)
            .map_err(|e| Error::Input(format!("{}: {e}", path.display())))?
            .len();
        let sha256 = flightlog::sha256_file(&path)
            .map_err(|e| Error::Input(format!("{}: {e}", path.display())))?;
        let flight_id = flightlog::FlightLog::open(&path)
            .map(|log| log.metadata().flight.id)
            .unwrap_or_default();
        let stem = path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        let base = flightlog::safe_file_name(if flight_id.is_empty() {
            &stem
        } else {
            &flight_id
        });
        let short = sha256.get(..8).unwrap_or(&sha256);
        // The id, else the id and the sha256's first 8 hex digits, else a counter after them
        // (the same bytes listed under two paths): each name tried once.
        let mut name = base.clone();
        if names.contains(&name) {
            name = format!("{base}-{short}");
            let mut n = 2;
            while names.contains(&name) {
                name = format!("{base}-{short}-{n}");
                n += 1;
            }
        }
        names.insert(name.clone());
        planned.push(PlannedFlight {
            path,
            sha256,
            size,
            flight_id,
            name,
            shard: None,
        });
        progress(i + 1);
    }
    if by_size {
        let assigned = balance_by_size(&planned_sizes(&planned), shards);
        for (flight, shard) in planned.iter_mut().zip(assigned) {
            flight.shard = Some(shard);
        }
    }
    let manifest = Manifest {
        format: FORMAT,
        toolkit: toolkit.to_string(),
        sharding: if by_size {
            SHARDING_BY_SIZE.into()
        } else {
            SHARDING.into()
        },
        shards,
        flights: planned,
        variants,
        engine: Some(engine.name().to_string()),
        require_platform: require_platform.map(str::to_string),
    };
    std::fs::create_dir_all(run).map_err(|e| io_error(run, "cannot create", e))?;
    let path = Manifest::path(run);
    let text = serde_json::to_string_pretty(&manifest)
        .map_err(|e| Error::Infrastructure(format!("manifest: {e}")))?;
    if let Ok(existing) = std::fs::read_to_string(&path) {
        if existing == text {
            return Ok(manifest);
        }
        return Err(Error::Input(format!(
            "{}: the run is already planned differently (a plan is frozen: plan into a new \
             directory)",
            path.display()
        )));
    }
    write_atomic(&path, text.as_bytes())?;
    Ok(manifest)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_are_balanced_largest_first() {
        // 8, 7 | 6 … : loads end at 8+3+3 = 14 and 7+6 = 13 (index mod 2 would give 17 / 10).
        let shards = balance_by_size(&[8, 3, 7, 3, 6], 2);
        assert_eq!(shards, [0, 0, 1, 0, 1]);
        assert_eq!(balance_by_size(&[5, 5, 5], 3), [0, 1, 2]);
        assert_eq!(balance_by_size(&[], 4), Vec::<u32>::new());
    }
}
