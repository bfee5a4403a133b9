//! Many flights at once: one row per flight (its scalar metrics) and aggregates grouped by the
//! model versions and the controller configuration. Only the rows are kept, never the frames,
//! so thousands of flights fit in memory.

use std::collections::BTreeMap;

use polars::prelude::*;

use crate::Result;
use crate::metrics::FlightMetrics;

/// The group key of a flight: its models (file and short sha256) and a short hash of its
/// controller configuration.
pub fn group_key(metrics: &FlightMetrics, controller_toml: &str) -> (String, String) {
    let models = metrics
        .models
        .iter()
        .map(|(role, file, sha)| format!("{role}={file}@{}", &sha[..sha.len().min(8)]))
        .collect::<Vec<_>>()
        .join(" ");
    (models, config_hash(controller_toml))
}

/// What a flight flew in, as a group label: `wind 0.1 m/s, tilt` (the wind gust strength and
/// the vehicle model of its `cbl.sim` record), `-` for flights that are not simulated.
pub fn conditions(metadata: &flightlog::metadata::FlightMetadata) -> String {
    let Some(sim) = &metadata.sim else {
        return "-".into();
    };
    let model = match sim.params() {
        Ok(params) => params.vehicle.model,
        Err(_) => "vehicle unknown".into(),
    };
    format!("wind {} m/s, {model}", sim.wind_mps)
}

/// The short hash naming a controller configuration (its TOML as `cbl.pilot` records it).
pub fn config_hash(controller_toml: &str) -> String {
    flightlog::hex(&sha2_short(controller_toml.as_bytes()))
}

fn sha2_short(bytes: &[u8]) -> [u8; 4] {
    use sha2::Digest;
    let digest = sha2::Sha256::digest(bytes);
    std::array::from_fn(|i| digest.get(i).copied().unwrap_or(0))
}

/// One row per flight: file, flight id, models, controller hash, then every scalar metric.
pub fn flights_table(rows: &[(FlightMetrics, String)]) -> Result<DataFrame> {
    flights_table_with(rows, &[])
}

/// [`flights_table`] with extra text columns (e.g. the settings of a sweep), one value per
/// row, placed after the file.
pub fn flights_table_with(
    rows: &[(FlightMetrics, String)],
    labels: &[(String, Vec<String>)],
) -> Result<DataFrame> {
    let mut keys: Vec<String> = rows
        .iter()
        .flat_map(|(m, _)| m.scalars().into_keys())
        .collect();
    keys.sort();
    keys.dedup();
    let scalars: Vec<BTreeMap<String, f64>> = rows.iter().map(|(m, _)| m.scalars()).collect();
    let groups: Vec<(String, String)> = rows.iter().map(|(m, c)| group_key(m, c)).collect();
    let mut columns = vec![Column::new(
        "file".into(),
        rows.iter().map(|(m, _)| m.file.clone()).collect::<Vec<_>>(),
    )];
    for (name, values) in labels {
        columns.push(Column::new(name.as_str().into(), values.clone()));
    }
    columns.extend([
        Column::new(
            "flight_id".into(),
            rows.iter()
                .map(|(m, _)| m.flight_id.clone())
                .collect::<Vec<_>>(),
        ),
        Column::new(
            "models".into(),
            groups.iter().map(|g| g.0.clone()).collect::<Vec<_>>(),
        ),
        Column::new(
            "controller".into(),
            groups.iter().map(|g| g.1.clone()).collect::<Vec<_>>(),
        ),
        Column::new(
            "ending".into(),
            rows.iter()
                .map(|(m, _)| m.outcome.ending.clone())
                .collect::<Vec<_>>(),
        ),
    ]);
    for key in &keys {
        columns.push(Column::new(
            key.as_str().into(),
            scalars
                .iter()
                .map(|s| s.get(key).copied())
                .collect::<Vec<Option<f64>>>(),
        ));
    }
    Ok(DataFrame::new(rows.len(), columns)?)
}

/// The metrics aggregated per (models, controller, and `conditions` when the table has that
/// column): flights, how they ended (success rate; reached the end, crashes, lands, time
/// limits), and mean and standard deviation of the main figures.
pub fn group_table(flights: &DataFrame) -> Result<DataFrame> {
    let figures = [
        "duration_s",
        "distance_m",
        "speed_mps",
        "time_near_cbl_share",
        "truth_time_near_cbl_share",
        "corrections_per_min",
        "roll_reversals_per_min",
        "yaw_reversals_per_min",
        "action_changes_per_s",
        "roll_variation_per_s",
        "saturated_share",
        "lateral_rms_m",
        "lateral_swing_amplitude_m",
        "lateral_swing_period_s",
        "latency_end_to_end_p50_ms",
        "theta_mae_deg",
    ];
    let present: Vec<&str> = figures
        .iter()
        .copied()
        .filter(|f| flights.column(f).is_ok())
        .collect();
    let mut aggs = vec![
        len().alias("flights"),
        col("success").mean().alias("success_rate"),
        col("crashed").sum().alias("crashes"),
        col("landed").sum().alias("lands"),
    ];
    for (column, alias) in [
        ("end_of_corridor", "reached_end"),
        ("timed_out", "timeouts"),
    ] {
        if flights.column(column).is_ok() {
            aggs.push(col(column).sum().alias(alias));
        }
    }
    let mut keys = vec!["models", "controller"];
    if flights.column("conditions").is_ok() {
        keys.push("conditions");
    }
    for f in &present {
        aggs.push(col(*f).mean().alias(format!("{f}_mean")));
        aggs.push(col(*f).std(1).alias(format!("{f}_std")));
    }
    Ok(flights
        .clone()
        .lazy()
        .group_by_stable(keys.iter().map(|k| col(*k)).collect::<Vec<_>>())
        .agg(aggs)
        .sort(keys, SortMultipleOptions::default())
        .collect()?)
}

/// One cell of a table as plain data.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
#[serde(untagged)]
pub enum Cell {
    /// A number.
    Number(f64),
    /// Text.
    Text(String),
    /// Missing.
    Null,
}

/// The rows of a table as maps from column name to value (for printing and JSON).
pub fn records(df: &DataFrame) -> Vec<BTreeMap<String, Cell>> {
    let mut rows = vec![BTreeMap::new(); df.height()];
    for column in df.columns() {
        let name = column.name().to_string();
        let as_text = column.str().ok();
        let as_num = column.cast(&DataType::Float64).ok();
        for (i, row) in rows.iter_mut().enumerate() {
            let cell = if let Some(t) = as_text {
                t.get(i).map(|s| Cell::Text(s.to_string()))
            } else {
                as_num
                    .as_ref()
                    .and_then(|c| c.f64().ok().and_then(|c| c.get(i)))
                    .map(Cell::Number)
            };
            row.insert(name.clone(), cell.unwrap_or(Cell::Null));
        }
    }
    rows
}

#[cfg(test)]
mod tests {
    use flightlog::metadata::{FlightMetadata, SimInfo};

    #[test]
    fn conditions_name_the_wind_and_the_vehicle_model() {
        let with = |toml: &str| FlightMetadata {
            sim: Some(SimInfo {
                wind_mps: "0.3".into(),
                config_toml: toml.into(),
                ..SimInfo::default()
            }),
            ..FlightMetadata::default()
        };
        assert_eq!(super::conditions(&FlightMetadata::default()), "-");
        let tilt = "corridor_seed = 18446744073709551615\nseed = 1\nfps = 30.0\n\
                    [vehicle]\nmodel = \"tilt\"\ngust_sigma_mps = 0.3\n";
        assert_eq!(super::conditions(&with(tilt)), "wind 0.3 m/s, tilt");
        let legacy = "corridor_seed = 9\nseed = 1\nfps = 30.0\n[vehicle]\ngust_sigma_mps = 0.3\n";
        assert_eq!(super::conditions(&with(legacy)), "wind 0.3 m/s, velocity");
        assert_eq!(
            super::conditions(&with("not toml")),
            "wind 0.3 m/s, vehicle unknown"
        );
    }
}
