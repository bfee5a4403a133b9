//! `cbl batch`: many flights × many variants as a run that Slurm job arrays and Kubernetes
//! Indexed Jobs schedule — plan, run a shard, status, merge.

use std::path::PathBuf;

use anyhow::{Result, bail};
use serde_json::json;

use crate::shared::Outcome;
use crate::shared::inputs::{Take, flight_files, samples_dir};
use crate::shared::output::{print_json, progress, table};
use crate::shared::piloting::toolkit;
use crate::shared::terminal::{errln, escape, outln};

/// Batch runs: plan flights × variants into shards, run a shard, status, merge.
#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    command: Command,
}

#[derive(clap::Subcommand)]
enum Command {
    /// Freeze a run: flights (by sha256) × variants (variants.toml) into shards, RUN/manifest.json.
    Plan(PlanArgs),
    /// Run one shard of a run (the index from --shard, JOB_COMPLETION_INDEX or
    /// SLURM_ARRAY_TASK_ID), or --all; finished work is skipped.
    Run(RunArgs),
    /// What is done, failed and pending, per variant and per shard, and what to resubmit.
    Status(StatusArgs),
    /// Every row of a run as one table: RUN/merged.parquet.
    Merge(MergeArgs),
}

/// `cbl batch plan`.
#[derive(clap::Args)]
#[command(after_help = "\
variants.toml has one [[variant]] table per variant: name, and optionally angle_model, \
distance_model (or models = DIR with one angle*.onnx and one distance*.onnx), config, set = \
[\"key=value\", …] as `cbl replay --set`, mode = \"replay\" | \"controller\" | \"refly\" \
(samples/variants.toml). Absent models or config: the flight's own. Relative paths are taken \
from the current directory; the manifest holds them absolute, each file with its sha256.

Sharding: by default item k = flight_index × variant_count + variant_index (flights sorted by \
path) belongs to shard k mod N; --balance size puts each flight, with all its variants, on the \
shard with the fewest bytes so far, largest flights first, so shards of flights of different \
lengths finish together. Outputs are keyed by flight × variant: a run re-planned with another \
N in a new directory can reuse nothing, but a retried or reordered shard keeps finished work.")]
struct PlanArgs {
    /// Flight logs, or directories of them (*.mcap; earlier replays beside them left out).
    #[arg(required = true, value_name = "FLIGHT")]
    flights: Vec<PathBuf>,
    /// The variants (TOML).
    #[arg(long, value_name = "TOML")]
    variants: PathBuf,
    /// Shard count (array size).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=1_000_000))]
    shards: u32,
    /// How items go to shards: `index` (index mod N) or `size` (balanced by flight size, all
    /// variants of a flight together: shards finish together when flights differ in length).
    #[arg(long, value_enum, default_value_t = Balance::Index)]
    balance: Balance,
    /// Where the flights' own models are found by sha256 (repeatable; samples/models is always
    /// searched).
    #[arg(long, value_name = "DIR")]
    models: Vec<PathBuf>,
    /// Inference engine of every variant: `exact` (the same estimates on every node, whatever
    /// its CPU) or `onnxruntime` (faster where the CPU has FMA; rows then depend on the node's
    /// kernel path, which `cbl batch status` and `cbl ab` point out).
    #[arg(long, value_name = "ENGINE", default_value = "exact")]
    engine: pilot::EngineKind,
    /// Require every shard to compute on this inference platform (its `inference.bits`, e.g.
    /// `onnxruntime/1.31.1/x86_64-fma3/threads=1`, or `here`: this machine's for --engine); a
    /// shard on another node refuses to start.
    #[arg(long, value_name = "PLATFORM")]
    require_platform: Option<String>,
    /// The run directory.
    #[arg(short, long, value_name = "RUN")]
    output: PathBuf,
    /// Print the plan as JSON.
    #[arg(long)]
    json: bool,
}

#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum Balance {
    Index,
    Size,
}

/// `cbl batch run`.
#[derive(clap::Args)]
#[command(after_help = "\
The shard index comes from --shard, else JOB_COMPLETION_INDEX (a Kubernetes Indexed Job), else \
SLURM_ARRAY_TASK_ID (a Slurm job array); the shard count always from the manifest. Each flight \
× variant not done yet is replayed to RUN/out/variant=NAME/FLIGHT.mcap and its metric row \
written to RUN/rows/variant=NAME/FLIGHT.parquet, both as .part and renamed; done work is \
skipped. A flight that is bad input becomes a row with status failed and its reason.

Exit codes (a contract for podFailurePolicy and array resubmission): 0 the shard is complete; \
3 the shard is complete but some flights failed as bad input (a retry gives the same: do not \
retry); 1 an error of the machine or the run (a model changed since the plan, a disk, the \
runtime): retry, it continues where it stopped; 2 bad usage.")]
struct RunArgs {
    /// The run directory.
    run: PathBuf,
    /// The shard to run (default: from the environment).
    #[arg(long, conflicts_with = "all")]
    shard: Option<u32>,
    /// Every shard, in this process.
    #[arg(long)]
    all: bool,
    /// Print the shard's summary as JSON.
    #[arg(long)]
    json: bool,
}

/// `cbl batch status`.
#[derive(clap::Args)]
struct StatusArgs {
    /// The run directory.
    run: PathBuf,
    /// Print the status as JSON.
    #[arg(long)]
    json: bool,
}

/// `cbl batch merge`.
#[derive(clap::Args)]
struct MergeArgs {
    /// The run directory.
    run: PathBuf,
    /// Also write RUN/merged.csv.
    #[arg(long)]
    csv: bool,
    /// Print the summary as JSON.
    #[arg(long)]
    json: bool,
}

/// Runs `cbl batch`.
pub fn run(args: Args) -> Result<Outcome> {
    match args.command {
        Command::Plan(a) => plan(a),
        Command::Run(a) => run_shard(a),
        Command::Status(a) => status(a),
        Command::Merge(a) => merge(a),
    }
}

fn plan(args: PlanArgs) -> Result<Outcome> {
    let variants = batch::parse_variants(&args.variants)?;
    let flights = flight_files(&args.flights, Take::Sources)?;
    let mut model_dirs = args.models.clone();
    if let Some(samples) = samples_dir() {
        model_dirs.push(samples.join("models"));
    }
    let model_dirs: Vec<PathBuf> = model_dirs
        .into_iter()
        .map(|d| std::fs::canonicalize(&d).unwrap_or(d))
        .collect();
    let required = match args.require_platform.as_deref() {
        None => None,
        Some("here") => Some(pilot::Engine::open(args.engine)?.platform().bits),
        Some(bits) => Some(bits.to_string()),
    };
    let bar = progress(flights.len() as u64, "hashing", "flights");
    let manifest = batch::plan(
        &flights,
        &variants,
        &batch::PlanOptions {
            shards: args.shards,
            balance_by_size: args.balance == Balance::Size,
            model_dirs: &model_dirs,
            toolkit: &format!("cbl {}", toolkit().toolkit_version),
            engine: args.engine,
            require_platform: required.as_deref(),
        },
        &args.output,
        &mut |n| bar.set_position(n as u64),
    )?;
    bar.finish_and_clear();
    let items = manifest.flights.len() * manifest.variants.len();
    if args.json {
        print_json(&json!({
            "run": args.output,
            "flights": manifest.flights.len(),
            "variants": manifest.variants.iter().map(|v| &v.name).collect::<Vec<_>>(),
            "items": items,
            "shards": manifest.shards,
            "sharding": manifest.sharding,
        }))?;
    } else {
        outln!(
            "{}: {} flights × {} variants = {items} items in {} shards",
            batch::Manifest::path(&args.output).display(),
            manifest.flights.len(),
            manifest.variants.len(),
            manifest.shards
        );
        outln!(
            "  run a shard:  cbl batch run {} --shard I   (or an array: Slurm --array=0-{}, \
             a Kubernetes Indexed Job with completions {})",
            args.output.display(),
            manifest.shards - 1,
            manifest.shards
        );
    }
    Ok(Outcome::Clean)
}

/// The shard index from the engine's environment.
fn shard_from_env() -> Result<u32> {
    for var in ["JOB_COMPLETION_INDEX", "SLURM_ARRAY_TASK_ID"] {
        if let Ok(text) = std::env::var(var) {
            return text
                .trim()
                .parse()
                .map_err(|_| anyhow::anyhow!("{var}={text:?} is not a shard index"));
        }
    }
    bail!(
        "which shard? give --shard I or --all, or run it as a Kubernetes Indexed Job \
         (JOB_COMPLETION_INDEX) or a Slurm array task (SLURM_ARRAY_TASK_ID)"
    )
}

fn run_shard(args: RunArgs) -> Result<Outcome> {
    let shard = match (args.shard, args.all) {
        (_, true) => None,
        (Some(s), false) => Some(s),
        (None, false) => Some(shard_from_env()?),
    };
    let manifest = batch::Manifest::read(&args.run)?;
    let what = match shard {
        Some(s) => format!("shard {s}/{}", manifest.shards),
        None => "every shard".into(),
    };
    let bar = progress(0, &what, "items");
    let report = batch::run_shard(&args.run, shard, &toolkit(), &mut |done, of| {
        bar.set_length(of as u64);
        bar.set_position(done as u64);
    })?;
    bar.finish_and_clear();
    if args.json {
        print_json(&json!({
            "run": args.run,
            "shard": report.shard,
            "items": report.items,
            "done": report.done,
            "skipped": report.skipped,
            "failed": report.failed.iter().map(|(f, v, why)| json!({"flight": f, "variant": v, "reason": why})).collect::<Vec<_>>(),
        }))?;
    } else {
        outln!(
            "{what}: {} items, {} done now, {} done before, {} failed",
            report.items,
            report.done,
            report.skipped,
            report.failed.len()
        );
    }
    for (flight, variant, why) in &report.failed {
        errln!(
            "cbl: {} × {}: failed: {}",
            escape(flight),
            escape(variant),
            escape(why)
        );
    }
    Ok(Outcome::lost_if(!report.failed.is_empty()))
}

fn status(args: StatusArgs) -> Result<Outcome> {
    let s = batch::status(&args.run)?;
    let array = s
        .resubmit
        .iter()
        .map(u32::to_string)
        .collect::<Vec<_>>()
        .join(",");
    if args.json {
        let mut v = serde_json::to_value(&s)?;
        v["slurm_array"] = json!(array);
        print_json(&v)?;
        return Ok(Outcome::Clean);
    }
    let mut t = table(&["variant", "done", "failed", "pending"]);
    for (name, (d, f, p)) in &s.by_variant {
        t.add_row(vec![escape(name).into_owned(), d.to_string(), f.to_string(), p.to_string()]);
    }
    outln!("{t}");
    let (mut complete, mut partial, mut untouched) = (0, 0, 0);
    for (d, f, p) in s.by_shard.values() {
        match (d + f, p) {
            (_, 0) => complete += 1,
            (0, _) => untouched += 1,
            _ => partial += 1,
        }
    }
    outln!(
        "  shards     {}: {complete} complete, {partial} partly done, {untouched} not started",
        s.shards
    );
    for (flight, variant, why) in s.failed.iter().take(10) {
        outln!(
            "  failed     {} × {}: {}",
            escape(flight),
            escape(variant),
            escape(why)
        );
    }
    if s.failed.len() > 10 {
        outln!("  …          and {} more failed (see --json)", s.failed.len() - 10);
    }
    for (variant, platforms) in &s.platforms {
        let list: Vec<String> = platforms
            .iter()
            .map(|(p, n)| format!("{} ({n})", escape(p)))
            .collect();
        outln!("  platform   {}: {}", escape(variant), list.join(", "));
    }
    for (variant, platforms) in s.mixed_platforms() {
        errln!(
            "cbl: note: variant {} was computed on {} inference platforms ({}): its rows depend on which node ran which shard; plan with --engine exact or --require-platform",
            escape(variant),
            platforms.len(),
            platforms.iter().map(|p| escape(p).into_owned()).collect::<Vec<_>>().join(", ")
        );
    }
    if let Some(required) = &s.require_platform {
        outln!("  requires   {}", escape(required));
    }
    if s.resubmit.is_empty() {
        outln!(
            "  complete   merge with: cbl batch merge {}",
            args.run.display()
        );
    } else {
        outln!(
            "  resubmit   sbatch --array={array} …   (or cbl batch run {} --shard I for I in {array})",
            args.run.display()
        );
    }
    Ok(Outcome::Clean)
}

fn merge(args: MergeArgs) -> Result<Outcome> {
    let (df, path) = batch::merge(&args.run, args.csv)?;
    let s = batch::status(&args.run)?;
    let pending: usize = s.by_variant.values().map(|t| t.2).sum();
    if args.json {
        print_json(&json!({"merged": path, "rows": df.height(), "pending": pending}))?;
    } else {
        outln!("{}: {} rows", path.display(), df.height());
        if pending > 0 {
            outln!("  {pending} items still pending: the table is partial");
        }
    }
    Ok(Outcome::Clean)
}
