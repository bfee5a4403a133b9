//! `cbl cat`: every message of a flight log, decoded, one per line.

use std::path::PathBuf;

use anyhow::Result;
use flightlog::messages::Message;
use flightlog::{FlightLog, Integrity};
use serde_json::{Value, json};
use sha2::Digest;

use crate::shared::Outcome;
use crate::shared::output::json_line;
use crate::shared::terminal::{TextOut, errln, escape};

/// Print the messages of a flight log, one per line.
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

/// A decoded message as JSON: images as their size and sha256 instead of their bytes.
fn to_json(message: Message) -> Result<Value> {
    Ok(match message {
        Message::Image(image) => json!({
            "header": image.header,
            "format": image.format,
            "data_len": image.data.len(),
            "data_sha256": flightlog::hex(&sha2::Sha256::digest(&image.data)),
        }),
        other => serde_json::to_value(other)?,
    })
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
    // Damage found on opening (a topic of ours holding another type, unreadable metadata).
    for problem in log.problems() {
        errln!("cbl: {}: {problem}", args.file.display());
        outcome = Outcome::DataLost;
    }
    let mut out = TextOut::stdout();
    for item in log.messages(filter)? {
        let raw = match item {
            Ok(raw) => raw,
            Err(e) => {
                errln!("cbl: {e}");
                outcome = Outcome::DataLost;
                continue;
            }
        };
        let topic = log
            .channels()
            .get(&raw.channel_id)
            .map(|c| c.topic.as_str())
            .unwrap_or("?");
        // A message that does not decode is damage like a lost chunk: said, counted, skipped.
        let message = match log.decode(&raw).transpose() {
            Ok(Some(message)) => to_json(message)?,
            Ok(None) => json!({ "cdr_bytes": raw.data.len() }),
            Err(e) => {
                errln!("cbl: {e}");
                outcome = Outcome::DataLost;
                continue;
            }
        };
        let written = if args.json {
            out.line(&json_line(&json!({
                "topic": topic,
                "log_time_ns": raw.log_time_ns,
                "sequence": raw.sequence,
                "message": message,
            }))?)
        } else {
            out.line(&format!(
                "{}.{:09} {} #{} {}",
                raw.log_time_ns / 1_000_000_000,
                raw.log_time_ns % 1_000_000_000,
                escape(topic),
                raw.sequence,
                json_line(&message)?
            ))
        };
        if let Err(e) = written {
            if e.kind() == std::io::ErrorKind::BrokenPipe {
                return Ok(outcome);
            }
            return Err(e.into());
        }
    }
    out.flush().ok();
    if let Integrity::Truncated { offset, reason, .. } = log.integrity() {
        errln!(
            "cbl: {}: truncated at byte {offset}: {reason}; printed what could be read",
            args.file.display()
        );
    }
    Ok(outcome)
}
