//! Analysis speed and memory, side by side in one run:
//! `cargo run --release -p analysis --example analysis_bench -- [MINUTES] [ROUNDS] [FLEET]`
//! (default a 60-minute flight, 3 rounds, a fleet of 1000 flights of 10 s).
//!
//! A synthetic flight (`flightlog::synthetic`: 30 fps, every frame an image of 15 KiB of
//! incompressible bytes like a JPEG, truth, four frames in five processed) is written once.
//! Then, each in a child process so its peak memory is its own, in alternating rounds:
//! * read: `flightlog` reads every non-image message (estimates, commands, timings, events,
//!   truth) and decodes it: the least any analysis must do;
//! * analyze: `analysis::read_flight` + `analysis::analyze` (frame table, every metric);
//! * fleet: read and analyse every flight of a fleet of short flights and build the flights
//!   and group tables.

use std::path::Path;
use std::process::Command;
use std::time::Instant;

use flightlog::messages::*;
use flightlog::{FlightLog, WriterOptions};

fn peak_rss_mib() -> f64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    status
        .lines()
        .find(|l| l.starts_with("VmHWM:"))
        .and_then(|l| l.split_whitespace().nth(1))
        .and_then(|kb| kb.parse::<f64>().ok())
        .map(|kb| kb / 1024.0)
        .unwrap_or(f64::NAN)
}

/// Image bytes that compress like a JPEG (not at all), different per frame.
fn image(seq: u64) -> Vec<u8> {
    let mut x = seq.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1;
    (0..15 * 1024)
        .map(|_| {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            (x >> 24) as u8
        })
        .collect()
}

fn read_only(path: &Path) -> u64 {
    let log = FlightLog::open(path).unwrap();
    let topics = [
        TOPIC_ESTIMATE,
        TOPIC_COMMAND,
        TOPIC_TIMING,
        TOPIC_EVENT,
        TOPIC_TRUTH,
    ];
    let ids: std::collections::BTreeMap<u16, String> = log
        .channels()
        .values()
        .map(|c| (c.id, c.topic.clone()))
        .collect();
    let mut n = 0;
    for m in log.messages(Some(&topics)).unwrap() {
        let m = m.unwrap();
        let ok = match ids[&m.channel_id].as_str() {
            TOPIC_ESTIMATE => decode::<CblEstimate>(&m.data).is_ok(),
            TOPIC_COMMAND => decode::<ControlCommand>(&m.data).is_ok(),
            TOPIC_TIMING => decode::<StageTiming>(&m.data).is_ok(),
            TOPIC_EVENT => decode::<FlightEvent>(&m.data).is_ok(),
            _ => decode::<TruthState>(&m.data).is_ok(),
        };
        n += u64::from(ok);
    }
    n
}

fn child(mode: &str, path: &str) {
    let t = Instant::now();
    let what = match mode {
        "read" => read_only(Path::new(path)),
        "analyze" => {
            let flight = analysis::read_flight(Path::new(path)).unwrap();
            let read_s = t.elapsed().as_secs_f64();
            let table = analysis::frame_table(&flight).unwrap();
            let table_s = t.elapsed().as_secs_f64();
            let m = analysis::analyze_table(
                &flight,
                &table,
                &analysis::Thresholds::for_flight(&flight),
            )
            .unwrap();
            eprintln!(
                "read_flight {read_s:.3} s (peak {:.0} MiB), frame table {:.3} s, metrics {:.3} s",
                peak_rss_mib(),
                table_s - read_s,
                t.elapsed().as_secs_f64() - table_s
            );
            m.frames.received
        }
        _ => {
            let mut files: Vec<_> = std::fs::read_dir(path)
                .unwrap()
                .map(|e| e.unwrap().path())
                .collect();
            files.sort();
            let rows: Vec<(analysis::FlightMetrics, String)> = files
                .iter()
                .map(|f| {
                    let flight = analysis::read_flight(f).unwrap();
                    let m = analysis::analyze(&flight, &analysis::Thresholds::for_flight(&flight))
                        .unwrap();
                    (m, String::new())
                })
                .collect();
            let table = analysis::fleet::flights_table(&rows).unwrap();
            let groups = analysis::fleet::group_table(&table).unwrap();
            std::hint::black_box(groups);
            rows.len() as u64
        }
    };
    println!("{} {} {}", t.elapsed().as_secs_f64(), peak_rss_mib(), what);
}

fn run(mode: &str, path: &Path) -> (f64, f64) {
    let out = Command::new(std::env::current_exe().unwrap())
        .args(["--child", mode, path.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    let f: Vec<f64> = text
        .split_whitespace()
        .filter_map(|v| v.parse().ok())
        .collect();
    (f[0], f[1])
}

fn median(v: &[f64]) -> f64 {
    let mut v = v.to_vec();
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.first().map(String::as_str) == Some("--child") {
        return child(&args[1], &args[2]);
    }
    let numbers: Vec<u64> = args.iter().filter_map(|a| a.parse().ok()).collect();
    let minutes = numbers.first().copied().unwrap_or(60);
    let rounds = numbers.get(1).copied().unwrap_or(3) as usize;
    let fleet_n = numbers.get(2).copied().unwrap_or(1000);
    let dir = tempfile::tempdir().unwrap();
    let flight = dir.path().join("long.mcap");
    let frames = minutes * 60 * 30;
    let t = Instant::now();
    let summary =
        flightlog::synthetic::write_flight(&flight, frames, 30, &WriterOptions::default(), |t| {
            image(t.frame_seq)
        })
        .unwrap();
    println!(
        "flight: {minutes} min, {frames} frames, {:.0} MiB, written in {:.1} s",
        summary.file_bytes as f64 / (1 << 20) as f64,
        t.elapsed().as_secs_f64()
    );
    // The same flight in the layout of files written before frames and telemetry had chunks of
    // their own.
    let mixed = dir.path().join("long-mixed.mcap");
    let mixed_options = WriterOptions {
        separate_frames: false,
        ..WriterOptions::default()
    };
    let mixed_summary =
        flightlog::synthetic::write_flight(&mixed, frames, 30, &mixed_options, |t| {
            image(t.frame_seq)
        })
        .unwrap();
    let fleet = dir.path().join("fleet");
    std::fs::create_dir(&fleet).unwrap();
    for i in 0..fleet_n {
        flightlog::synthetic::write_flight(
            &fleet.join(format!("f{i:05}.mcap")),
            300,
            30,
            &WriterOptions::default(),
            |_| vec![0xff, 0xd8, 0xff, 0xd9],
        )
        .unwrap();
    }
    let (mut read, mut analyze, mut read_mem, mut analyze_mem, mut fleet_t, mut fleet_mem) =
        (vec![], vec![], vec![], vec![], vec![], vec![]);
    let (mut mixed_read, mut mixed_analyze, mut mixed_mem) = (vec![], vec![], vec![]);
    for _ in 0..rounds {
        let (t, m) = run("read", &flight);
        read.push(t);
        read_mem.push(m);
        let (t, m) = run("analyze", &flight);
        analyze.push(t);
        analyze_mem.push(m);
        mixed_read.push(run("read", &mixed).0);
        let (t, m) = run("analyze", &mixed);
        mixed_analyze.push(t);
        mixed_mem.push(m);
        let (t, m) = run("fleet", &fleet);
        fleet_t.push(t);
        fleet_mem.push(m);
    }
    let (read, analyze) = (median(&read), median(&analyze));
    let size_mib = summary.file_bytes as f64 / (1 << 20) as f64;
    println!("| run | time | peak memory |");
    println!("|---|---|---|");
    println!(
        "| read the non-image messages (flightlog) | {read:.2} s | {:.0} MiB |",
        median(&read_mem)
    );
    println!(
        "| analyze (read_flight + analyze) | {analyze:.2} s | {:.0} MiB |",
        median(&analyze_mem)
    );
    println!(
        "| the same flight with frames and telemetry in shared chunks ({:.0} MiB): read | {:.2} s | |",
        mixed_summary.file_bytes as f64 / (1 << 20) as f64,
        median(&mixed_read)
    );
    println!(
        "| the same flight, shared chunks: analyze | {:.2} s | {:.0} MiB |",
        median(&mixed_analyze),
        median(&mixed_mem)
    );
    println!(
        "| fleet of {fleet_n} flights of 10 s (one thread) | {:.2} s | {:.0} MiB |",
        median(&fleet_t),
        median(&fleet_mem)
    );
    println!();
    println!(
        "analyze / read: {:.2}×; analyze peak memory: {:.1} % of the file",
        analyze / read,
        100.0 * median(&analyze_mem) / size_mib
    );
}
