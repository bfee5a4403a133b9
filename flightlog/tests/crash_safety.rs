//! A flight log cut short anywhere, or damaged anywhere, still gives every message of every
//! intact chunk, and `recover` turns it into a complete file.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use flightlog::{FlightLog, Integrity, RawMessage, WriterOptions, recover, synthetic};

/// A synthetic flight with many small chunks (flushed every 6 frames, as a recorder flushing
/// once a second would at 6 fps), images of fake bytes.
fn write_flight(dir: &Path) -> PathBuf {
    let path = dir.join("flight.mcap");
    let options = WriterOptions {
        chunk_size: 16 * 1024,
        zstd: true,
        ..WriterOptions::default()
    };
    synthetic::write_flight(&path, 90, 6, &options, |truth| {
        (0..700)
            .map(|i| (truth.frame_seq as usize * 7 + i) as u8)
            .collect()
    })
    .unwrap();
    path
}

fn all_messages(log: &FlightLog) -> Vec<RawMessage> {
    log.messages(None)
        .unwrap()
        .collect::<Result<Vec<_>, _>>()
        .unwrap()
}

/// (chunk start offset, chunk record length) of every chunk, from the complete file's index.
fn chunks(path: &Path) -> Vec<(u64, u64)> {
    let bytes = std::fs::read(path).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let mut chunks: Vec<_> = summary
        .chunk_indexes
        .iter()
        .map(|c| (c.chunk_start_offset, c.chunk_length))
        .collect();
    chunks.sort();
    chunks
}

fn cut_copy(source: &Path, at: u64, dir: &Path) -> PathBuf {
    let bytes = std::fs::read(source).unwrap();
    let path = dir.join(format!("cut-{at}.mcap"));
    std::fs::write(&path, &bytes[..at as usize]).unwrap();
    path
}

#[test]
fn cut_anywhere_keeps_every_complete_chunk() {
    let dir = tempfile::tempdir().unwrap();
    let full_path = write_flight(dir.path());
    let full = FlightLog::open(&full_path).unwrap();
    assert!(full.integrity().is_complete());
    let originals = all_messages(&full);
    let chunks = chunks(&full_path);
    assert!(chunks.len() >= 10, "want many chunks, got {}", chunks.len());
    let data_end = chunks.iter().map(|(o, l)| o + l).max().unwrap();
    let file_len = full.file_len();
    let summary_start = mcap::read::footer(&std::fs::read(&full_path).unwrap())
        .unwrap()
        .summary_start;

    // Cut inside chunks, exactly between chunks, one byte either side, and in the summary.
    let mut cuts = Vec::new();
    for &(offset, len) in &chunks {
        cuts.extend([
            offset,
            offset + 1,
            offset + 9,
            offset + len / 2,
            offset + len - 1,
        ]);
        cuts.push(offset + len);
    }
    cuts.extend([
        data_end + 5,
        summary_start - 1,
        summary_start,
        summary_start + 3,
    ]);
    cuts.extend([(summary_start + file_len) / 2, file_len - 1]);
    cuts.sort();
    cuts.dedup();

    for cut in cuts {
        let path = cut_copy(&full_path, cut, dir.path());
        let log = FlightLog::open(&path).unwrap_or_else(|e| panic!("cut at {cut}: {e}"));
        assert!(!log.integrity().is_complete(), "cut at {cut}");
        let expected: Vec<&RawMessage> = originals
            .iter()
            .filter(|m| {
                chunks
                    .iter()
                    .any(|&(o, l)| o == m.record_offset && o + l <= cut)
            })
            .collect();
        let got = all_messages(&log);
        assert_eq!(got.len(), expected.len(), "cut at {cut}");
        assert!(
            got.iter().zip(&expected).all(|(a, b)| a == *b),
            "cut at {cut}"
        );
        assert_eq!(log.message_count(), expected.len() as u64, "cut at {cut}");
        if cut >= summary_start {
            assert!(
                matches!(log.integrity(), Integrity::SummaryMissing { .. }),
                "cut at {cut}"
            );
        } else {
            assert!(
                matches!(log.integrity(), Integrity::Truncated { .. }),
                "cut at {cut}"
            );
        }
        // The metadata was flushed with the first chunk, so it survives every cut past it.
        if cut >= chunks[0].0 + chunks[0].1 {
            assert_eq!(log.metadata().flight.source, "synthetic", "cut at {cut}");
        }

        let fixed = dir.path().join(format!("fixed-{cut}.mcap"));
        let report = recover(&path, &fixed).unwrap();
        assert_eq!(report.messages_recovered(), expected.len() as u64);
        let fixed_log = FlightLog::open(&fixed).unwrap();
        assert!(
            fixed_log.integrity().is_complete(),
            "recovered from cut at {cut}"
        );
        let again = all_messages(&fixed_log);
        assert_eq!(again.len(), expected.len());
        for (a, b) in again.iter().zip(&expected) {
            assert_eq!(
                (a.channel_id, a.sequence, a.log_time_ns, &a.data),
                (b.channel_id, b.sequence, b.log_time_ns, &b.data)
            );
        }
        assert_eq!(fixed_log.metadata_records(), log.metadata_records());
    }
}

#[test]
fn a_corrupt_chunk_is_skipped_and_reported() {
    let dir = tempfile::tempdir().unwrap();
    let full_path = write_flight(dir.path());
    let originals = all_messages(&FlightLog::open(&full_path).unwrap());
    let chunks = chunks(&full_path);
    let (victim, victim_len) = chunks[chunks.len() / 2];
    let mut bytes = std::fs::read(&full_path).unwrap();
    // Flip bytes in the middle of the compressed data: the record framing stays intact.
    for b in &mut bytes[(victim + victim_len / 2) as usize..][..8] {
        *b ^= 0x5a;
    }
    let damaged = dir.path().join("damaged.mcap");
    std::fs::write(&damaged, &bytes).unwrap();

    let survivors: Vec<_> = originals
        .iter()
        .filter(|m| m.record_offset != victim)
        .collect();

    // Through the index: the damaged chunk is one error, the rest reads.
    let indexed = FlightLog::open(&damaged).unwrap();
    assert!(indexed.is_indexed());
    let (ok, errors): (Vec<_>, Vec<_>) = indexed.messages(None).unwrap().partition(Result::is_ok);
    assert_eq!(errors.len(), 1);
    assert!(
        errors[0]
            .as_ref()
            .unwrap_err()
            .to_string()
            .contains(&format!("byte {victim}"))
    );
    assert_eq!(ok.len(), survivors.len());

    // Recovery reads past it too and says what was lost.
    let fixed = dir.path().join("fixed.mcap");
    let report = recover(&damaged, &fixed).unwrap();
    assert!(report.lost_anything());
    assert_eq!(report.problems.len(), 1);
    assert_eq!(report.problems[0].offset, victim);
    assert_eq!(report.messages_recovered(), survivors.len() as u64);
    let fixed_log = FlightLog::open(&fixed).unwrap();
    assert!(fixed_log.integrity().is_complete());
    assert_eq!(all_messages(&fixed_log).len(), survivors.len());
}

#[test]
fn damage_anywhere_never_panics() {
    let dir = tempfile::tempdir().unwrap();
    let full_path = write_flight(dir.path());
    let bytes = std::fs::read(&full_path).unwrap();
    let step = (bytes.len() / 150).max(1);
    for at in (0..bytes.len()).step_by(step) {
        for pattern in [0xffu8, 0x00, 0x5a] {
            let mut damaged = bytes.clone();
            for b in &mut damaged[at..(at + 4).min(bytes.len())] {
                *b = pattern;
            }
            let path = dir.path().join("d.mcap");
            std::fs::write(&path, &damaged).unwrap();
            // Any outcome is fine except a panic; errors must name the file.
            match FlightLog::open(&path) {
                Ok(log) => {
                    let _ = log.survey(|_, _| {}).map(|(topics, _)| topics.len());
                    let _ = log.frames(true);
                }
                Err(e) => assert!(e.to_string().contains("d.mcap"), "{e}"),
            }
            let _ = recover(&path, &dir.path().join("r.mcap"));
        }
    }
}

#[test]
fn frames_join_every_topic_on_frame_seq() {
    let dir = tempfile::tempdir().unwrap();
    let log = FlightLog::open(&write_flight(dir.path())).unwrap();
    let (rows, problems) = log.frames(true).unwrap();
    assert!(problems.is_empty());
    assert_eq!(rows.len(), 90);
    let mut processed = 0;
    for row in &rows {
        let truth = row.truth.as_ref().unwrap();
        assert_eq!(truth.message.frame_seq, row.frame_seq);
        assert_eq!(
            row.image.is_some(),
            row.frame_seq != 45,
            "frame 45 is the dropped one"
        );
        if let Some(image) = &row.image {
            assert_eq!(image.message.header.stamp, truth.message.header.stamp);
        }
        let processed_here = row.frame_seq % 5 != 4;
        assert_eq!(row.estimate.is_some(), processed_here);
        assert_eq!(row.command.is_some(), processed_here);
        assert_eq!(row.timing.is_some(), processed_here);
        if let Some(estimate) = &row.estimate {
            processed += 1;
            assert_eq!(
                estimate.message.distance.is_nan(),
                !estimate.message.distance_evaluated
            );
            let timing = &row.timing.as_ref().unwrap().message;
            assert_eq!(timing.capture_ns as u64, truth.message.header.stamp.as_ns());
        }
    }
    assert_eq!(processed, 72);
    let counts: BTreeMap<String, u64> = log
        .message_counts()
        .iter()
        .map(|(id, n)| (log.channels()[id].topic.clone(), *n))
        .collect();
    assert_eq!(counts["/cbl/event"], 3);
}

#[test]
fn same_flight_twice_gives_the_same_bytes() {
    let dir = tempfile::tempdir().unwrap();
    let a = dir.path().join("a");
    let b = dir.path().join("b");
    std::fs::create_dir_all(&a).unwrap();
    std::fs::create_dir_all(&b).unwrap();
    let (a, b) = (write_flight(&a), write_flight(&b));
    assert_eq!(
        flightlog::sha256_file(&a).unwrap(),
        flightlog::sha256_file(&b).unwrap()
    );
}

#[test]
fn a_broken_record_header_is_skipped_to_the_next_chunk() {
    let dir = tempfile::tempdir().unwrap();
    let full_path = write_flight(dir.path());
    let originals = all_messages(&FlightLog::open(&full_path).unwrap());
    let chunks = chunks(&full_path);
    let (victim, _) = chunks[chunks.len() / 3];
    for (name, damage) in [("opcode", 0usize), ("length", 5)] {
        let mut bytes = std::fs::read(&full_path).unwrap();
        bytes[victim as usize + damage] = if damage == 0 { 0x00 } else { 0x7f };
        let damaged = dir.path().join(format!("broken-{name}.mcap"));
        std::fs::write(&damaged, &bytes).unwrap();
        let fixed = dir.path().join(format!("fixed-{name}.mcap"));
        let report = recover(&damaged, &fixed).unwrap();
        let survivors = originals
            .iter()
            .filter(|m| m.record_offset != victim)
            .count() as u64;
        assert_eq!(
            report.messages_recovered(),
            survivors,
            "{name}: every other chunk is kept"
        );
        assert_eq!(report.bytes_lost_at_end, 0, "{name}");
        assert!(
            report
                .problems
                .iter()
                .any(|p| p.offset == victim && p.what.contains("skipped")),
            "{name}: {:?}",
            report.problems
        );
        assert!(FlightLog::open(&fixed).unwrap().integrity().is_complete());
    }
}
