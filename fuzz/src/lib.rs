//! A bounded, deterministic mutation fuzzer on stable Rust for everything that reads a flight
//! log: [`flightlog::FlightLog`] (through the summary and front to back, every message, every
//! frame, every attachment), [`flightlog::recover`] and the bag source of `cbl fly`.
//!
//! Inputs are mutations of seed files: small flights written by our writer (zstd and
//! uncompressed chunks, so mutations reach the records inside chunks), a ROS 2 bag of raw
//! images, and the MCAP conformance files when they are there. Mutations are bit flips, byte
//! and run overwrites, cuts (anywhere and at record boundaries), splices from another seed,
//! duplicated, deleted and inserted ranges, and length fields set to extremes. Input `i` of a
//! run with seed `s` is the same whatever the number of threads, so a failure is reproduced
//! by its two numbers (`cbl-fuzz --seed s --only i`).
//!
//! What counts as a failure: a panic; an input that takes longer than the hang limit; a
//! recovery whose output is not a complete file holding the messages it says it copied.

pub mod hostile;

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use flightlog::messages::{self, Header};
use flightlog::synthetic;
use flightlog::{FlightLog, WriterOptions};
use flightloop::Source;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

/// A seed file: its name and bytes, with the offsets where records start (found by walking
/// it; inside uncompressed chunks too), so mutations can aim at record heads and lengths.
#[derive(Debug, Clone)]
pub struct Seed {
    /// Where it came from.
    pub name: String,
    /// Its bytes.
    pub bytes: Vec<u8>,
    /// Offsets of record heads (opcode byte; the length follows).
    pub records: Vec<usize>,
    /// Picked for half of the inputs (the built-in flights and bag), however many other
    /// seeds there are.
    pub favoured: bool,
}

impl Seed {
    /// A seed from bytes, with its record map.
    pub fn new(name: impl Into<String>, bytes: Vec<u8>) -> Self {
        let records = record_offsets(&bytes);
        Self {
            name: name.into(),
            bytes,
            records,
            favoured: false,
        }
    }
}

/// Offsets of the record heads of an MCAP file: the top-level records, and the records inside
/// uncompressed chunks.
fn record_offsets(bytes: &[u8]) -> Vec<usize> {
    fn walk(bytes: &[u8], mut at: usize, end: usize, out: &mut Vec<usize>, depth: u8) {
        while at + 9 <= end {
            let Some(head) = bytes.get(at..at + 9) else {
                return;
            };
            let opcode = head[0];
            let len = u64::from_le_bytes(head[1..9].try_into().unwrap_or([0; 8]));
            let Some(body_end) = (at as u64 + 9).checked_add(len) else {
                return;
            };
            if body_end > end as u64 {
                return;
            }
            out.push(at);
            if opcode == 0x06 && depth == 0 {
                // Chunk: 3×u64, u32 CRC, compression string, u64 records length, records.
                let body = at + 9;
                let comp_len_at = body + 28;
                if let Some(c) = bytes.get(comp_len_at..comp_len_at + 4) {
                    let comp_len = u32::from_le_bytes(c.try_into().unwrap_or([0; 4])) as usize;
                    let records_at = comp_len_at + 4 + comp_len + 8;
                    if comp_len == 0 && records_at <= body_end as usize {
                        walk(bytes, records_at, body_end as usize, out, 1);
                    }
                }
            }
            at = body_end as usize;
        }
    }
    let mut out = Vec::new();
    if bytes.len() > 8 {
        walk(bytes, 8, bytes.len(), &mut out, 0);
    }
    out
}

/// The built-in seeds, written into `dir`: three small synthetic flights (zstd chunks;
/// uncompressed chunks; uncompressed with frames and telemetry in one stream) and a bag of
/// raw `sensor_msgs/msg/Image` frames.
pub fn builtin_seeds(dir: &Path) -> anyhow::Result<Vec<Seed>> {
    let mut seeds = Vec::new();
    let layouts = [
        ("flight-zstd.mcap", true, true),
        ("flight-plain.mcap", false, true),
        ("flight-plain-one-stream.mcap", false, false),
    ];
    for (name, zstd, separate_frames) in layouts {
        let path = dir.join(name);
        let options = WriterOptions {
            chunk_size: 2048,
            zstd,
            separate_frames,
        };
        synthetic::write_flight(&path, 24, 6, &options, |truth| {
            // Not a real JPEG (decoding images is the pilot's job): small, varied bytes.
            let mut bytes = b"\xff\xd8\xff\xe0fuzz".to_vec();
            bytes.extend_from_slice(&truth.frame_seq.to_le_bytes());
            bytes
        })?;
        seeds.push(Seed::new(name, std::fs::read(&path)?));
    }
    let bag = raw_image_bag()?;
    std::fs::write(dir.join("raw-image-bag.mcap"), &bag)?;
    seeds.push(Seed::new("raw-image-bag.mcap", bag));
    for seed in &mut seeds {
        seed.favoured = true;
    }
    Ok(seeds)
}

/// A ROS 2 bag of six 4×3 raw frames on `/camera/image` (rgb8, bgr8, mono8), uncompressed.
fn raw_image_bag() -> anyhow::Result<Vec<u8>> {
    let mut out = std::io::Cursor::new(Vec::new());
    {
        let options = mcap::WriteOptions::new()
            .profile("ros2")
            .compression(None)
            .chunk_size(Some(256));
        let mut writer = options.create(&mut out)?;
        let schema = writer.add_schema(
            "sensor_msgs/msg/Image",
            "ros2msg",
            b"std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\nuint32 step\nuint8[] data\n",
        )?;
        let channel = writer.add_channel(schema, "/camera/image", "cdr", &Default::default())?;
        for seq in 0..6u32 {
            let (encoding, channels) = match seq % 3 {
                0 => ("rgb8", 3),
                1 => ("bgr8", 3),
                _ => ("mono8", 1),
            };
            let image = messages::Image {
                header: Header::new(1_000_000_000 + u64::from(seq) * 33_333_333, "camera"),
                height: 3,
                width: 4,
                encoding: encoding.into(),
                is_bigendian: 0,
                step: 4 * channels,
                data: (0..(12 * channels) as u8).collect(),
            };
            let data = messages::encode(&image)?;
            let t = 1_000_000_000 + u64::from(seq) * 33_333_333;
            writer.write_to_known_channel(
                &mcap::records::MessageHeader {
                    channel_id: channel,
                    sequence: seq,
                    log_time: t,
                    publish_time: t,
                },
                &data,
            )?;
        }
        writer.finish()?;
    }
    Ok(out.into_inner())
}

/// Every `.mcap` file under `dir` as a seed (e.g. the conformance files), in name order.
pub fn seeds_from_dir(dir: &Path) -> anyhow::Result<Vec<Seed>> {
    let mut paths = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d)? {
            let path = entry?.path();
            if path.is_dir() {
                stack.push(path);
            } else if path.extension().is_some_and(|e| e == "mcap") {
                paths.push(path);
            }
        }
    }
    paths.sort();
    paths
        .into_iter()
        .map(|p| {
            let name = p.strip_prefix(dir).unwrap_or(&p).display().to_string();
            Ok(Seed::new(name, std::fs::read(&p)?))
        })
        .collect()
}

/// The mutations, named for the report.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Mutation {
    /// One bit flipped.
    BitFlip,
    /// One byte set to a random value.
    Byte,
    /// A run of bytes set to 0x00, 0xff or random.
    Run,
    /// The file cut at a random place.
    Cut,
    /// The file cut at a record head, or inside one.
    CutAtRecord,
    /// A record's length set to an extreme (0, 1, its length ± 1, the file's length, u32::MAX,
    /// 2^63, u64::MAX − 1, u64::MAX).
    RecordLength,
    /// Any 4- or 8-byte field set to an extreme (string, array and CDR lengths).
    Field,
    /// A range replaced by a range of another seed.
    Splice,
    /// A range repeated.
    Duplicate,
    /// A range deleted.
    Delete,
    /// Random bytes inserted.
    Insert,
}

const MUTATIONS: [Mutation; 11] = [
    Mutation::BitFlip,
    Mutation::Byte,
    Mutation::Run,
    Mutation::Cut,
    Mutation::CutAtRecord,
    Mutation::RecordLength,
    Mutation::Field,
    Mutation::Splice,
    Mutation::Duplicate,
    Mutation::Delete,
    Mutation::Insert,
];

/// Input `index` of a run with `seed`: which seed file, the mutations applied, the bytes.
pub fn make_input(seeds: &[Seed], seed: u64, index: u64) -> (usize, Vec<Mutation>, Vec<u8>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ index.wrapping_mul(0x9e37_79b9_7f4a_7c15));
    let favoured: Vec<usize> = (0..seeds.len()).filter(|&i| seeds[i].favoured).collect();
    let pick = if !favoured.is_empty() && favoured.len() < seeds.len() && rng.random() {
        favoured[rng.random_range(0..favoured.len())]
    } else {
        rng.random_range(0..seeds.len())
    };
    let base = &seeds[pick];
    let mut bytes = base.bytes.clone();
    let count = match rng.random_range(0..10) {
        0..=5 => 1,
        6..=8 => 2,
        _ => rng.random_range(3..=6),
    };
    let mut applied = Vec::with_capacity(count);
    for _ in 0..count {
        let mutation = MUTATIONS[rng.random_range(0..MUTATIONS.len())];
        mutate(&mut bytes, mutation, base, seeds, &mut rng);
        applied.push(mutation);
    }
    (pick, applied, bytes)
}

fn extreme_u64(rng: &mut ChaCha8Rng, current: u64, file_len: u64) -> u64 {
    match rng.random_range(0..10) {
        0 => 0,
        1 => 1,
        2 => current.wrapping_add(1),
        3 => current.wrapping_sub(1),
        4 => file_len,
        5 => u64::from(u32::MAX),
        6 => 1 << 63,
        7 => u64::MAX - 1,
        8 => u64::MAX,
        _ => 4 << 30,
    }
}

fn mutate(
    bytes: &mut Vec<u8>,
    mutation: Mutation,
    base: &Seed,
    seeds: &[Seed],
    rng: &mut ChaCha8Rng,
) {
    if bytes.is_empty() {
        bytes.push(rng.random());
        return;
    }
    let len = bytes.len();
    let at = rng.random_range(0..len);
    match mutation {
        Mutation::BitFlip => bytes[at] ^= 1 << rng.random_range(0..8),
        Mutation::Byte => bytes[at] = rng.random(),
        Mutation::Run => {
            let n = rng.random_range(1..=64).min(len - at);
            let fill = rng.random_range(0..3);
            for b in &mut bytes[at..at + n] {
                *b = match fill {
                    0 => 0,
                    1 => 0xff,
                    _ => rng.random(),
                };
            }
        }
        Mutation::Cut => bytes.truncate(at),
        Mutation::CutAtRecord => {
            if let Some(&record) = pick(&base.records, rng) {
                let cut = (record + rng.random_range(0..12)).min(len);
                bytes.truncate(cut);
            } else {
                bytes.truncate(at);
            }
        }
        Mutation::RecordLength => {
            if let Some(&record) = pick(&base.records, rng)
                && record + 9 <= len
            {
                let field = &mut bytes[record + 1..record + 9];
                let current = u64::from_le_bytes(field.try_into().unwrap_or([0; 8]));
                let value = extreme_u64(rng, current, len as u64);
                field.copy_from_slice(&value.to_le_bytes());
            } else {
                bytes[at] ^= 0x80;
            }
        }
        Mutation::Field => {
            if rng.random() && at + 8 <= len {
                let field = &mut bytes[at..at + 8];
                let current = u64::from_le_bytes(field.try_into().unwrap_or([0; 8]));
                let value = extreme_u64(rng, current, len as u64);
                field.copy_from_slice(&value.to_le_bytes());
            } else if at + 4 <= len {
                let value: u32 = match rng.random_range(0..6) {
                    0 => 0,
                    1 => 1,
                    2 => u32::MAX,
                    3 => u32::MAX - 1,
                    4 => len as u32,
                    _ => 1 << 31,
                };
                bytes[at..at + 4].copy_from_slice(&value.to_le_bytes());
            }
        }
        Mutation::Splice => {
            let other = &seeds[rng.random_range(0..seeds.len())].bytes;
            if !other.is_empty() {
                let from = rng.random_range(0..other.len());
                let n = rng.random_range(1..=4096).min(other.len() - from);
                let end = (at + n).min(len);
                bytes.splice(at..end, other[from..from + n].iter().copied());
            }
        }
        Mutation::Duplicate => {
            let n = rng.random_range(1..=4096).min(len - at);
            let copy = bytes[at..at + n].to_vec();
            let to = rng.random_range(0..=len);
            bytes.splice(to..to, copy);
        }
        Mutation::Delete => {
            let n = rng.random_range(1..=4096).min(len - at);
            bytes.drain(at..at + n);
        }
        Mutation::Insert => {
            let n = rng.random_range(1..=64);
            let noise: Vec<u8> = (0..n).map(|_| rng.random()).collect();
            bytes.splice(at..at, noise);
        }
    }
}

fn pick<'a, T>(items: &'a [T], rng: &mut ChaCha8Rng) -> Option<&'a T> {
    (!items.is_empty()).then(|| &items[rng.random_range(0..items.len())])
}

/// What one input did, for the report's counts.
#[derive(Debug, Default, Clone, Copy)]
struct Exercised {
    opened: bool,
    messages: u64,
    problems: u64,
    recovered: bool,
    bag_frames: u64,
    /// What the readers did with the input, coarsely (which opens worked, how the file
    /// ended, the kinds of damage met, how many messages and frames, in powers of two): a new
    /// set of these makes the input a seed of later generations.
    signature: u64,
}

fn bucket(n: u64) -> u32 {
    64 - n.leading_zeros()
}

/// A failure the run found.
#[derive(Debug, Clone, Serialize)]
pub struct Failure {
    /// Input number.
    pub index: u64,
    /// Seed file it was made from.
    pub seed_file: String,
    /// Mutations applied.
    pub mutations: Vec<Mutation>,
    /// `panic`, `hang` or `oracle`.
    pub kind: String,
    /// What happened.
    pub detail: String,
    /// Where the input was saved, when a directory for failures was given.
    pub saved: Option<PathBuf>,
}

/// A run's figures.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    /// Random seed of the run.
    pub seed: u64,
    /// Inputs tried.
    pub inputs: u64,
    /// Seed files.
    pub seed_files: usize,
    /// Inputs that opened as a flight log (either way).
    pub opened: u64,
    /// Inputs refused on opening with one error (not MCAP, nothing readable).
    pub refused: u64,
    /// Inputs recovered into a complete file.
    pub recovered: u64,
    /// Messages read in all.
    pub messages_read: u64,
    /// Problems (damage) reported in all.
    pub problems_reported: u64,
    /// Frames the bag source delivered in all.
    pub bag_frames: u64,
    /// Panics, hangs and oracle failures.
    pub failures: Vec<Failure>,
    /// Slowest input, ms.
    pub slowest_input_ms: f64,
    /// Wall time of the run, s.
    pub seconds: f64,
    /// Peak resident memory of the process (VmHWM), MiB.
    pub peak_rss_mib: f64,
    /// Peak virtual memory of the process (VmPeak), MiB: a reservation sized by a hostile
    /// length shows here even when its pages are never touched.
    pub peak_virtual_mib: f64,
    /// Mutants that behaved in a new way and became seeds.
    pub grown_seeds: usize,
    /// Distinct behaviours (outcome signatures) seen.
    pub behaviours: usize,
}

/// How to run.
#[derive(Debug, Clone)]
pub struct Config {
    /// Random seed.
    pub seed: u64,
    /// Inputs to try (from `first`).
    pub inputs: u64,
    /// First input number.
    pub first: u64,
    /// Worker threads.
    pub jobs: usize,
    /// An input taking longer than this is a hang.
    pub hang_limit: Duration,
    /// Where to save failing inputs (none: not saved).
    pub save_failures: Option<PathBuf>,
    /// Inputs per generation; after each, the inputs whose behaviour (the readers' outcome
    /// signature) was new join the seeds of the next generations (at most 2 000 of them), so
    /// mutants of mutants reach further. 0: one generation, the seeds alone.
    pub generation: u64,
}

/// Mutants kept as seeds at most.
const MAX_GROWN_SEEDS: usize = 2_000;

/// Reads everything `path` holds through every reader: opened through the summary and front
/// to back, every message, every frame, every decoded message, every attachment; recovered
/// into `scratch`, the output checked; flown as a bag source on both image topics.
fn exercise(path: &Path, scratch: &Path) -> Result<Exercised, String> {
    let mut done = Exercised::default();
    let mut features = std::collections::BTreeSet::new();
    let kind =
        |features: &mut std::collections::BTreeSet<String>, what: &str, e: &flightlog::Error| {
            match e.problem() {
                Some(p) => features.insert(format!("{what}:{}", p.kind)),
                None => features.insert(format!("{what}:error")),
            };
        };
    for linear in [false, true] {
        let opened = if linear {
            FlightLog::open_linear(path)
        } else {
            FlightLog::open(path)
        };
        let log = match opened {
            Ok(log) => log,
            Err(e) => {
                let first = e
                    .to_string()
                    .split(':')
                    .nth(1)
                    .unwrap_or_default()
                    .trim()
                    .split(' ')
                    .take(3)
                    .collect::<Vec<_>>()
                    .join(" ");
                features.insert(format!("open:{linear}:{first}"));
                continue;
            }
        };
        done.opened = true;
        features.insert(format!(
            "integrity:{linear}:{:?}",
            std::mem::discriminant(log.integrity())
        ));
        if let flightlog::Integrity::Truncated { kind, .. } = log.integrity() {
            features.insert(format!("truncated:{linear}:{kind}"));
        }
        features.insert(format!("indexed:{}", log.is_indexed()));
        features.insert(format!("channels:{}", bucket(log.channels().len() as u64)));
        for p in log.problems() {
            features.insert(format!("problem:{}", p.kind));
        }
        let _ = log.metadata();
        for info in log.attachments() {
            if let Err(e) = log.read_attachment(info) {
                kind(&mut features, "attachment", &e);
            }
        }
        if let Ok(messages) = log.messages(None) {
            let mut n = 0;
            for item in messages {
                match item {
                    Ok(_) => n += 1,
                    Err(e) => {
                        done.problems += 1;
                        kind(&mut features, "messages", &e);
                    }
                }
            }
            done.messages += n;
            features.insert(format!("messages:{linear}:{}", bucket(n)));
        }
        if let Ok(decoded) = log.decoded(None) {
            for item in decoded {
                if let Err(e) = item {
                    done.problems += 1;
                    kind(&mut features, "decoded", &e);
                }
            }
        }
        if let Ok((rows, problems)) = log.frames(true) {
            done.problems += problems.len() as u64;
            features.insert(format!("frames:{}", bucket(rows.len() as u64)));
            for p in problems {
                features.insert(format!("frames:{}", p.kind));
            }
        }
        if let Ok((_, problems)) = log.survey(|_, _| {}) {
            done.problems += problems.len() as u64;
        }
        if let Ok(estimates) = log.read::<messages::CblEstimate>() {
            estimates.for_each(drop);
        }
    }
    let output = scratch.join("recovered.mcap");
    let _ = std::fs::remove_file(&output);
    if let Ok(report) = flightlog::recover(path, &output) {
        let back = FlightLog::open(&output)
            .map_err(|e| format!("recover wrote a file that does not open: {e}"))?;
        if !back.integrity().is_complete() {
            return Err(format!(
                "recover wrote an incomplete file: {:?}",
                back.integrity()
            ));
        }
        let copied = report.messages_recovered();
        let mut read = 0u64;
        for item in back
            .messages(None)
            .map_err(|e| format!("recovered file: {e}"))?
        {
            item.map_err(|e| format!("the recovered file is damaged: {e}"))?;
            read += 1;
        }
        if read != copied || back.message_count() != copied {
            return Err(format!(
                "recover says it copied {copied} messages; the output holds {read} (summary: {})",
                back.message_count()
            ));
        }
        done.recovered = true;
        features.insert(format!("recovered:{}", bucket(copied)));
        for p in &report.problems {
            features.insert(format!("recover:{}", p.kind));
        }
    }
    for topic in [messages::TOPIC_IMAGE, "/camera/image"] {
        if let Ok(mut source) = flightloop::BagSource::open(path, topic, 75) {
            // A bag's frames are bounded by the file's size; the cap only guards the fuzzer.
            let (mut frames, mut damage) = (0u64, 0u64);
            for _ in 0..100_000 {
                match source.next_frame() {
                    Ok(Some(_)) => frames += 1,
                    Ok(None) | Err(_) => break,
                }
                damage += source.take_damage().len() as u64;
            }
            done.bag_frames += frames;
            features.insert(format!("bag:{topic}:{}:{}", bucket(frames), bucket(damage)));
        }
    }
    use std::hash::{Hash, Hasher};
    let mut hasher = std::collections::hash_map::DefaultHasher::new();
    features.hash(&mut hasher);
    done.signature = hasher.finish();
    Ok(done)
}

/// Reads one file through every reader as the fuzzer reads each input: what it found, or the
/// failure (a panic, a wrong recovery).
pub fn exercise_file(path: &Path) -> Result<String, String> {
    let scratch = tempfile::tempdir().map_err(|e| e.to_string())?;
    let copy = scratch.path().join("input.mcap");
    std::fs::copy(path, &copy).map_err(|e| e.to_string())?;
    match catch_unwind(AssertUnwindSafe(|| exercise(&copy, scratch.path()))) {
        Ok(Ok(x)) => Ok(format!(
            "opened {}, {} messages, {} problems, recovered {}, {} bag frames",
            x.opened, x.messages, x.problems, x.recovered, x.bag_frames
        )),
        Ok(Err(oracle)) => Err(oracle),
        Err(_) => Err("panic (see the message above)".into()),
    }
}

/// The process's peak resident memory, MiB (0 where /proc is not there).
pub fn peak_rss_mib() -> f64 {
    proc_status_mib("VmHWM:")
}

/// The process's peak virtual memory, MiB (0 where /proc is not there).
pub fn peak_virtual_mib() -> f64 {
    proc_status_mib("VmPeak:")
}

fn proc_status_mib(key: &str) -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with(key))
                .and_then(|l| l.split_whitespace().nth(1))
                .and_then(|kb| kb.parse::<f64>().ok())
        })
        .map_or(0.0, |kb| kb / 1024.0)
}

thread_local! {
    static LAST_PANIC: std::cell::RefCell<Option<String>> = const { std::cell::RefCell::new(None) };
}

/// Runs the fuzzer. `progress` is called after each input with the number done.
pub fn run(
    seeds: &[Seed],
    config: &Config,
    progress: &(dyn Fn(u64) + Sync),
) -> anyhow::Result<Report> {
    anyhow::ensure!(!seeds.is_empty(), "no seed files");
    let scratch = tempfile::tempdir()?;
    let started = Instant::now();
    let end = config.first + config.inputs;
    let generation = if config.generation == 0 {
        config.inputs.max(1)
    } else {
        config.generation
    };
    let mut pool: Vec<Seed> = seeds.to_vec();
    let mut behaviours = std::collections::BTreeSet::new();
    let mut grown = 0usize;
    let done = AtomicU64::new(0);
    let failures = Mutex::new(Vec::new());
    let totals = Mutex::new((0u64, 0u64, 0u64, 0u64, 0u64, 0u64));
    let slowest_ns = AtomicU64::new(0);
    let jobs = config.jobs.max(1);
    // Per worker: the input it is on and when it started (ns since `started`, 0: idle).
    let busy: Arc<Vec<(AtomicU64, AtomicU64)>> = Arc::new(
        (0..jobs)
            .map(|_| (AtomicU64::new(0), AtomicU64::new(0)))
            .collect(),
    );
    let stop = AtomicBool::new(false);
    let hung = AtomicUsize::new(usize::MAX);

    let previous_hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(|info| {
        let location = info
            .location()
            .map(|l| format!(" at {}:{}", l.file(), l.line()))
            .unwrap_or_default();
        let message = info
            .payload()
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| info.payload().downcast_ref::<String>().cloned())
            .unwrap_or_default();
        LAST_PANIC.with(|p| *p.borrow_mut() = Some(format!("{message}{location}")));
    }));

    let save = |index: u64, bytes: &[u8]| -> Option<PathBuf> {
        let dir = config.save_failures.as_ref()?;
        std::fs::create_dir_all(dir).ok()?;
        let path = dir.join(format!("fuzz-{}-{index}.mcap", config.seed));
        std::fs::write(&path, bytes).ok()?;
        Some(path)
    };

    let mut gen_start = config.first;
    while gen_start < end {
        let gen_end = (gen_start + generation).min(end);
        let target = done.load(Ordering::Relaxed) + (gen_end - gen_start);
        let next = AtomicU64::new(gen_start);
        let signatures = Mutex::new(Vec::new());
        let seeds: &[Seed] = &pool;
        std::thread::scope(|scope| {
            for worker in 0..jobs {
                let (next, done, failures, totals, slowest_ns, busy, stop, signatures) = (
                    &next,
                    &done,
                    &failures,
                    &totals,
                    &slowest_ns,
                    &busy,
                    &stop,
                    &signatures,
                );
                let scratch = scratch.path().join(format!("worker-{worker}"));
                let save = &save;
                scope.spawn(move || {
                    if std::fs::create_dir_all(&scratch).is_err() {
                        return;
                    }
                    let input_path = scratch.join("input.mcap");
                    loop {
                        if stop.load(Ordering::Relaxed) {
                            return;
                        }
                        let index = next.fetch_add(1, Ordering::Relaxed);
                        if index >= gen_end {
                            return;
                        }
                        let (seed_index, mutations, bytes) = make_input(seeds, config.seed, index);
                        if std::fs::write(&input_path, &bytes).is_err() {
                            return;
                        }
                        let t0 = Instant::now();
                        busy[worker].0.store(index, Ordering::Relaxed);
                        busy[worker]
                            .1
                            .store(started.elapsed().as_nanos() as u64 + 1, Ordering::Relaxed);
                        let result =
                            catch_unwind(AssertUnwindSafe(|| exercise(&input_path, &scratch)));
                        busy[worker].1.store(0, Ordering::Relaxed);
                        let took = t0.elapsed().as_nanos() as u64;
                        slowest_ns.fetch_max(took, Ordering::Relaxed);
                        let failure = |kind: &str, detail: String| Failure {
                            index,
                            seed_file: seeds[seed_index].name.clone(),
                            mutations: mutations.clone(),
                            kind: kind.to_string(),
                            detail,
                            saved: save(index, &bytes),
                        };
                        match result {
                            Ok(Ok(x)) => {
                                if let Ok(mut s) = signatures.lock() {
                                    s.push((index, x.signature));
                                }
                                if let Ok(mut t) = totals.lock() {
                                    t.0 += u64::from(x.opened);
                                    t.1 += u64::from(!x.opened);
                                    t.2 += u64::from(x.recovered);
                                    t.3 += x.messages;
                                    t.4 += x.problems;
                                    t.5 += x.bag_frames;
                                }
                            }
                            Ok(Err(oracle)) => {
                                if let Ok(mut f) = failures.lock() {
                                    f.push(failure("oracle", oracle));
                                }
                            }
                            Err(_) => {
                                let detail = LAST_PANIC
                                    .with(|p| p.borrow_mut().take())
                                    .unwrap_or_else(|| "panic".into());
                                if let Ok(mut f) = failures.lock() {
                                    f.push(failure("panic", detail));
                                }
                            }
                        }
                        progress(done.fetch_add(1, Ordering::Relaxed) + 1);
                    }
                });
            }
            // The watchdog: an input running past the hang limit stops the run.
            let (busy, stop, hung, done) = (&busy, &stop, &hung, &done);
            scope.spawn(move || {
                while done.load(Ordering::Relaxed) < target && !stop.load(Ordering::Relaxed) {
                    std::thread::sleep(Duration::from_millis(50));
                    let now = started.elapsed().as_nanos() as u64;
                    for (worker, (_, since)) in busy.iter().enumerate() {
                        let since = since.load(Ordering::Relaxed);
                        if since != 0
                            && Duration::from_nanos(now.saturating_sub(since)) > config.hang_limit
                        {
                            hung.store(worker, Ordering::Relaxed);
                            stop.store(true, Ordering::Relaxed);
                            return;
                        }
                    }
                }
            });
            // A hung worker never returns: report it and leave the process to the caller.
            loop {
                std::thread::sleep(Duration::from_millis(50));
                let worker = hung.load(Ordering::Relaxed);
                if worker != usize::MAX {
                    let index = busy[worker].0.load(Ordering::Relaxed);
                    let (seed_index, mutations, bytes) = make_input(seeds, config.seed, index);
                    let report = Failure {
                        index,
                        seed_file: seeds[seed_index].name.clone(),
                        mutations,
                        kind: "hang".into(),
                        detail: format!("still running after {:?}", config.hang_limit),
                        saved: save(index, &bytes),
                    };
                    eprintln!(
                        "cbl-fuzz: HANG: {}",
                        serde_json::to_string(&report).unwrap_or_default()
                    );
                    std::process::exit(101);
                }
                if done.load(Ordering::Relaxed) >= target {
                    break;
                }
            }
        });
        // Inputs that behaved in a new way become seeds, in input order (so the run does not
        // depend on the number of threads).
        let mut signatures = signatures
            .into_inner()
            .map_err(|_| anyhow::anyhow!("poisoned"))?;
        signatures.sort_unstable();
        let mut new_seeds = Vec::new();
        for (index, signature) in signatures {
            if behaviours.insert(signature) && config.generation > 0 && grown < MAX_GROWN_SEEDS {
                let (_, _, bytes) = make_input(seeds, config.seed, index);
                let mut seed = Seed::new(format!("mutant-{index}"), bytes);
                seed.favoured = true;
                new_seeds.push(seed);
                grown += 1;
            }
        }
        pool.extend(new_seeds);
        gen_start = gen_end;
    }
    std::panic::set_hook(previous_hook);

    let (opened, refused, recovered, messages_read, problems_reported, bag_frames) =
        *totals.lock().map_err(|_| anyhow::anyhow!("poisoned"))?;
    let mut failures = failures
        .into_inner()
        .map_err(|_| anyhow::anyhow!("poisoned"))?;
    failures.sort_by_key(|f| f.index);
    Ok(Report {
        seed: config.seed,
        inputs: config.inputs,
        seed_files: seeds.len(),
        opened,
        refused,
        recovered,
        messages_read,
        problems_reported,
        bag_frames,
        failures,
        slowest_input_ms: slowest_ns.load(Ordering::Relaxed) as f64 / 1e6,
        seconds: started.elapsed().as_secs_f64(),
        peak_rss_mib: peak_rss_mib(),
        peak_virtual_mib: peak_virtual_mib(),
        grown_seeds: grown,
        behaviours: behaviours.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inputs_depend_on_seed_and_index_only() {
        let dir = tempfile::tempdir().unwrap();
        let seeds = builtin_seeds(dir.path()).unwrap();
        assert_eq!(make_input(&seeds, 7, 42), make_input(&seeds, 7, 42));
        assert_ne!(make_input(&seeds, 7, 42).2, make_input(&seeds, 7, 43).2);
    }

    #[test]
    fn the_record_map_reaches_inside_uncompressed_chunks() {
        let dir = tempfile::tempdir().unwrap();
        let seeds = builtin_seeds(dir.path()).unwrap();
        let zstd = &seeds[0];
        let plain = &seeds[1];
        assert!(
            plain.records.len() > 2 * zstd.records.len(),
            "{} vs {}",
            plain.records.len(),
            zstd.records.len()
        );
        for &at in &plain.records {
            let opcode = plain.bytes[at];
            assert!(
                (0x01..=0x0f).contains(&opcode),
                "record at {at}: {opcode:#x}"
            );
        }
    }

    #[test]
    fn the_seeds_read_cleanly() {
        let dir = tempfile::tempdir().unwrap();
        for seed in builtin_seeds(dir.path()).unwrap() {
            let path = dir.path().join(&seed.name);
            let done = exercise(&path, dir.path()).unwrap();
            assert!(done.opened && done.recovered, "{}", seed.name);
            assert_eq!(done.problems, 0, "{}", seed.name);
            assert!(
                done.bag_frames > 0,
                "{}: the bag source delivers frames",
                seed.name
            );
        }
    }
}
