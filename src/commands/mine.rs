//! `cbl mine`: the frames where the models fail, from flights, directories or a batch run, as a
//! training set (or a set to label) with a manifest.

use std::path::{Path, PathBuf};

use analysis::select::{FrameFilter, MINING_COLUMNS};
use anyhow::{Result, bail};
use mining::{ChooseOptions, MineOptions};

use crate::shared::Outcome;
use crate::shared::analysed::ThresholdArgs;
use crate::shared::inputs::{Take, flight_files};
use crate::shared::output::{print_json, progress, table};
use crate::shared::piloting::VERSION;
use crate::shared::terminal::{errln, escape, outln};

/// Choose frames by an expression over the frame table and write them as training data.
#[derive(clap::Args)]
#[command(
    after_help = "Every frame of every flight for which the --where expression holds, and \
the frames within --context seconds of one, are written to the new directory DATASET in the \
layout of `cbl sim dataset` (translation/SPLIT and rotation/SPLIT: labels.csv and images/, the \
same frames in both), with exact labels from the flights' ground truth. Frames of flights \
without truth go to DATASET/to-label/ with a CSV whose label columns are empty, for a \
labelling tool: no label is invented. manifest.csv names every frame's source flight, frame \
number, time and why it was chosen; the same image met twice (the same frame in two runs) is \
written once (sha256). The images are the recorded bytes, not re-encoded.

The expression: columns of the frame table (`cbl table --columns`) and theta_err_deg, d_err, \
theta_wrong_side, d_wrong_side, failure (`cbl mine --columns`); numbers, 'text', true, false; \
+ - * /, < <= > >= = == != <>, and or not (also && || !), is [not] null, abs(x), min(a, b), \
max(a, b), parentheses. A comparison with a missing value is not true. Examples:

  abs(theta_err_deg) > 3 or theta_wrong_side
  failure = 'wrong_side' or abs(d_err) > 0.1
  action = 'land' and t_s < 5

Sources: flight logs, directories of them, or a batch run directory (`cbl batch`), whose \
replays are mined with the images of the flights it planned (--variant picks one variant). A \
replay without its frames reads the images of its source flight, beside it or among \
--images-from, checked by sha256.

Exit codes: 0 success, 1 error (nothing could be mined), 2 bad usage, 3 written but some \
sources could not be mined or were damaged (mined as far as they go)."
)]
pub struct Args {
    /// Flight logs, directories of them, or one batch run directory.
    #[arg(required_unless_present = "columns", value_name = "FLIGHT|DIR|RUN")]
    sources: Vec<PathBuf>,
    /// Which frames: an expression over the frame table's columns.
    #[arg(long = "where", value_name = "EXPR", required_unless_present = "columns")]
    where_: Option<String>,
    /// Also the frames captured within this many seconds of a chosen one.
    #[arg(long, default_value_t = 0.0, value_name = "S")]
    context: f64,
    /// The dataset directory to write (must not exist).
    #[arg(short, long, value_name = "DATASET", required_unless_present = "columns")]
    output: Option<PathBuf>,
    /// The split the labelled frames go into: train, or test to hold them out.
    #[arg(long, default_value = "train")]
    split: String,
    /// Of a batch run, only this variant's replays.
    #[arg(long, value_name = "NAME")]
    variant: Option<String>,
    /// Where the source flights of replays without frames are (files or directories).
    #[arg(long = "images-from", value_name = "PATH")]
    images_from: Vec<PathBuf>,
    #[command(flatten)]
    thresholds: ThresholdArgs,
    /// List the columns an expression can use.
    #[arg(long)]
    columns: bool,
    /// Print the summary as JSON.
    #[arg(long)]
    json: bool,
}

/// The replays of a batch run (one variant or all) and the flights it planned.
fn batch_sources(run: &Path, variant: Option<&str>) -> Result<(Vec<PathBuf>, Vec<PathBuf>)> {
    let manifest = batch::Manifest::read(run)?;
    if let Some(name) = variant
        && !manifest.variants.iter().any(|v| v.name == name)
    {
        bail!(
            "{}: no variant {:?} (variants: {})",
            run.display(),
            name,
            manifest
                .variants
                .iter()
                .map(|v| v.name.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    let mut replays = Vec::new();
    for v in &manifest.variants {
        if variant.is_some_and(|name| name != v.name) {
            continue;
        }
        for f in &manifest.flights {
            let out = batch::output_path(run, &v.name, &f.name);
            if out.is_file() {
                replays.push(out);
            }
        }
    }
    if replays.is_empty() {
        bail!(
            "{}: the batch run has no finished replays yet (cbl batch status)",
            run.display()
        );
    }
    let planned = manifest.flights.iter().map(|f| f.path.clone()).collect();
    Ok((replays, planned))
}

/// Runs `cbl mine`.
pub fn run(args: Args) -> Result<Outcome> {
    if args.columns {
        let mut t = table(&["column", "meaning"]);
        for (c, m) in analysis::COLUMNS.iter().chain(MINING_COLUMNS) {
            t.add_row(vec![c.to_string(), m.to_string()]);
        }
        outln!("{t}");
        return Ok(Outcome::Clean);
    }
    let (Some(text), Some(output)) = (args.where_.as_deref(), args.output.as_deref()) else {
        bail!("cbl mine needs SOURCES, --where EXPR and -o DATASET");
    };
    if !(args.context.is_finite() && args.context >= 0.0) {
        bail!("--context {}: a number of seconds ≥ 0", args.context);
    }
    let filter = FrameFilter::parse(text)?;
    filter.check_columns(analysis::COLUMNS.iter().chain(MINING_COLUMNS).map(|(c, _)| *c))?;
    let sets = args.thresholds.pairs()?;
    let mut images_from = args.images_from.clone();
    let sources = match args.sources.as_slice() {
        [dir] if batch::Manifest::path(dir).is_file() => {
            let (replays, planned) = batch_sources(dir, args.variant.as_deref())?;
            images_from.extend(planned);
            replays
        }
        _ => {
            if args.variant.is_some() {
                bail!("--variant is for a batch run directory");
            }
            flight_files(&args.sources, Take::AllFlights)?
        }
    };
    let options = MineOptions {
        choose: ChooseOptions {
            filter: &filter,
            context_s: args.context,
            sets: &sets,
        },
        split: args.split.clone(),
        images_from,
        toolkit: format!("cbl {VERSION}"),
    };
    let bar = progress(sources.len() as u64, "mine", "flights");
    let summary = mining::mine(&sources, &options, output, &|| bar.inc(1))?;
    bar.finish_and_clear();
    for s in &summary.sources {
        if let Some(e) = &s.error {
            errln!("cbl: warning: {}", escape(e));
        }
        if let Some(damage) = &s.damage {
            errln!(
                "cbl: warning: {}: damaged ({}); mined as far as it goes",
                escape(&s.path),
                escape(damage)
            );
        }
    }
    if args.json {
        print_json(&summary)?;
    } else {
        let mut t = table(&[
            "flight",
            "frames",
            "hits",
            "chosen",
            "labelled",
            "to label",
            "duplicates",
            "no image",
        ]);
        for s in &summary.sources {
            let name = Path::new(&s.path)
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_else(|| s.path.clone());
            let cells = [s.frames, s.hits, s.chosen, s.labelled, s.to_label, s.duplicates];
            let mut row = vec![escape(&name).into_owned()];
            if s.error.is_some() {
                row.extend(["failed".to_string(), String::new(), String::new()]);
            } else {
                row.extend(cells.iter().map(|n| n.to_string()));
                row.push(s.without_image.to_string());
            }
            t.add_row(row);
        }
        outln!("{t}");
        outln!(
            "{}: {} labelled frames in translation/{split} and rotation/{split}, {} to label in \
             to-label/ (no truth: label them before training), {} duplicates dropped",
            output.display(),
            summary.labelled,
            summary.to_label,
            summary.duplicates,
            split = summary.split,
        );
    }
    Ok(if summary.failed_sources + summary.damaged_sources > 0 {
        Outcome::DataLost
    } else {
        Outcome::Clean
    })
}
