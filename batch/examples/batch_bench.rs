//! Batch runs at scale: plan, status, merge and `ab` over 1 000 and 10 000 small synthetic
//! flights (10 000 × 2 variants = 20 000 rows), side by side so growth shows as a ratio, with
//! the peak memory each step adds; and the per-item overhead of a run (the skip check of a
//! done item, the manifest read) — what a shard costs beyond the replays themselves.
//!
//! `cargo run --release --example batch_bench -- [FLIGHTS…]` (default 1000 10000).

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

use batch::{AbOptions, Manifest, Mode, Row, VariantSpec};

/// Peak resident memory so far, MiB (VmHWM).
fn peak_mib() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM:"))
                .and_then(|l| l.split_whitespace().nth(1))
                .and_then(|kb| kb.parse::<f64>().ok())
        })
        .map_or(f64::NAN, |kb| kb / 1024.0)
}

fn variant(name: &str) -> VariantSpec {
    VariantSpec {
        name: name.into(),
        angle_model: None,
        distance_model: None,
        models: None,
        config: None,
        set: vec![format!(
            "delta_theta_deg={}",
            if name == "a" { 5 } else { 3 }
        )],
        mode: Mode::Controller,
    }
}

struct Figures {
    flights: usize,
    plan_s: f64,
    manifest_bytes: u64,
    rows_s: f64,
    status_s: f64,
    merge_s: f64,
    ab_s: f64,
    skip_us: f64,
    peak_mib: f64,
}

fn measure(dir: &Path, n: usize) -> Figures {
    let flights_dir = dir.join(format!("flights-{n}"));
    std::fs::create_dir_all(&flights_dir).unwrap();
    let options = flightlog::WriterOptions::default();
    let mut flights = Vec::with_capacity(n);
    for i in 0..n {
        let path = flights_dir.join(format!("f{i:05}.mcap"));
        // 20 to 69 frames: different bytes, one flight id (names told apart by sha256).
        flightlog::synthetic::write_flight(&path, 20 + (i % 50) as u64, 30, &options, |_| {
            vec![0xff, 0xd8, 0xff, 0xd9]
        })
        .unwrap();
        flights.push(path);
    }
    let run = dir.join(format!("run-{n}"));
    let t = Instant::now();
    let manifest = batch::plan(
        &flights,
        &[variant("a"), variant("b")],
        &batch::PlanOptions {
            shards: 100,
            balance_by_size: false,
            model_dirs: &[],
            toolkit: "bench",
            engine: pilot::EngineKind::Exact,
            require_platform: None,
        },
        &run,
        &mut |_| {},
    )
    .unwrap();
    let plan_s = t.elapsed().as_secs_f64();
    let manifest_bytes = std::fs::metadata(Manifest::path(&run)).unwrap().len();
    // Rows as a run writes them (metrics synthetic: only the table matters here).
    let t = Instant::now();
    for (fi, vi) in manifest.items() {
        let (f, v) = (&manifest.flights[fi], &manifest.variants[vi]);
        let x = (fi as f64 * 0.618).fract();
        let metrics: BTreeMap<String, f64> = analysis::scalar_names()
            .into_iter()
            .map(|m| (m, x + if vi == 1 { 0.01 } else { 0.0 }))
            .collect();
        let row = Row {
            flight: f.name.clone(),
            flight_id: f.flight_id.clone(),
            source_sha256: f.sha256.clone(),
            status: "ok",
            reason: String::new(),
            conditions: "-".into(),
            platform: "cbl-exact/1".into(),
            wind_mps: None,
            corridor_width_m: Some(2.0 + x),
            metrics,
        };
        batch::write_row(&batch::row_path(&run, &v.name, &f.name), &row).unwrap();
    }
    let rows_s = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let status = batch::status(&run).unwrap();
    let status_s = t.elapsed().as_secs_f64();
    assert!(status.resubmit.is_empty());
    let t = Instant::now();
    let (merged, _) = batch::merge(&run, false).unwrap();
    let merge_s = t.elapsed().as_secs_f64();
    assert_eq!(merged.height(), 2 * n);
    let t = Instant::now();
    let report = batch::ab(&merged, "a", "b", &AbOptions::default()).unwrap();
    let ab_s = t.elapsed().as_secs_f64();
    assert_eq!(report.paired_flights, n);
    // A shard whose items are all done: the cost of reading the manifest and skipping.
    let recorder = flightlog::metadata::RecorderInfo::default();
    let t = Instant::now();
    let mut items = 0;
    for shard in 0..manifest.shards {
        let r = batch::run_shard(&run, Some(shard), &recorder, &mut |_, _| {}).unwrap();
        items += r.items;
        assert_eq!(r.skipped, r.items);
    }
    let skip_us = t.elapsed().as_secs_f64() * 1e6 / items as f64;
    Figures {
        flights: n,
        plan_s,
        manifest_bytes,
        rows_s,
        status_s,
        merge_s,
        ab_s,
        skip_us,
        peak_mib: peak_mib(),
    }
}

fn main() {
    let sizes: Vec<usize> = std::env::args()
        .skip(1)
        .map(|a| a.parse().expect("flight counts"))
        .collect();
    let sizes = if sizes.is_empty() {
        vec![1000, 10_000]
    } else {
        sizes
    };
    let dir = tempfile::tempdir().unwrap();
    let figures: Vec<Figures> = sizes.iter().map(|n| measure(dir.path(), *n)).collect();
    println!(
        "{:>8} {:>9} {:>10} {:>11} {:>9} {:>9} {:>8} {:>13} {:>9}",
        "flights",
        "plan s",
        "manifest",
        "rows s",
        "status s",
        "merge s",
        "ab s",
        "skip µs/item",
        "peak MiB"
    );
    for f in &figures {
        println!(
            "{:>8} {:>9.2} {:>9.1}M {:>11.2} {:>9.2} {:>9.2} {:>8.2} {:>13.0} {:>9.0}",
            f.flights,
            f.plan_s,
            f.manifest_bytes as f64 / 1e6,
            f.rows_s,
            f.status_s,
            f.merge_s,
            f.ab_s,
            f.skip_us,
            f.peak_mib
        );
    }
    if let [small, large] = figures.as_slice() {
        let k = large.flights as f64 / small.flights as f64;
        println!(
            "growth for {k:.0}× the flights: plan {:.1}×, rows {:.1}×, status {:.1}×, merge {:.1}×, ab {:.1}× \
             (linear = {k:.0}×); per item: plan {:.2} ms, row {:.2} ms, skip {:.0} µs",
            large.plan_s / small.plan_s,
            large.rows_s / small.rows_s,
            large.status_s / small.status_s,
            large.merge_s / small.merge_s,
            large.ab_s / small.ab_s,
            1e3 * large.plan_s / large.flights as f64,
            1e3 * large.rows_s / (2 * large.flights) as f64,
            large.skip_us
        );
    }
}
