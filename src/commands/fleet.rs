//! `cbl fleet`: many flights, one row each, aggregated by models, configuration and
//! conditions.

use std::collections::BTreeMap;
use std::path::PathBuf;

use analysis::FlightMetrics;
use analysis::fleet::Cell;
use anyhow::{Result, bail};
use serde_json::json;

use crate::shared::Outcome;
use crate::shared::analysed::{ThresholdArgs, warn_damage};
use crate::shared::inputs::{Take, flight_files, samples_dir};
use crate::shared::output::{one_line, print_json, progress, table};
use crate::shared::parallel;
use crate::shared::terminal::{errln, escape, outln};

/// Many flights: one row each, aggregates by models and configuration.
#[derive(clap::Args)]
#[command(
    after_help = "Analyses every flight (directories: their *.mcap files) and prints one \
row per group of model versions (file and sha256) and controller configuration (a short hash \
of its TOML): flights, success rate (reached the end of the corridor without crash or \
commanded land), crashes, lands, and mean ± std of the main figures. -o writes one row per \
flight (.csv or .parquet), --groups the aggregates. Files that are not flight logs are \
reported and skipped.

A batch run directory (`cbl batch`) as the only argument: its rows are read as they are, one \
group per variant (its mode and settings as the controller) and conditions.

Exit codes: 0 success, 1 error (no flight could be read), 2 bad usage, 3 some files were \
skipped or damaged."
)]
pub struct Args {
    /// Flight logs, or directories of them.
    #[arg(required = true, value_name = "FLIGHT")]
    flights: Vec<PathBuf>,
    #[command(flatten)]
    thresholds: ThresholdArgs,
    /// One row per flight: flights.csv or flights.parquet.
    #[arg(short, long)]
    output: Option<PathBuf>,
    /// The aggregates: groups.csv or groups.parquet.
    #[arg(long)]
    groups: Option<PathBuf>,
    /// Print the aggregates as JSON.
    #[arg(long)]
    json: bool,
}

/// Runs `cbl fleet`.
pub fn run(args: Args) -> Result<Outcome> {
    args.thresholds.pairs()?;
    if let [dir] = args.flights.as_slice()
        && batch::Manifest::path(dir).is_file()
    {
        return run_of_batch(dir, &args);
    }
    let inputs = flight_files(&args.flights, Take::AllFlights)?;
    let bar = progress(inputs.len() as u64, "fleet", "flights");
    let results: Vec<Result<(FlightMetrics, String, String)>> =
        parallel::map(&inputs, parallel::default_jobs(), |p| {
            let r = args.thresholds.analyse(p).map(|(f, m)| {
                let toml = f
                    .metadata
                    .pilot
                    .as_ref()
                    .map(|p| p.controller_toml.clone())
                    .unwrap_or_default();
                (m, toml, analysis::fleet::conditions(&f.metadata))
            });
            bar.inc(1);
            r
        });
    bar.finish_and_clear();
    // One flight that cannot be analysed is that flight's error, said once.
    let results = match <[_; 1]>::try_from(results) {
        Ok([Err(e)]) => return Err(e),
        Ok(one) => Vec::from(one),
        Err(many) => many,
    };
    let mut rows = Vec::new();
    let mut labels = Vec::new();
    let mut outcome = Outcome::Clean;
    for (path, r) in inputs.iter().zip(results) {
        match r {
            Ok((m, toml, condition)) => {
                if warn_damage(&m) {
                    outcome = Outcome::DataLost;
                }
                rows.push((m, toml));
                labels.push(condition);
            }
            Err(e) => {
                let line = one_line(&e);
                let name = path.display().to_string();
                if line.contains(&name) {
                    errln!("cbl: skipped: {line}");
                } else {
                    errln!("cbl: skipped {name}: {line}");
                }
                outcome = Outcome::DataLost;
            }
        }
    }
    if rows.is_empty() {
        bail!("no flight could be analysed among {} files", inputs.len());
    }
    let mut flights =
        analysis::fleet::flights_table_with(&rows, &[("conditions".to_string(), labels)])?;
    let heading = format!("{} flights", rows.len());
    write_and_print(&mut flights, &args, &heading, &known_configs())?;
    Ok(outcome)
}

/// Groups `flights`, writes the tables `-o` and `--groups` ask for, prints the groups.
fn write_and_print(
    flights: &mut analysis::DataFrame,
    args: &Args,
    heading: &str,
    known_configs: &BTreeMap<String, String>,
) -> Result<()> {
    let mut groups = analysis::fleet::group_table(flights)?;
    if let Some(out) = &args.output {
        analysis::write_table(flights, out)?;
    }
    if let Some(out) = &args.groups {
        analysis::write_table(&mut groups, out)?;
    }
    let records = analysis::fleet::records(&groups);
    if args.json {
        print_json(&json!({"flights": flights.height(), "groups": records}))?;
    } else {
        outln!("{heading}");
        print_groups(&records, known_configs);
    }
    Ok(())
}

/// `cbl fleet RUN`: a batch run's rows, read as they are (no flight is analysed again), one
/// group per variant and conditions.
fn run_of_batch(run: &std::path::Path, args: &Args) -> Result<Outcome> {
    let manifest = batch::Manifest::read(run)?;
    let Some(mut flights) = batch::fleet_rows(run, &manifest)? else {
        bail!("{}: no rows yet (run its shards with `cbl batch run`)", run.display());
    };
    let heading = format!(
        "{} rows of the run {} (ok rows only)",
        flights.height(),
        run.display()
    );
    write_and_print(&mut flights, args, &heading, &BTreeMap::new())?;
    Ok(Outcome::Clean)
}

/// Names for the controller configurations people know: the defaults (the paper's) and every
/// file in samples/configs/, by the short hash `cbl fleet` groups on.
fn known_configs() -> BTreeMap<String, String> {
    let mut names = BTreeMap::new();
    if let Some(dir) = samples_dir().map(|d| d.join("configs"))
        && let Ok(entries) = std::fs::read_dir(&dir)
    {
        let mut files: Vec<PathBuf> = entries.filter_map(|e| e.ok().map(|e| e.path())).collect();
        files.sort();
        for file in files {
            let config = std::fs::read_to_string(&file)
                .ok()
                .and_then(|text| pilot::ControllerConfig::from_toml(&text).ok());
            if let (Some(config), Some(name)) = (config, file.file_name()) {
                names
                    .entry(analysis::fleet::config_hash(&config.to_toml()))
                    .or_insert_with(|| name.to_string_lossy().into_owned());
            }
        }
    }
    names
        .entry(analysis::fleet::config_hash(
            &pilot::ControllerConfig::default().to_toml(),
        ))
        .or_insert_with(|| "defaults".into());
    names
}

fn print_groups(groups: &[BTreeMap<String, Cell>], known_configs: &BTreeMap<String, String>) {
    let get = |row: &BTreeMap<String, Cell>, name: &str, digits: usize| match row
        .get(name)
    {
        Some(Cell::Number(v)) => format!("{v:.digits$}"),
        Some(Cell::Text(t)) => escape(t).into_owned(),
        _ => "-".into(),
    };
    // "angle=angle_v2.onnx@e774cb71 distance=…" → "angle_v2 distance_v2 (e774cb71 d7e31bb8)"
    let short_models = |models: String| {
        let (names, shas): (Vec<&str>, Vec<&str>) = models
            .split_whitespace()
            .filter_map(|m| m.split_once('=').map(|(_, v)| v))
            .filter_map(|v| v.split_once('@'))
            .map(|(file, sha)| (file.trim_end_matches(".onnx"), sha))
            .unzip();
        if names.is_empty() {
            models
        } else {
            format!("{} ({})", names.join(" "), shas.join(" "))
        }
    };
    let mut t = table(&[
        "models",
        "controller",
        "conditions",
        "flights",
        "reached end",
        "crashed",
        "landed",
        "timed out",
        "near CBL (truth)",
        "corrections/min",
        "roll rev/min",
        "action changes/s",
        "swing m",
        "speed m/s",
    ]);
    for row in groups {
        let pm = |base: &str, digits: usize| {
            format!(
                "{} ± {}",
                get(row, &format!("{base}_mean"), digits),
                get(row, &format!("{base}_std"), digits)
            )
        };
        let share = |base: &str| match (
            row.get(&format!("{base}_mean")),
            row.get(&format!("{base}_std")),
        ) {
            (Some(Cell::Number(m)), Some(Cell::Number(s))) => {
                format!("{:.1} ± {:.1} %", m * 100.0, s * 100.0)
            }
            (Some(Cell::Number(m)), _) => format!("{:.1} %", m * 100.0),
            _ => "-".into(),
        };
        t.add_row(vec![
            short_models(get(row, "models", 0)),
            {
                let hash = get(row, "controller", 0);
                match known_configs.get(&hash) {
                    Some(name) => format!("{name} ({hash})"),
                    None => hash,
                }
            },
            get(row, "conditions", 0),
            get(row, "flights", 0),
            get(row, "reached_end", 0),
            get(row, "crashes", 0),
            get(row, "lands", 0),
            get(row, "timeouts", 0),
            share("truth_time_near_cbl_share"),
            pm("corrections_per_min", 1),
            pm("roll_reversals_per_min", 1),
            pm("action_changes_per_s", 2),
            pm("lateral_swing_amplitude_m", 3),
            pm("speed_mps", 2),
        ]);
    }
    outln!("{t}");
}
