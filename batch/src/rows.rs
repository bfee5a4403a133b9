//! Metric rows: one Parquet file per flight × variant under `RUN/rows/variant=NAME/`, every
//! file with the same columns, read back as one hive-partitioned dataset.

use std::path::{Path, PathBuf};

use polars::prelude::*;

use crate::{Error, Result, io_error, part_path};

/// One flight × variant's row, before it is written.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    /// The flight's name in the run.
    pub flight: String,
    /// Its flight id.
    pub flight_id: String,
    /// sha256 of the source flight.
    pub source_sha256: String,
    /// `ok` or `failed`.
    pub status: &'static str,
    /// Why it failed (empty when ok).
    pub reason: String,
    /// The conditions the flight flew in (`analysis::fleet::conditions`), `-` when unknown.
    pub conditions: String,
    /// Wind gust strength of a simulated flight, m/s.
    pub wind_mps: Option<f64>,
    /// Corridor width of a flight with truth, m (its median).
    pub corridor_width_m: Option<f64>,
    /// The inference platform that computed the row's estimates (`inference.bits` of the
    /// replay, or of the source flight for controller-only variants); `unrecorded` for a flight
    /// recorded before platforms were, empty for a failed row. Only what the bits depend on:
    /// the row's bytes stay the same on every node of that platform.
    pub platform: String,
    /// The metrics of `cbl analyze --json` by name ([`analysis::scalar_names`]).
    pub metrics: std::collections::BTreeMap<String, f64>,
}

impl Row {
    /// A `failed` row of a flight with no reason, conditions or metrics yet.
    pub fn failed(flight: String, flight_id: String, source_sha256: String) -> Self {
        Self {
            flight,
            flight_id,
            source_sha256,
            status: "failed",
            reason: String::new(),
            conditions: "-".into(),
            wind_mps: None,
            corridor_width_m: None,
            platform: String::new(),
            metrics: std::collections::BTreeMap::new(),
        }
    }
}

/// The text columns of a row, then the numeric ones, in file order (the hive column
/// `variant` comes from the directory).
pub fn row_columns() -> Vec<String> {
    let mut c: Vec<String> = [
        "flight",
        "flight_id",
        "source_sha256",
        "status",
        "reason",
        "conditions",
        "platform",
        "wind_mps",
        "corridor_width_m",
    ]
    .map(String::from)
    .to_vec();
    c.extend(analysis::scalar_names());
    c
}

/// Rows as a table with [`row_columns`] (and `variant` first when given, as the hive column
/// reads back).
pub fn rows_frame(rows: &[Row], variants: Option<&[String]>) -> Result<DataFrame> {
    let text = |name: &str, f: &dyn Fn(&Row) -> String| {
        Column::new(name.into(), rows.iter().map(f).collect::<Vec<String>>())
    };
    let mut columns = Vec::new();
    if let Some(v) = variants {
        columns.push(Column::new("variant".into(), v.to_vec()));
    }
    columns.extend([
        text("flight", &|r| r.flight.clone()),
        text("flight_id", &|r| r.flight_id.clone()),
        text("source_sha256", &|r| r.source_sha256.clone()),
        text("status", &|r| r.status.to_string()),
        text("reason", &|r| r.reason.clone()),
        text("conditions", &|r| r.conditions.clone()),
        text("platform", &|r| r.platform.clone()),
        Column::new(
            "wind_mps".into(),
            rows.iter().map(|r| r.wind_mps).collect::<Vec<_>>(),
        ),
        Column::new(
            "corridor_width_m".into(),
            rows.iter().map(|r| r.corridor_width_m).collect::<Vec<_>>(),
        ),
    ]);
    for name in analysis::scalar_names() {
        let values: Vec<Option<f64>> = rows.iter().map(|r| r.metrics.get(&name).copied()).collect();
        columns.push(Column::new(name.as_str().into(), values));
    }
    Ok(DataFrame::new(rows.len(), columns)?)
}

/// Writes `row` to `path` (as `.part`, then renamed).
pub fn write_row(path: &Path, row: &Row) -> Result<()> {
    let mut df = rows_frame(std::slice::from_ref(row), None)?;
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| io_error(dir, "cannot create", e))?;
    }
    let part = part_path(path);
    let file = std::fs::File::create(&part).map_err(|e| io_error(&part, "cannot write", e))?;
    // One row: compression, statistics and threads cost more than they save.
    // Buffered: the writer makes thousands of small writes per file.
    let mut out = std::io::BufWriter::new(file);
    ParquetWriter::new(&mut out)
        .with_compression(ParquetCompression::Uncompressed)
        .with_statistics(StatisticsOptions::empty())
        .set_parallel(false)
        .finish(&mut df)?;
    std::io::Write::flush(&mut out).map_err(|e| io_error(&part, "cannot write", e))?;
    drop(out);
    std::fs::rename(&part, path).map_err(|e| io_error(path, "cannot rename into place", e))
}

/// The dataset of a run's rows (`RUN/rows/variant=*/*.parquet`), `variant` from the folders;
/// `None` when no row is written yet.
pub fn read_rows(run: &Path) -> Result<Option<DataFrame>> {
    let rows = run.join("rows");
    // rows/variant=NAME/*.parquet, read in name order. The variant comes from the folder and
    // is text whatever it looks like (a variant named `7` or `2026-12-15` is not a number or a
    // date). Read file by file: polars' `scan_parquet` needs its streaming engine, whose
    // build cost (and cloud stack) the toolkit does not carry.
    let mut files: Vec<(String, PathBuf)> = Vec::new();
    for dir in sorted_entries(&rows)? {
        let Some(variant) = dir
            .file_name()
            .and_then(|n| n.to_str())
            .and_then(|n| n.strip_prefix("variant="))
            .map(str::to_string)
        else {
            continue;
        };
        if !dir.is_dir() {
            continue;
        }
        for file in sorted_entries(&dir)? {
            if file.extension().is_some_and(|x| x == "parquet") {
                files.push((variant.clone(), file));
            }
        }
    }
    let mut all: Option<DataFrame> = None;
    for (variant, file) in &files {
        let reader = std::fs::File::open(file).map_err(|e| io_error(file, "cannot read", e))?;
        let mut df = ParquetReader::new(reader)
            .set_rechunk(false)
            .finish()
            .map_err(|e| Error::Input(format!("{}: {e}", file.display())))?;
        let name = Column::new("variant".into(), vec![variant.as_str(); df.height()]);
        df.insert_column(0, name)?;
        match &mut all {
            None => all = Some(df),
            Some(all) => {
                all.vstack_mut(&df).map_err(|e| {
                    Error::Input(format!(
                        "{}: its columns are not those of the other rows ({e})",
                        file.display()
                    ))
                })?;
            }
        }
    }
    let Some(mut df) = all else {
        return Ok(None);
    };
    df.rechunk_mut();
    let df = df.sort(["variant", "flight"], SortMultipleOptions::default())?;
    Ok(Some(df))
}

/// The entries of `dir` in name order (none when it does not exist).
fn sorted_entries(dir: &Path) -> Result<Vec<PathBuf>> {
    let entries = match std::fs::read_dir(dir) {
        Ok(entries) => entries,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(io_error(dir, "cannot list", e)),
    };
    let mut paths: Vec<PathBuf> = entries.filter_map(|e| e.ok().map(|e| e.path())).collect();
    paths.sort();
    Ok(paths)
}

/// Writes every row of `run` as one table, `RUN/merged.parquet` (and `.csv` beside it when
/// `csv`), and returns it.
pub fn merge(run: &Path, csv: bool) -> Result<(DataFrame, PathBuf)> {
    let mut df = read_rows(run)?.ok_or_else(|| {
        Error::Input(format!(
            "{}: no rows yet (run a shard first)",
            run.display()
        ))
    })?;
    let out = run.join("merged.parquet");
    let part = part_path(&out);
    let file = std::fs::File::create(&part).map_err(|e| io_error(&part, "cannot write", e))?;
    let mut buffered = std::io::BufWriter::new(file);
    ParquetWriter::new(&mut buffered).finish(&mut df)?;
    std::io::Write::flush(&mut buffered).map_err(|e| io_error(&part, "cannot write", e))?;
    drop(buffered);
    std::fs::rename(&part, &out).map_err(|e| io_error(&out, "cannot rename into place", e))?;
    if csv {
        let path = run.join("merged.csv");
        let part = part_path(&path);
        let file = std::fs::File::create(&part).map_err(|e| io_error(&part, "cannot write", e))?;
        let mut buffered = std::io::BufWriter::new(file);
        CsvWriter::new(&mut buffered)
            .include_header(true)
            .finish(&mut df)?;
        std::io::Write::flush(&mut buffered).map_err(|e| io_error(&part, "cannot write", e))?;
        drop(buffered);
        std::fs::rename(&part, &path)
            .map_err(|e| io_error(&path, "cannot rename into place", e))?;
    }
    Ok((df, out))
}

/// A run's `ok` rows as `cbl fleet` groups flights (`analysis::fleet::group_table`): `models`
/// is the variant (`variant=NAME`), `controller` the variant's mode and settings; `None`
/// before any row is written.
pub fn fleet_rows(run: &Path, manifest: &crate::Manifest) -> Result<Option<DataFrame>> {
    let Some(rows) = read_rows(run)? else {
        return Ok(None);
    };
    let mut settings = Vec::new();
    for v in &manifest.variants {
        let mut s = v.mode.name().to_string();
        if let Some(c) = &v.config {
            s.push_str(&format!(
                " {}",
                c.path.file_name().unwrap_or_default().to_string_lossy()
            ));
        }
        for set in &v.set {
            s.push_str(&format!(" {set}"));
        }
        settings.push((v.name.clone(), s));
    }
    let mut controller = lit("-");
    for (name, s) in settings.into_iter().rev() {
        controller = when(col("variant").eq(lit(name)))
            .then(lit(s))
            .otherwise(controller);
    }
    let df = rows
        .lazy()
        .filter(col("status").eq(lit("ok")))
        .with_columns([
            concat_variant().alias("models"),
            controller.alias("controller"),
        ])
        .collect()?;
    Ok(Some(df))
}

fn concat_variant() -> Expr {
    col("variant").cast(DataType::String)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Variants named like a number or a date read back as the text they are.
    #[test]
    fn variant_names_are_text_whatever_they_look_like() {
        let run = tempfile::tempdir().unwrap();
        let names = ["7", "2026-12-15", "v2"];
        for (k, name) in names.iter().enumerate() {
            let mut row = Row::failed(format!("f{k}"), format!("id{k}"), "00".repeat(32));
            row.status = "ok";
            let path = run
                .path()
                .join("rows")
                .join(format!("variant={name}"))
                .join(format!("f{k}.parquet"));
            write_row(&path, &row).unwrap();
        }
        let df = read_rows(run.path()).unwrap().unwrap();
        let variant = df.column("variant").unwrap();
        assert_eq!(variant.dtype(), &DataType::String);
        let mut got: Vec<String> = variant
            .str()
            .unwrap()
            .iter()
            .map(|v| v.unwrap().to_string())
            .collect();
        got.sort();
        let mut want = names.map(String::from).to_vec();
        want.sort();
        assert_eq!(got, want);
    }
}
