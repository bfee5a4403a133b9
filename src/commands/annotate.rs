//! `cbl annotate`: a copy of a flight with the CBL drawn for Foxglove.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use serde_json::json;

use crate::shared::Outcome;
use crate::shared::output::{bytes, print_json};
use crate::shared::terminal::{errln, escape, outln};

/// Copy a flight with the CBL over the camera for Foxglove (/cbl/image_annotations).
#[derive(clap::Args)]
#[command(after_help = "\
Adds foxglove_msgs/msg/ImageAnnotations on /cbl/image_annotations: for every decision, the \
estimated CBL (blue), the δθ guides of the flight's controller (yellow) and a label with θ, d \
and the action, stamped with the frame's capture — Foxglove's Image panel draws them over \
/camera/image/compressed. Every other message, metadata record and attachment is copied byte \
for byte, so the copy replays, re-flies and analyses as the flight does; the flight itself is \
left as it is. Flights are not written with the annotations: they are computed from the \
estimates, so any flight, however old, can be annotated.

Exit codes: 0 success, 1 error, 3 the input was damaged (copied as far as it goes).")]
pub struct Args {
    /// The flight.
    #[arg(value_name = "FLIGHT")]
    input: PathBuf,
    /// Output file (default: NAME.foxglove.mcap beside the input).
    #[arg(short, long)]
    output: Option<PathBuf>,
    /// Print the summary as JSON.
    #[arg(long)]
    json: bool,
}

/// Runs `cbl annotate`.
pub fn run(args: Args) -> Result<Outcome> {
    let output = args.output.clone().unwrap_or_else(|| {
        let stem = args
            .input
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "flight".into());
        args.input.with_file_name(format!(
            "{}.foxglove.mcap",
            flightlog::safe_file_name(&stem)
        ))
    });
    if !args.input.is_file() {
        bail!("{}: no such file", args.input.display());
    }
    let frame_size = |image: &flightlog::messages::CompressedImage| {
        image::ImageReader::new(std::io::Cursor::new(&image.data))
            .with_guessed_format()
            .ok()
            .and_then(|r| r.into_dimensions().ok())
    };
    let summary = flightlog::foxglove::annotate(&args.input, &output, &frame_size)
        .with_context(|| format!("{}: cannot annotate", args.input.display()))?;
    let per = summary.annotation_bytes as f64 / summary.annotations.max(1) as f64;
    let share = summary.annotation_bytes as f64 / summary.input_bytes.max(1) as f64;
    if args.json {
        print_json(&json!({
            "input": args.input,
            "output": summary.path,
            "copied": summary.copied,
            "annotations": summary.annotations,
            "annotation_bytes": summary.annotation_bytes,
            "input_bytes": summary.input_bytes,
            "output_bytes": summary.output_bytes,
            "problems": summary.problems,
        }))?;
    } else {
        outln!("{}", summary.path.display());
        outln!(
            "  {} messages copied, {} annotations added ({per:.0} bytes each, {} = {:.2} % of the flight's {}); {}",
            summary.copied,
            summary.annotations,
            bytes(summary.annotation_bytes as f64),
            share * 100.0,
            bytes(summary.input_bytes as f64),
            bytes(summary.output_bytes as f64)
        );
    }
    for p in &summary.problems {
        errln!("cbl: WARNING: {}", escape(p));
    }
    Ok(Outcome::lost_if(!summary.problems.is_empty()))
}
