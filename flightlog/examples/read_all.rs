//! Reads every message of a flight log raw (no decoding), as a baseline against other MCAP
//! readers: `read_all FILE` prints the messages and bytes read and the seconds it took.

use std::time::Instant;

fn main() {
    let Some(path) = std::env::args().nth(1) else {
        eprintln!("usage: read_all FILE.mcap");
        std::process::exit(2);
    };
    let start = Instant::now();
    let log = match flightlog::FlightLog::open(std::path::Path::new(&path)) {
        Ok(log) => log,
        Err(e) => {
            eprintln!("read_all: {e}");
            std::process::exit(1);
        }
    };
    let (mut messages, mut bytes) = (0u64, 0u64);
    let iter = match log.messages(None) {
        Ok(iter) => iter,
        Err(e) => {
            eprintln!("read_all: {e}");
            std::process::exit(1);
        }
    };
    for m in iter.flatten() {
        messages += 1;
        bytes += m.data.len() as u64;
    }
    println!(
        "{messages} messages, {bytes} bytes, {:.3} s",
        start.elapsed().as_secs_f64()
    );
}
