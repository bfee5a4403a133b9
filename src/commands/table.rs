//! `cbl table`: the frame table of a flight as Parquet or CSV.

use std::path::PathBuf;

use anyhow::{Result, bail};

use crate::shared::Outcome;
use crate::shared::output::table;
use crate::shared::terminal::{errln, outln};

/// Export the frame table (one row per frame) as Parquet or CSV.
#[derive(clap::Args)]
#[command(
    after_help = "One row per frame: capture time, processed or not, θ and d, the action \
and its setpoints, every stage stamp and stage duration, and the truth (x, y, yaw, θ*, d*) \
when the flight has it (columns absent otherwise). Parquet for .parquet, CSV otherwise; \
`cbl table --columns` lists the columns and their units.

Exit codes: 0 success, 1 error, 2 bad usage, 3 written but the flight was damaged."
)]
pub struct Args {
    /// The flight log.
    #[arg(required_unless_present = "columns")]
    flight: Option<PathBuf>,
    /// Output: frames.parquet or frames.csv.
    #[arg(short, long, required_unless_present = "columns")]
    output: Option<PathBuf>,
    /// List the columns and what they mean.
    #[arg(long)]
    columns: bool,
    /// Also read the images (their sizes; simulated flights are otherwise read without them).
    #[arg(long)]
    images: bool,
}

/// Runs `cbl table`.
pub fn run(args: Args) -> Result<Outcome> {
    if args.columns {
        let mut t = table(&["column", "meaning"]);
        for (c, m) in analysis::COLUMNS {
            t.add_row(vec![c.to_string(), m.to_string()]);
        }
        outln!("{t}");
        return Ok(Outcome::Clean);
    }
    let (Some(path), Some(output)) = (args.flight, args.output) else {
        bail!("cbl table needs FLIGHT and -o OUTPUT");
    };
    let flight = if args.images {
        analysis::read_flight_with_images(&path)?
    } else {
        analysis::read_flight(&path)?
    };
    if flight.frames.is_empty() {
        bail!("{}: the flight has no frames", path.display());
    }
    let mut df = analysis::export_table(&flight)?;
    analysis::write_table(&mut df, &output)?;
    outln!(
        "{}: {} frames × {} columns",
        output.display(),
        df.height(),
        df.width()
    );
    if let Some(first) = flight.damage.first() {
        errln!(
            "cbl: warning: {}: damaged ({first}); written as far as it goes",
            path.display()
        );
        return Ok(Outcome::DataLost);
    }
    Ok(Outcome::Clean)
}
