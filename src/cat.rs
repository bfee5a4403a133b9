//! `cbl cat`: every message of a flight log, decoded, one per line.

use std::io::Write;
use std::path::PathBuf;

use anyhow::{Context, Result};
use flightlog::messages::{self, *};
use flightlog::{FlightLog, RawMessage};
use serde::Serialize;
use serde_json::{Value, json};
use sha2::Digest;

use crate::Outcome;

/// Arguments of `cbl cat`.
#[derive(clap::Args)]
pub struct Args {
    /// A flight log.
    #[arg(value_name = "FILE")]
    file: PathBuf,
    /// Only these topics (repeatable).
    #[arg(long = "topic", value_name = "TOPIC")]
    topics: Vec<String>,
    /// JSON Lines: {"topic", "log_time_ns", "sequence", "message"}; images as size and sha256.
    #[arg(long)]
    json: bool,
}

fn to_value<M: serde::de::DeserializeOwned + Serialize>(raw: &RawMessage) -> Result<Value> {
    let message: M = messages::decode(&raw.data)?;
    Ok(serde_json::to_value(message)?)
}

/// The decoded message as JSON, or `None` for a topic this toolkit does not know.
fn decode(topic: &str, raw: &RawMessage) -> Result<Option<Value>> {
    Ok(Some(match topic {
        TOPIC_IMAGE => {
            let image: CompressedImage = messages::decode(&raw.data)?;
            json!({
                "header": image.header,
                "format": image.format,
                "data_len": image.data.len(),
                "data_sha256": flightlog::hex(&sha2::Sha256::digest(&image.data)),
            })
        }
        TOPIC_ESTIMATE => to_value::<CblEstimate>(raw)?,
        TOPIC_COMMAND => to_value::<ControlCommand>(raw)?,
        TOPIC_TIMING => to_value::<StageTiming>(raw)?,
        TOPIC_EVENT => to_value::<FlightEvent>(raw)?,
        TOPIC_TRUTH => to_value::<TruthState>(raw)?,
        _ => return Ok(None),
    }))
}

/// Runs `cbl cat`.
pub fn run(args: Args) -> Result<Outcome> {
    let log = FlightLog::open(&args.file)?;
    let topics: Vec<&str> = args.topics.iter().map(String::as_str).collect();
    for topic in &topics {
        if log.channel_by_topic(topic).is_none() {
            anyhow::bail!("{}: no topic {topic}", args.file.display());
        }
    }
    let filter = (!topics.is_empty()).then_some(topics.as_slice());
    let mut outcome = if log.integrity().is_complete() {
        Outcome::Clean
    } else {
        Outcome::DataLost
    };
    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::new(stdout.lock());
    for item in log.messages(filter)? {
        let raw = match item {
            Ok(raw) => raw,
            Err(e) => {
                eprintln!("cbl: {e}");
                outcome = Outcome::DataLost;
                continue;
            }
        };
        let topic = log
            .channels()
            .get(&raw.channel_id)
            .map(|c| c.topic.as_str())
            .unwrap_or("?");
        let message = decode(topic, &raw).with_context(|| {
            format!(
                "{}: {topic} message {} at log time {} ns",
                args.file.display(),
                raw.sequence,
                raw.log_time_ns
            )
        })?;
        let message = message.unwrap_or_else(|| json!({ "cdr_bytes": raw.data.len() }));
        let written = if args.json {
            let line = json!({
                "topic": topic,
                "log_time_ns": raw.log_time_ns,
                "sequence": raw.sequence,
                "message": message,
            });
            writeln!(out, "{line}")
        } else {
            writeln!(
                out,
                "{}.{:09} {topic} #{} {message}",
                raw.log_time_ns / 1_000_000_000,
                raw.log_time_ns % 1_000_000_000,
                raw.sequence
            )
        };
        if let Err(e) = written {
            if e.kind() == std::io::ErrorKind::BrokenPipe {
                return Ok(outcome);
            }
            return Err(e.into());
        }
    }
    out.flush().ok();
    if let Integrity::Truncated { offset, reason } = log.integrity() {
        eprintln!(
            "cbl: {}: truncated at byte {offset}: {reason}; printed what could be read",
            args.file.display()
        );
    }
    Ok(outcome)
}

use flightlog::Integrity;
