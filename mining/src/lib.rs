//! The data flywheel's first step: the frames of recorded flights where the models fail, chosen
//! by an expression over the frame table, written as a training set in the layout of
//! `cbl sim dataset` — or, for flights without ground truth, as a set to label.
//!
//! * [`choose`]: which frames of one flight an expression picks, with context around each;
//! * [`images_file`]: where a flight's camera images are (a replay without frames keeps them in
//!   its source flight, found beside it or in the directories given, checked by sha256);
//! * [`mine`]: every source flight, images deduplicated by content hash, written as a dataset
//!   directory (made as `.part`, renamed when complete).
//!
//! Layout of a mined dataset (docs/FORMAT.md, "Mined datasets"):
//!
//! ```text
//! DATASET/translation/SPLIT/labels.csv + images/   θ labels (the angle network's subset)
//! DATASET/rotation/SPLIT/labels.csv + images/      d labels, the same frames
//! DATASET/manifest.csv                             every frame: source flight, frame, why
//! DATASET/to-label/frames.csv + images/            frames of flights without truth
//! DATASET/mine.json, DATASET/README.md             what was asked and what came out
//! ```
#![deny(missing_docs)]
#![cfg_attr(
    not(test),
    deny(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)
)]

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::path::{Path, PathBuf};

use analysis::select::{FrameFilter, mining_table};
use analysis::{Flight, Thresholds};
use flightlog::FlightLog;
use flightlog::messages::{Message, TOPIC_IMAGE};
use polars::prelude::*;
use rayon::prelude::*;
use serde::Serialize;
use sha2::{Digest, Sha256};

/// Everything that can go wrong while mining.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A flight, an expression or an output that cannot be used as given.
    #[error("{0}")]
    Input(String),
    /// Analysis of a source flight.
    #[error(transparent)]
    Analysis(#[from] analysis::Error),
    /// Reading a flight log.
    #[error(transparent)]
    Log(#[from] flightlog::Error),
    /// polars.
    #[error("polars: {0}")]
    Polars(#[from] PolarsError),
    /// A file that cannot be written or read.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What the OS said.
        source: std::io::Error,
    },
}

/// Result with this crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> Error + '_ {
    move |source| Error::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Why a frame was chosen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Reason {
    /// The expression holds for it.
    Hit,
    /// It lies within the context of the hit with this frame number.
    Context(u64),
}

/// One frame chosen from a flight, with what the frame table says of it.
#[derive(Debug, Clone, PartialEq)]
pub struct Chosen {
    /// Frame number.
    pub frame_seq: u64,
    /// Capture time since takeoff, s.
    pub t_s: Option<f64>,
    /// Why it was chosen.
    pub reason: Reason,
    /// Estimated θ, degrees.
    pub theta_deg: Option<f64>,
    /// Estimated d.
    pub d: Option<f64>,
    /// The failure window it falls in.
    pub failure: Option<String>,
    /// The true labels, when the flight has them and they are finite: (x, y, yaw rad, θ rad, d).
    pub truth: Option<analysis::Truth>,
}

/// What [`choose`] needs besides the flight.
#[derive(Debug, Clone)]
pub struct ChooseOptions<'a> {
    /// The expression.
    pub filter: &'a FrameFilter,
    /// Frames captured within this many seconds of a hit are chosen too.
    pub context_s: f64,
    /// Threshold overrides (`--set`), for δθ, δd and the failure windows.
    pub sets: &'a [(String, String)],
}

/// The frames of `flight` that `options` choose, in frame order: every hit, and every frame
/// captured within `context_s` of one (marked with the nearest hit).
pub fn choose(flight: &Flight, options: &ChooseOptions) -> Result<Vec<Chosen>> {
    let thresholds = Thresholds::for_flight(flight).with_sets(options.sets)?;
    let failures = if flight.frames.iter().any(|f| f.estimate.is_some()) {
        analysis::analyze(flight, &thresholds)?.failures
    } else {
        Vec::new()
    };
    let table = mining_table(flight, &thresholds, &failures)?;
    let hits = options
        .filter
        .evaluate(&table)
        .map_err(|e| Error::Input(format!("{}: {e}", flight.path.display())))?;
    let t_s = table.column("t_s")?.f64()?;
    let t_s: Vec<Option<f64>> = (0..t_s.len()).map(|i| t_s.get(i)).collect();
    let failure = table.column("failure")?.str()?;
    let failure: Vec<Option<String>> = (0..failure.len())
        .map(|i| failure.get(i).map(str::to_string))
        .collect();
    // Hits by time (stable: equal times keep frame order), for the nearest hit by bisection.
    let mut hit_times: Vec<(f64, u64)> = flight
        .frames
        .iter()
        .zip(&hits)
        .zip(&t_s)
        .filter(|((_, hit), _)| **hit)
        .filter_map(|((f, _), t)| t.map(|t| (t, f.frame_seq)))
        .collect();
    hit_times.sort_by(|a, b| a.0.total_cmp(&b.0));
    let nearest_hit = |t: f64| {
        let at = hit_times.partition_point(|(h, _)| *h < t);
        let before = at.checked_sub(1).and_then(|i| hit_times.get(i));
        [before, hit_times.get(at)]
            .into_iter()
            .flatten()
            .map(|(h, seq)| ((h - t).abs(), *seq))
            .filter(|(gap, _)| *gap <= options.context_s)
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .map(|(_, seq)| Reason::Context(seq))
    };
    let mut out = Vec::new();
    for (i, frame) in flight.frames.iter().enumerate() {
        let time = t_s.get(i).copied().flatten();
        let reason = if hits.get(i).copied().unwrap_or(false) {
            Some(Reason::Hit)
        } else if options.context_s > 0.0 {
            time.and_then(nearest_hit)
        } else {
            None
        };
        let Some(reason) = reason else { continue };
        let truth = frame
            .truth
            .filter(|t| t.angle_rad.is_finite() && t.distance.is_finite());
        out.push(Chosen {
            frame_seq: frame.frame_seq,
            t_s: time,
            reason,
            theta_deg: frame.estimate.as_ref().map(|e| e.angle_rad.to_degrees()),
            d: frame
                .estimate
                .as_ref()
                .filter(|e| e.distance_evaluated)
                .map(|e| e.distance),
            failure: failure.get(i).cloned().flatten(),
            truth,
        });
    }
    Ok(out)
}

/// The file holding `flight`'s camera images: the flight itself, or — for a replay recorded
/// without its frames — its source flight, looked for beside it and in `search` (a file or a
/// directory each), and taken only if its sha256 is the one the replay recorded.
pub fn images_file(flight: &Flight, search: &[PathBuf]) -> Result<PathBuf> {
    find_images(flight, search, &|path| Ok(flightlog::sha256_file(path)?))
}

/// [`images_file`] with the sha256 of a candidate from `sha256` (a cache, when many replays of
/// a batch run share their source flights).
fn find_images(
    flight: &Flight,
    search: &[PathBuf],
    sha256: &(dyn Fn(&Path) -> Result<String> + Sync),
) -> Result<PathBuf> {
    let Some(replay) = flight
        .metadata
        .replay
        .as_ref()
        .filter(|r| !r.frames_included)
    else {
        return Ok(flight.path.clone());
    };
    let name = Path::new(&replay.source_file)
        .file_name()
        .map(|n| n.to_os_string())
        .unwrap_or_default();
    if name.is_empty() || replay.source_sha256.is_empty() {
        return Err(Error::Input(format!(
            "{}: a replay without its frames that does not name its source flight",
            flight.path.display()
        )));
    }
    if replay.mode == "refly" {
        return Err(Error::Input(format!(
            "{}: a re-fly recorded without images (--no-images): its frames were rendered and \
             not kept anywhere; re-fly it with images to mine it",
            flight.path.display()
        )));
    }
    let beside = flight
        .path
        .parent()
        .map(|d| d.to_path_buf())
        .unwrap_or_default();
    let mut candidates = Vec::new();
    for place in std::iter::once(&beside).chain(search) {
        if place.is_dir() {
            candidates.push(place.join(&name));
        } else if place.file_name() == Some(name.as_os_str()) {
            candidates.push(place.clone());
        }
    }
    for candidate in candidates {
        if candidate.is_file() && sha256(&candidate)? == replay.source_sha256 {
            return Ok(candidate);
        }
    }
    Err(Error::Input(format!(
        "{}: a replay without its frames; its source flight {:?} (sha256 {}) is not beside it \
         nor among the places given (--images-from)",
        flight.path.display(),
        replay.source_file,
        replay
            .source_sha256
            .get(..12)
            .unwrap_or(&replay.source_sha256)
    )))
}

/// The compressed images of the frames `wanted` from the flight log `path`, by frame number:
/// (bytes, file extension from the bytes). Frames whose image is not in the file, or is neither
/// JPEG nor PNG, are left out.
pub fn read_images(
    path: &Path,
    wanted: &BTreeSet<u64>,
) -> Result<BTreeMap<u64, (Vec<u8>, &'static str)>> {
    let mut out = BTreeMap::new();
    if wanted.is_empty() {
        return Ok(out);
    }
    let log = FlightLog::open(path)?;
    for item in log.decoded(Some(&[TOPIC_IMAGE]))? {
        let decoded = match item {
            Ok(d) => d,
            // Damage: the images before it are kept (the analysis said so already).
            Err(e) if e.problem().is_some() => continue,
            Err(e) => return Err(e.into()),
        };
        let seq = u64::from(decoded.raw.sequence);
        if !wanted.contains(&seq) || out.contains_key(&seq) {
            continue;
        }
        if let Message::Image(image) = decoded.message {
            let ext = if image.data.starts_with(&[0xff, 0xd8, 0xff]) {
                "jpg"
            } else if image.data.starts_with(b"\x89PNG\r\n\x1a\n") {
                "png"
            } else {
                continue;
            };
            out.insert(seq, (image.data, ext));
        }
    }
    Ok(out)
}

/// What [`mine`] does.
#[derive(Debug, Clone)]
pub struct MineOptions<'a> {
    /// Which frames.
    pub choose: ChooseOptions<'a>,
    /// The split the labelled frames go into (`train` or `test`).
    pub split: String,
    /// Where the source flights of replays without frames may be.
    pub images_from: Vec<PathBuf>,
    /// The toolkit that mines (`cbl 0.1.0 (git …)`), for `mine.json`.
    pub toolkit: String,
}

/// One source flight, as mined.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct SourceReport {
    /// The flight log as given.
    pub path: String,
    /// Its flight id.
    pub flight_id: String,
    /// Where its images were read (itself or its source flight).
    pub images_from: String,
    /// Frames in the flight.
    pub frames: usize,
    /// Frames the expression holds for.
    pub hits: usize,
    /// Hits and context frames.
    pub chosen: usize,
    /// Written with labels.
    pub labelled: usize,
    /// Written to the to-label set (no truth).
    pub to_label: usize,
    /// Chosen frames whose image was already written from an earlier frame or flight.
    pub duplicates: usize,
    /// Chosen frames whose image is not in the file (dropped, not recorded, not JPEG/PNG).
    pub without_image: usize,
    /// The first damage found in the flight (it was mined as far as it goes), if any.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub damage: Option<String>,
    /// Why the flight gave nothing, when it could not be mined.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
}

/// What [`mine`] wrote.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct MineSummary {
    /// Format of the mined dataset (this is 1).
    pub format: u32,
    /// The toolkit.
    pub toolkit: String,
    /// The expression.
    #[serde(rename = "where")]
    pub where_: String,
    /// Context, s.
    pub context_s: f64,
    /// The split of the labelled frames.
    pub split: String,
    /// Threshold overrides.
    pub sets: Vec<String>,
    /// Every source, in the order given.
    pub sources: Vec<SourceReport>,
    /// Images written with labels.
    pub labelled: usize,
    /// Images written to the to-label set.
    pub to_label: usize,
    /// Chosen frames dropped as duplicates of an image already written.
    pub duplicates: usize,
    /// Chosen frames without an image.
    pub without_image: usize,
    /// Sources that could not be mined.
    pub failed_sources: usize,
    /// Sources mined as far as their damage allowed.
    pub damaged_sources: usize,
}

/// One frame of one source, ready to be written.
struct Found {
    source: usize,
    chosen: Chosen,
    bytes: Vec<u8>,
    ext: &'static str,
    corridor: Option<(u64, u32, u64)>,
}

struct Mined {
    report: SourceReport,
    found: Vec<Found>,
}

fn mine_one(
    index: usize,
    path: &Path,
    options: &MineOptions,
    sha256: &(dyn Fn(&Path) -> Result<String> + Sync),
) -> Mined {
    let mut report = SourceReport {
        path: path.display().to_string(),
        flight_id: String::new(),
        images_from: String::new(),
        frames: 0,
        hits: 0,
        chosen: 0,
        labelled: 0,
        to_label: 0,
        duplicates: 0,
        without_image: 0,
        damage: None,
        error: None,
    };
    let result = (|| -> Result<Vec<Found>> {
        let flight = analysis::read_flight(path)?;
        report.flight_id = flight.metadata.flight.id.clone();
        report.damage = flight.damage.first().cloned();
        if flight.frames.is_empty() {
            return Err(Error::Input(format!(
                "{}: the flight has no frames to mine{}",
                path.display(),
                report
                    .damage
                    .as_ref()
                    .map(|d| format!(" (damaged: {d})"))
                    .unwrap_or_default()
            )));
        }
        report.frames = flight.frames.len();
        let chosen = choose(&flight, &options.choose)?;
        report.hits = chosen.iter().filter(|c| c.reason == Reason::Hit).count();
        report.chosen = chosen.len();
        if chosen.is_empty() {
            return Ok(Vec::new());
        }
        let images = find_images(&flight, &options.images_from, sha256)?;
        report.images_from = images.display().to_string();
        let wanted: BTreeSet<u64> = chosen.iter().map(|c| c.frame_seq).collect();
        let mut bytes = read_images(&images, &wanted)?;
        let corridor = flight.metadata.sim.as_ref().and_then(|s| {
            let family = s.corridor_family.parse::<u64>().ok()?;
            let index = s.corridor_index.parse::<u32>().ok()?;
            Some((
                family,
                index,
                sim::CorridorFamily { seed: family }.corridor_seed(index),
            ))
        });
        let mut found = Vec::new();
        for c in chosen {
            match bytes.remove(&c.frame_seq) {
                Some((data, ext)) => found.push(Found {
                    source: index,
                    chosen: c,
                    bytes: data,
                    ext,
                    corridor,
                }),
                None => report.without_image += 1,
            }
        }
        Ok(found)
    })();
    match result {
        Ok(found) => Mined { report, found },
        Err(e) => {
            report.error = Some(e.to_string());
            Mined {
                report,
                found: Vec::new(),
            }
        }
    }
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// One written image and its manifest row.
struct Written {
    file: String,
    sha256: String,
    source: usize,
    chosen: Chosen,
    corridor: Option<(u64, u32, u64)>,
    duplicates: usize,
}

/// Mines every flight of `sources` into the new directory `out` (it must not exist; it is
/// written as `out.part` and renamed). A source that cannot be read or mined is reported in
/// its [`SourceReport::error`] and the others go on; when none can be, nothing is written and
/// the error says why. `progress` is called as sources finish.
pub fn mine(
    sources: &[PathBuf],
    options: &MineOptions,
    out: &Path,
    progress: &(dyn Fn() + Sync),
) -> Result<MineSummary> {
    if !matches!(options.split.as_str(), "train" | "test") {
        return Err(Error::Input(format!(
            "--split {:?}: train or test",
            options.split
        )));
    }
    if out.exists() {
        return Err(Error::Input(format!(
            "{}: already exists; choose a new directory",
            out.display()
        )));
    }
    // A source flight's sha256, once however many replays refer to it.
    let hashes: std::sync::Mutex<HashMap<PathBuf, String>> = Default::default();
    let sha256 = |path: &Path| -> Result<String> {
        if let Some(known) = hashes.lock().ok().and_then(|h| h.get(path).cloned()) {
            return Ok(known);
        }
        let sha = flightlog::sha256_file(path)?;
        if let Ok(mut h) = hashes.lock() {
            h.insert(path.to_path_buf(), sha.clone());
        }
        Ok(sha)
    };
    let mined: Vec<Mined> = sources
        .par_iter()
        .enumerate()
        .map(|(i, p)| {
            let m = mine_one(i, p, options, &sha256);
            progress();
            m
        })
        .collect();
    if let Some(first) = mined.iter().find_map(|m| m.report.error.as_ref())
        && mined.iter().all(|m| m.report.error.is_some())
    {
        return Err(Error::Input(if mined.len() == 1 {
            first.clone()
        } else {
            format!(
                "none of the {} sources could be mined; the first: {first}",
                mined.len()
            )
        }));
    }
    let mut reports: Vec<SourceReport> = Vec::with_capacity(mined.len());
    let mut written: Vec<Written> = Vec::new();
    let mut by_hash: HashMap<String, usize> = HashMap::new();
    let mut payloads: Vec<(Vec<u8>, &'static str)> = Vec::new();
    for m in mined {
        let mut report = m.report;
        for f in m.found {
            let sha = hex(&Sha256::digest(&f.bytes));
            if let Some(&at) = by_hash.get(&sha) {
                if let Some(w) = written.get_mut(at) {
                    w.duplicates += 1;
                }
                report.duplicates += 1;
                continue;
            }
            let labelled = f.chosen.truth.is_some();
            if labelled {
                report.labelled += 1;
            } else {
                report.to_label += 1;
            }
            by_hash.insert(sha.clone(), written.len());
            written.push(Written {
                file: format!("{}.{}", sha.get(..20).unwrap_or(&sha), f.ext),
                sha256: sha,
                source: f.source,
                chosen: f.chosen,
                corridor: f.corridor,
                duplicates: 0,
            });
            payloads.push((f.bytes, f.ext));
        }
        reports.push(report);
    }

    let part = {
        let mut name = out.as_os_str().to_owned();
        name.push(".part");
        PathBuf::from(name)
    };
    if part.exists() {
        std::fs::remove_dir_all(&part).map_err(io(&part))?;
    }
    let split = options.split.as_str();
    let subsets = ["translation", "rotation"].map(|s| part.join(s).join(split));
    let to_label = part.join("to-label");
    for dir in subsets.iter().chain([&to_label]) {
        let images = dir.join("images");
        std::fs::create_dir_all(&images).map_err(io(&images))?;
    }
    let mut labels = String::from(
        "file,corridor,corridor_seed,x_m,y_m,yaw_rad,angle_rad,angle_deg,distance,pose\n",
    );
    let mut to_label_rows = String::from(
        "file,source,frame_seq,t_s,estimated_angle_deg,estimated_distance,angle_deg,distance\n",
    );
    for (w, (bytes, _)) in written.iter().zip(&payloads) {
        let source = reports.get(w.source).map(|r| r.path.as_str()).unwrap_or("");
        match &w.chosen.truth {
            Some(t) => {
                let [first, second] = &subsets;
                let path = first.join("images").join(&w.file);
                std::fs::write(&path, bytes).map_err(io(&path))?;
                let copy = second.join("images").join(&w.file);
                if std::fs::hard_link(&path, &copy).is_err() {
                    std::fs::write(&copy, bytes).map_err(io(&copy))?;
                }
                let (corridor, seed) = w
                    .corridor
                    .as_ref()
                    .map(|(_, i, seed)| (*i, seed.to_string()))
                    .unwrap_or((0, String::new()));
                labels.push_str(&format!(
                    "{},{corridor},{},{:.6},{:.6},{:.8},{:.8},{:.6},{:.8},mined\n",
                    w.file,
                    seed,
                    t.x_m,
                    t.y_m,
                    t.yaw_rad,
                    t.angle_rad,
                    t.angle_rad.to_degrees(),
                    t.distance,
                ));
            }
            None => {
                let path = to_label.join("images").join(&w.file);
                std::fs::write(&path, bytes).map_err(io(&path))?;
                to_label_rows.push_str(&format!(
                    "{},{},{},{},{},{},,\n",
                    w.file,
                    csv_field(source),
                    w.chosen.frame_seq,
                    opt(w.chosen.t_s, 4),
                    opt(w.chosen.theta_deg, 4),
                    opt(w.chosen.d, 6),
                ));
            }
        }
    }
    for dir in &subsets {
        let path = dir.join("labels.csv");
        std::fs::write(&path, &labels).map_err(io(&path))?;
    }
    let path = to_label.join("frames.csv");
    std::fs::write(&path, &to_label_rows).map_err(io(&path))?;
    write_manifest(&part.join("manifest.csv"), &written, &reports, split)?;

    let summary = MineSummary {
        format: 1,
        toolkit: options.toolkit.clone(),
        where_: options.choose.filter.text().to_string(),
        context_s: options.choose.context_s,
        split: options.split.clone(),
        sets: options
            .choose
            .sets
            .iter()
            .map(|(k, v)| format!("{k}={v}"))
            .collect(),
        labelled: reports.iter().map(|r| r.labelled).sum(),
        to_label: reports.iter().map(|r| r.to_label).sum(),
        duplicates: reports.iter().map(|r| r.duplicates).sum(),
        without_image: reports.iter().map(|r| r.without_image).sum(),
        failed_sources: reports.iter().filter(|r| r.error.is_some()).count(),
        damaged_sources: reports.iter().filter(|r| r.damage.is_some()).count(),
        sources: reports,
    };
    let path = part.join("mine.json");
    let json = serde_json::to_string_pretty(&summary)
        .map_err(|e| Error::Input(format!("mine.json: {e}")))?;
    std::fs::write(&path, json + "\n").map_err(io(&path))?;
    let path = part.join("README.md");
    std::fs::write(&path, readme(&summary)).map_err(io(&path))?;
    std::fs::rename(&part, out).map_err(io(out))?;
    Ok(summary)
}

fn opt(v: Option<f64>, decimals: usize) -> String {
    v.filter(|v| v.is_finite())
        .map(|v| format!("{v:.decimals$}"))
        .unwrap_or_default()
}

/// A CSV field: quoted when it holds a comma, a quote or a line break.
fn csv_field(text: &str) -> String {
    if text.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", text.replace('"', "\"\""))
    } else {
        text.to_string()
    }
}

fn write_manifest(
    path: &Path,
    written: &[Written],
    reports: &[SourceReport],
    split: &str,
) -> Result<()> {
    let source = |w: &Written| reports.get(w.source);
    let reason = |w: &Written| match w.chosen.reason {
        Reason::Hit => "hit".to_string(),
        Reason::Context(seq) => format!("context of frame {seq}"),
    };
    let truth = |w: &Written, f: fn(&analysis::Truth) -> f64| w.chosen.truth.as_ref().map(f);
    let theta_err =
        |w: &Written| Some(w.chosen.theta_deg? - w.chosen.truth.as_ref()?.angle_rad.to_degrees());
    macro_rules! col {
        ($name:expr, $f:expr) => {
            Column::new($name.into(), written.iter().map($f).collect::<Vec<_>>())
        };
    }
    let columns = vec![
        col!("file", |w| w.file.clone()),
        col!("set", |w| if w.chosen.truth.is_some() {
            split.to_string()
        } else {
            "to-label".to_string()
        }),
        col!("sha256", |w| w.sha256.clone()),
        col!("source", |w| source(w)
            .map(|r| r.path.clone())
            .unwrap_or_default()),
        col!("images_from", |w| source(w)
            .map(|r| r.images_from.clone())
            .unwrap_or_default()),
        col!("flight_id", |w| source(w)
            .map(|r| r.flight_id.clone())
            .unwrap_or_default()),
        col!("corridor_family", |w| w.corridor.as_ref().map(|c| c.0)),
        col!("corridor_index", |w| w.corridor.as_ref().map(|c| c.1)),
        col!("frame_seq", |w| w.chosen.frame_seq),
        col!("t_s", |w| w.chosen.t_s),
        col!("reason", reason),
        col!("failure", |w| w.chosen.failure.clone()),
        col!("theta_deg", |w| w.chosen.theta_deg),
        col!("theta_true_deg", |w| truth(w, |t| t.angle_rad.to_degrees())),
        col!("theta_err_deg", theta_err),
        col!("d", |w| w.chosen.d),
        col!("d_true", |w| truth(w, |t| t.distance)),
        col!("duplicates_dropped", |w| w.duplicates as u64),
    ];
    let mut df = DataFrame::new(written.len(), columns)?;
    analysis::write_table(&mut df, path)?;
    Ok(())
}

fn readme(s: &MineSummary) -> String {
    format!(
        "# Mined frames (cbl mine)\n\n\
Frames of {sources} flight(s) where `{expr}` holds, with {context} s of context around each.\n\n\
* `translation/{split}/` and `rotation/{split}/`: {labelled} frames with exact labels from the \
flights' ground truth (θ in `angle_rad`, d in `distance`), in the layout of `cbl sim dataset`; \
the same images in both.\n\
* `to-label/`: {to_label} frames of flights without ground truth. Their `angle_deg` and \
`distance` columns are empty: they are not training data until someone labels them. The \
`estimated_*` columns are what the models said, not labels.\n\
* `manifest.csv`: every frame: its source flight, frame number, time, why it was chosen, the \
estimate and the truth.\n\
* `mine.json`: the expression, the options and what each source gave.\n\n\
{duplicates} chosen frame(s) were dropped as duplicates of an image already taken (same \
sha256); {without} had no image in the files.\n",
        sources = s.sources.len(),
        expr = s.where_.replace('`', "'"),
        context = s.context_s,
        split = s.split,
        labelled = s.labelled,
        to_label = s.to_label,
        duplicates = s.duplicates,
        without = s.without_image,
    )
}
