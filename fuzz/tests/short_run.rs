//! The fuzzer's short run, part of the test suite: 20 000 mutants of the built-in seeds and the
//! MCAP conformance files through every reader, recovery and the bag source. No panic, no
//! hang, every recovery complete; and reading a hostile file never holds more than a bounded
//! amount of memory (a length field set to 4 GiB must not allocate it).

use std::path::PathBuf;
use std::time::Duration;

#[test]
fn twenty_thousand_mutants_no_panic_no_hang() {
    let dir = tempfile::tempdir().unwrap();
    let mut seeds = fuzz::builtin_seeds(dir.path()).unwrap();
    let conformance = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../tests/conformance/data");
    seeds.extend(fuzz::seeds_from_dir(&conformance).unwrap());
    assert!(seeds.len() > 400, "{} seeds", seeds.len());
    let inputs = std::env::var("CBL_FUZZ_INPUTS")
        .ok()
        .and_then(|n| n.parse().ok())
        .unwrap_or(20_000);
    let config = fuzz::Config {
        seed: 1,
        inputs,
        first: 0,
        jobs: std::thread::available_parallelism().map_or(2, |n| n.get()),
        hang_limit: Duration::from_secs(20),
        save_failures: std::env::var_os("CBL_FUZZ_SAVE").map(PathBuf::from),
        generation: 1000,
    };
    let report = fuzz::run(&seeds, &config, &|_| {}).unwrap();
    eprintln!("{}", serde_json::to_string_pretty(&report).unwrap());
    assert!(report.failures.is_empty(), "{:#?}", report.failures);
    assert_eq!(report.opened + report.refused, inputs);
    // The mutants reach deep: most open, many recover, the bag source delivers frames.
    assert!(report.opened > inputs / 2, "{report:?}");
    assert!(report.recovered > inputs / 4, "{report:?}");
    assert!(
        report.bag_frames > 0 && report.problems_reported > 0,
        "{report:?}"
    );
    assert!(
        report.peak_rss_mib < 1024.0,
        "peak memory {} MiB",
        report.peak_rss_mib
    );
}
