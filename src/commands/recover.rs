//! `cbl recover`: a complete, indexed copy of a damaged flight log.

use std::path::PathBuf;

use anyhow::Result;
use flightlog::Integrity;
use serde_json::json;

use crate::shared::Outcome;
use crate::shared::output::{bytes, print_json};
use crate::shared::terminal::{escape, outln};

/// Rewrite the readable part of a truncated or damaged flight log into a complete one.
#[derive(clap::Args)]
pub struct Args {
    /// The truncated or damaged flight log.
    #[arg(value_name = "BROKEN")]
    input: PathBuf,
    /// Where to write the complete copy (written as FIXED.part, renamed when done).
    #[arg(short, long, value_name = "FIXED")]
    output: PathBuf,
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
}

/// Runs `cbl recover`. Exits 3 when something of the input was lost.
pub fn run(args: Args) -> Result<Outcome> {
    let report = flightlog::recover(&args.input, &args.output)?;
    let (ending, truncated_at, truncated_kind) = match &report.input_integrity {
        Integrity::Complete => ("complete".to_string(), None, None),
        Integrity::SummaryMissing { reason } => (format!("summary missing: {reason}"), None, None),
        Integrity::Truncated {
            offset,
            kind,
            reason,
        } => (
            format!("truncated: {reason}"),
            Some(*offset),
            Some(kind.as_str()),
        ),
    };
    if args.json {
        print_json(&json!({
            "input": report.input,
            "output": report.output,
            "input_bytes": report.input_bytes,
            "output_bytes": report.output_bytes,
            "input_ending": ending,
            "truncated_at": truncated_at,
            "truncated_kind": truncated_kind,
            "bytes_lost_at_end": report.bytes_lost_at_end,
            "messages_recovered": report.messages_recovered(),
            "messages_per_topic": report.messages_per_topic,
            "metadata_records": report.metadata_records,
            "attachments": report.attachments,
            "problems": report.problems.iter().map(|p| json!({"offset": p.offset, "kind": p.kind.as_str(), "what": p.what})).collect::<Vec<_>>(),
        }))?;
    } else {
        outln!(
            "{} → {}: {} messages, {} metadata records, {} attachments ({})",
            report.input.display(),
            report.output.display(),
            report.messages_recovered(),
            report.metadata_records,
            report.attachments,
            bytes(report.output_bytes as f64)
        );
        for (topic, n) in &report.messages_per_topic {
            outln!("  {:<28} {n}", escape(topic));
        }
        outln!("  input ended: {ending}");
        if report.bytes_lost_at_end > 0 {
            outln!(
                "  lost: the last {} of the input (from byte {}), an unfinished chunk and the summary",
                bytes(report.bytes_lost_at_end as f64),
                truncated_at.unwrap_or(0)
            );
        }
        for p in &report.problems {
            outln!(
                "  lost: byte {} ({}): {}",
                p.offset,
                p.kind.as_str(),
                escape(&p.what)
            );
        }
    }
    Ok(Outcome::lost_if(report.lost_anything()))
}
