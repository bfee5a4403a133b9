//! `cbl-fuzz`: the bounded mutation fuzzer of the flight-log readers (see the library docs).

use std::path::PathBuf;
use std::time::Duration;

use clap::Parser;
use indicatif::{ProgressBar, ProgressStyle};

/// Mutates seed files and reads every mutant through open (summary and front to back),
/// messages, frames, attachments, recover and the bag source. Exits 1 on any panic, hang or
/// wrong recovery, naming the input.
#[derive(Parser)]
#[command(name = "cbl-fuzz", version)]
struct Args {
    /// Inputs to try.
    #[arg(long, default_value_t = 20_000)]
    inputs: u64,
    /// Random seed of the run.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Run only input N of the run (reproduces a failure of the first generation, or of any
    /// with --generation 0; otherwise use --input on the saved file).
    #[arg(long, value_name = "N")]
    only: Option<u64>,
    /// Read one file through every reader, as the fuzzer does each input, and say what
    /// happened (e.g. a saved failing input).
    #[arg(long, value_name = "FILE")]
    input: Option<PathBuf>,
    /// Inputs per generation: after each, mutants that behaved in a new way become seeds.
    /// 0: mutate the seed files only.
    #[arg(long, default_value_t = 1000)]
    generation: u64,
    /// Worker threads (default: one per core).
    #[arg(long)]
    jobs: Option<usize>,
    /// More seed files: every .mcap under this folder (repeatable). The conformance files of
    /// tests/conformance/data are used when present.
    #[arg(long = "seeds", value_name = "DIR")]
    seed_dirs: Vec<PathBuf>,
    /// An input running longer than this many seconds is a hang.
    #[arg(long, default_value_t = 10.0)]
    hang_limit_s: f64,
    /// Save failing inputs here.
    #[arg(long, value_name = "DIR", default_value = "fuzz-failures")]
    save: PathBuf,
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
}

fn main() {
    let args = Args::parse();
    match run(&args) {
        Ok(clean) => std::process::exit(if clean { 0 } else { 1 }),
        Err(e) => {
            eprintln!("cbl-fuzz: {e:#}");
            std::process::exit(1);
        }
    }
}

fn run(args: &Args) -> anyhow::Result<bool> {
    if let Some(input) = &args.input {
        return match fuzz::exercise_file(input) {
            Ok(summary) => {
                println!("{}: {summary}", input.display());
                Ok(true)
            }
            Err(failure) => {
                println!("{}: FAILED: {failure}", input.display());
                Ok(false)
            }
        };
    }
    let dir = tempfile::tempdir()?;
    let mut seeds = fuzz::builtin_seeds(dir.path())?;
    let mut dirs = args.seed_dirs.clone();
    let conformance = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../tests/conformance/data");
    if dirs.is_empty() && conformance.is_dir() {
        dirs.push(conformance);
    }
    for d in &dirs {
        seeds.extend(fuzz::seeds_from_dir(d)?);
    }
    let (first, inputs) = match args.only {
        Some(n) => (n, 1),
        None => (0, args.inputs),
    };
    let config = fuzz::Config {
        seed: args.seed,
        inputs,
        first,
        jobs: args
            .jobs
            .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get())),
        hang_limit: Duration::from_secs_f64(args.hang_limit_s),
        save_failures: Some(args.save.clone()),
        generation: if args.only.is_some() {
            0
        } else {
            args.generation
        },
    };
    let bar = ProgressBar::new(inputs);
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} inputs, {per_sec}, eta {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let report = fuzz::run(&seeds, &config, &|n| {
        if n % 64 == 0 {
            bar.set_position(n);
        }
    })?;
    bar.finish_and_clear();
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        println!(
            "{} inputs from {} seed files (seed {}) in {:.1} s: {} opened, {} refused with one \
             error, {} recovered; {} messages read, {} problems reported, {} bag frames",
            report.inputs,
            report.seed_files,
            report.seed,
            report.seconds,
            report.opened,
            report.refused,
            report.recovered,
            report.messages_read,
            report.problems_reported,
            report.bag_frames
        );
        println!(
            "{} behaviours seen, {} mutants grown into seeds",
            report.behaviours, report.grown_seeds
        );
        println!(
            "failures: {}; slowest input {:.1} ms; peak memory {:.0} MiB resident, {:.0} MiB \
             virtual",
            report.failures.len(),
            report.slowest_input_ms,
            report.peak_rss_mib,
            report.peak_virtual_mib
        );
        for f in &report.failures {
            println!(
                "  {} at input {} (seed file {}, {:?}): {}{}",
                f.kind,
                f.index,
                f.seed_file,
                f.mutations,
                f.detail,
                f.saved
                    .as_ref()
                    .map(|p| format!(" [saved: {}]", p.display()))
                    .unwrap_or_default()
            );
        }
    }
    Ok(report.failures.is_empty())
}
