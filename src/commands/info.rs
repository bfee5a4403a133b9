//! `cbl info`: what a flight log holds and whether it is whole.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::Result;
use flightlog::messages::{self, Message};
use flightlog::{FlightLog, Integrity};
use serde::Serialize;

use crate::shared::Outcome;
use crate::shared::output::{bytes, one_line, print_json, table};
use crate::shared::terminal::{errln, escape, outln};

/// Summarise flight logs: duration, topics, rates, frames, metadata, models, integrity.
#[derive(clap::Args)]
pub struct Args {
    /// Flight logs (MCAP files).
    #[arg(required = true, value_name = "FILE")]
    files: Vec<PathBuf>,
    /// Print a JSON array with one object per file instead of the human report.
    #[arg(long)]
    json: bool,
}

#[derive(Serialize)]
struct TopicReport {
    topic: String,
    schema: String,
    message_count: u64,
    rate_hz: Option<f64>,
    first_log_time_ns: Option<u64>,
    last_log_time_ns: Option<u64>,
    bytes_min: u64,
    bytes_mean: f64,
    bytes_max: u64,
}

#[derive(Serialize, Default)]
struct FrameReport {
    count: u64,
    formats: BTreeMap<String, u64>,
    /// "WIDTHxHEIGHT" → frames of that size.
    dimensions: BTreeMap<String, u64>,
    undecodable: u64,
    bytes_min: u64,
    bytes_mean: f64,
    bytes_max: u64,
}

#[derive(Serialize)]
struct ModelReport {
    role: String,
    file: String,
    sha256: String,
    input_shape: String,
    output_shape: String,
}

#[derive(Serialize)]
struct ProblemReport {
    offset: u64,
    kind: &'static str,
    what: String,
}

#[derive(Serialize)]
struct FileReport {
    path: PathBuf,
    file_bytes: u64,
    /// `complete`, `summary_missing` or `truncated`.
    integrity: &'static str,
    integrity_detail: Option<String>,
    truncated_at: Option<u64>,
    /// The kind of damage the file stops at (`truncated`, `unfinished`, `bad_record`, …).
    truncated_kind: Option<&'static str>,
    indexed: bool,
    chunk_count: u64,
    compression: Vec<String>,
    message_count: u64,
    start_time_ns: Option<u64>,
    end_time_ns: Option<u64>,
    duration_s: f64,
    topics: Vec<TopicReport>,
    frames: FrameReport,
    /// Metadata records by name (the last of a repeated name).
    metadata: BTreeMap<String, BTreeMap<String, String>>,
    /// Metadata records in the file, repeated names included.
    metadata_count: usize,
    attachments: Vec<AttachmentReport>,
    models: Vec<ModelReport>,
    /// The inference platform that computed the estimates, and whether this machine computes
    /// the same bits (docs/DETERMINISM.md).
    inference: Option<InferenceReport>,
    problems: Vec<ProblemReport>,
    /// Problems per kind.
    problem_counts: BTreeMap<&'static str, usize>,
}

#[derive(Serialize)]
struct InferenceReport {
    engine: String,
    version: String,
    kernels: String,
    threads: u32,
    cpu: String,
    bits: String,
    /// This machine's `bits` for the same engine.
    here: String,
    /// Whether a replay here through the flight's own models gives its estimates bit for bit.
    same_bits_here: bool,
}

#[derive(Serialize)]
struct AttachmentReport {
    name: String,
    media_type: String,
    log_time_ns: u64,
    create_time_ns: u64,
    bytes: u64,
    offset: u64,
}

#[derive(Serialize)]
#[serde(untagged)]
enum Entry {
    Report(Box<FileReport>),
    Failed { path: PathBuf, error: String },
}

/// Runs `cbl info`.
pub fn run(args: Args) -> Result<Outcome> {
    let mut entries = Vec::new();
    let mut outcome = Outcome::Clean;
    let mut failed = 0;
    for path in &args.files {
        match report(path) {
            Ok(report) => {
                if report.integrity != "complete" || !report.problems.is_empty() {
                    outcome = Outcome::DataLost;
                    errln!("cbl: {}", damage_line(&report));
                }
                if !args.json {
                    print_human(&report);
                }
                entries.push(Entry::Report(Box::new(report)));
            }
            Err(error) => {
                failed += 1;
                let line = one_line(&error);
                errln!("cbl: {line}");
                entries.push(Entry::Failed {
                    path: path.clone(),
                    error: line,
                });
            }
        }
    }
    if args.json {
        print_json(&entries)?;
    }
    if failed > 0 {
        if args.files.len() > 1 {
            errln!(
                "cbl: {failed} of {} files could not be read",
                args.files.len()
            );
        }
        return Ok(Outcome::Failed);
    }
    Ok(outcome)
}

fn damage_line(report: &FileReport) -> String {
    let path = report.path.display();
    let what = match (report.integrity, &report.integrity_detail) {
        ("truncated", Some(detail)) => format!(
            "truncated at byte {} of {}: {detail}",
            report.truncated_at.unwrap_or(0),
            report.file_bytes
        ),
        ("summary_missing", Some(detail)) => format!("no usable summary ({detail})"),
        _ => format!("{} damaged part(s) skipped", report.problems.len()),
    };
    format!(
        "{path}: {what}; {} messages in {} readable chunks recovered; \
         `cbl recover {path} -o FIXED.mcap` writes a complete copy",
        report.message_count, report.chunk_count
    )
}

fn report(path: &Path) -> Result<FileReport> {
    let log = FlightLog::open(path)?;
    let mut frames = FrameReport::default();
    let mut undecodable = Vec::new();
    let (topics, mut problems) = log.survey(|_, raw| {
        // Every message of ours is decoded, as every command decodes it: one that does not is
        // damage here too.
        let decoded = match log.decode(raw) {
            None => return,
            Some(Ok(message)) => message,
            Some(Err(e)) => {
                if let Some(problem) = e.problem() {
                    undecodable.push(problem);
                }
                if log
                    .channels()
                    .get(&raw.channel_id)
                    .map(|c| c.topic.as_str())
                    == Some(messages::TOPIC_IMAGE)
                {
                    frames.undecodable += 1;
                }
                return;
            }
        };
        if let Message::Image(image) = decoded {
            let size = image.data.len() as u64;
            frames.bytes_min = if frames.count == 0 {
                size
            } else {
                frames.bytes_min.min(size)
            };
            frames.bytes_max = frames.bytes_max.max(size);
            frames.bytes_mean += size as f64;
            frames.count += 1;
            *frames.formats.entry(image.format.clone()).or_default() += 1;
            let dims = image::ImageReader::new(std::io::Cursor::new(&image.data))
                .with_guessed_format()
                .ok()
                .and_then(|r| r.into_dimensions().ok());
            match dims {
                Some((w, h)) => *frames.dimensions.entry(format!("{w}x{h}")).or_default() += 1,
                None => frames.undecodable += 1,
            }
        }
    })?;
    problems.extend(undecodable);
    problems.sort_by_key(|p| p.offset);
    if frames.count > 0 {
        frames.bytes_mean /= frames.count as f64;
    }
    let start = topics
        .iter()
        .filter_map(|t| t.log_time_range_ns)
        .map(|r| r.0)
        .min();
    let end = topics
        .iter()
        .filter_map(|t| t.log_time_range_ns)
        .map(|r| r.1)
        .max();
    let duration_s = match (start, end) {
        (Some(a), Some(b)) => (b - a) as f64 * 1e-9,
        _ => 0.0,
    };
    let topics = topics
        .into_iter()
        .map(|t| {
            let rate_hz = t.log_time_range_ns.and_then(|(a, b)| {
                (t.message_count > 1 && b > a)
                    .then(|| (t.message_count - 1) as f64 / ((b - a) as f64 * 1e-9))
            });
            TopicReport {
                topic: t.channel.topic,
                schema: t.channel.schema_name,
                message_count: t.message_count,
                rate_hz,
                first_log_time_ns: t.log_time_range_ns.map(|r| r.0),
                last_log_time_ns: t.log_time_range_ns.map(|r| r.1),
                bytes_min: t.bytes_min,
                bytes_mean: if t.message_count > 0 {
                    t.bytes_total as f64 / t.message_count as f64
                } else {
                    0.0
                },
                bytes_max: t.bytes_max,
            }
        })
        .collect::<Vec<_>>();
    let (integrity, detail, truncated_at, truncated_kind) = match log.integrity() {
        Integrity::Complete => ("complete", None, None, None),
        Integrity::SummaryMissing { reason } => {
            ("summary_missing", Some(reason.clone()), None, None)
        }
        Integrity::Truncated {
            offset,
            kind,
            reason,
        } => (
            "truncated",
            Some(reason.clone()),
            Some(*offset),
            Some(kind.as_str()),
        ),
    };
    let mut problem_counts = BTreeMap::new();
    for p in &problems {
        *problem_counts.entry(p.kind.as_str()).or_insert(0) += 1;
    }
    let inference = log
        .metadata()
        .pilot
        .and_then(|p| p.inference)
        .map(|i| {
            let here = pilot::EngineKind::of_recorded(&i)
                .map(|k| pilot::platform_here(k).bits)
                .unwrap_or_default();
            InferenceReport {
                same_bits_here: !here.is_empty() && here == i.bits,
                here,
                engine: i.engine,
                version: i.version,
                kernels: i.kernels,
                threads: i.threads,
                cpu: i.cpu,
                bits: i.bits,
            }
        });
    let models = log
        .metadata()
        .pilot
        .map(|p| p.models)
        .unwrap_or_default()
        .into_iter()
        .map(|m| ModelReport {
            role: m.role,
            file: m.file,
            sha256: m.sha256,
            input_shape: m.input_shape,
            output_shape: m.output_shape,
        })
        .collect();
    let mut metadata = BTreeMap::new();
    for (name, map) in log.metadata_records() {
        metadata.insert(name.clone(), map.clone());
    }
    Ok(FileReport {
        path: path.to_path_buf(),
        file_bytes: log.file_len(),
        integrity,
        integrity_detail: detail,
        truncated_at,
        truncated_kind,
        indexed: log.is_indexed(),
        chunk_count: log.chunk_count(),
        compression: log.compression().to_vec(),
        message_count: topics.iter().map(|t| t.message_count).sum(),
        start_time_ns: start,
        end_time_ns: end,
        duration_s,
        topics,
        frames,
        metadata,
        metadata_count: log.metadata_records().len(),
        attachments: log
            .attachments()
            .iter()
            .map(|a| AttachmentReport {
                name: a.name.clone(),
                media_type: a.media_type.clone(),
                log_time_ns: a.log_time_ns,
                create_time_ns: a.create_time_ns,
                bytes: a.data_len,
                offset: a.offset,
            })
            .collect(),
        models,
        inference,
        problems: problems
            .into_iter()
            .map(|p| ProblemReport {
                offset: p.offset,
                kind: p.kind.as_str(),
                what: p.what,
            })
            .collect(),
        problem_counts,
    })
}

fn seconds(ns: u64) -> String {
    format!("{}.{:09}", ns / 1_000_000_000, ns % 1_000_000_000)
}

fn print_human(r: &FileReport) {
    outln!("{}", r.path.display());
    let status = match (r.integrity, &r.integrity_detail) {
        ("complete", _) if r.indexed => "complete, indexed".to_string(),
        ("complete", _) => {
            "complete (read front to back: the summary does not index it all)".to_string()
        }
        ("truncated", Some(d)) => format!(
            "TRUNCATED at byte {} of {} ({})",
            r.truncated_at.unwrap_or(0),
            r.file_bytes,
            escape(d)
        ),
        (_, Some(d)) => format!("no summary ({}); data section whole", escape(d)),
        _ => r.integrity.to_string(),
    };
    outln!("  integrity  {status}");
    let compression: Vec<&str> = r
        .compression
        .iter()
        .map(|c| if c.is_empty() { "none" } else { c.as_str() })
        .collect();
    outln!(
        "  size       {} in {} chunks ({})",
        bytes(r.file_bytes as f64),
        r.chunk_count,
        if compression.is_empty() {
            "no chunks".to_string()
        } else {
            compression.join(", ")
        }
    );
    match (r.start_time_ns, r.end_time_ns) {
        (Some(a), Some(b)) => outln!(
            "  duration   {:.3} s   (log time {} → {})",
            r.duration_s,
            seconds(a),
            seconds(b)
        ),
        _ => outln!("  duration   no messages"),
    }
    outln!("  messages   {}", r.message_count);
    let mut topics = table(&["topic", "type", "messages", "rate", "mean size"]);
    for t in &r.topics {
        topics.add_row(vec![
            t.topic.clone(),
            t.schema.clone(),
            t.message_count.to_string(),
            t.rate_hz
                .map(|h| format!("{h:.2} Hz"))
                .unwrap_or_else(|| "-".into()),
            bytes(t.bytes_mean),
        ]);
    }
    for line in topics.to_string().lines() {
        outln!("  {line}");
    }
    if r.frames.count > 0 {
        let dims: Vec<String> = r
            .frames
            .dimensions
            .iter()
            .map(|(d, n)| format!("{d} ×{n}"))
            .collect();
        let formats: Vec<String> = r
            .frames
            .formats
            .keys()
            .map(|f| escape(f).into_owned())
            .collect();
        outln!(
            "  frames     {} {} [{}], {} min / {} mean / {} max{}",
            r.frames.count,
            formats.join("+"),
            dims.join(", "),
            bytes(r.frames.bytes_min as f64),
            bytes(r.frames.bytes_mean),
            bytes(r.frames.bytes_max as f64),
            if r.frames.undecodable > 0 {
                format!(", {} not decodable", r.frames.undecodable)
            } else {
                String::new()
            }
        );
    }
    if !r.models.is_empty() {
        outln!("  models");
        for m in &r.models {
            outln!(
                "    {:<9} {}  sha256 {}  in {} out {}",
                escape(&m.role),
                escape(&m.file),
                escape(&m.sha256),
                escape(&m.input_shape),
                escape(&m.output_shape)
            );
        }
    }
    if let Some(i) = &r.inference {
        outln!(
            "  inference  {} {} ({} kernels, {} thread{}){}",
            escape(&i.engine),
            escape(&i.version),
            escape(&i.kernels),
            i.threads,
            if i.threads == 1 { "" } else { "s" },
            if i.cpu.is_empty() {
                String::new()
            } else {
                format!(" on {}", escape(&i.cpu))
            }
        );
        outln!(
            "             bits {}: {}",
            escape(&i.bits),
            if i.same_bits_here {
                "a replay here gives these estimates bit for bit".to_string()
            } else {
                format!(
                    "this machine computes {}; a replay here compares within tolerance",
                    escape(&i.here)
                )
            }
        );
    } else if !r.models.is_empty() {
        outln!("  inference  not recorded (flights before it was recorded ran ONNX Runtime); a replay compares within tolerance");
    }
    if !r.metadata.is_empty() {
        outln!("  metadata");
        for (name, map) in &r.metadata {
            outln!("    {}", escape(name));
            for (k, v) in map {
                let v = if v.contains('\n') {
                    format!("({} lines)", v.lines().count())
                } else {
                    escape(v).into_owned()
                };
                outln!("      {:<22} {v}", escape(k));
            }
        }
    }
    if !r.attachments.is_empty() {
        outln!("  attachments");
        for a in &r.attachments {
            outln!(
                "    {:<24} {:<24} {} bytes  log time {}",
                escape(&a.name),
                escape(&a.media_type),
                a.bytes,
                a.log_time_ns
            );
        }
    }
    for p in &r.problems {
        outln!(
            "  DAMAGE     byte {} ({}): {}",
            p.offset,
            p.kind,
            escape(&p.what)
        );
    }
}
