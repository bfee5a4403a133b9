//! The background recorder on a full disk (a file size limit makes the writes fail with
//! EFBIG): it stops cleanly, says so, and what it wrote stays a readable, recoverable file.
//! One test per binary: the limit applies to the whole process.

use flightlog::messages::*;
use flightlog::metadata::FlightMetadata;
use flightlog::{FlightLog, Integrity, WriterOptions};
use recorder::{Recorder, RecorderOptions};

#[test]
fn a_full_disk_stops_the_recorder_cleanly_and_keeps_what_was_written() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("full.mcap");
    // SAFETY: ignoring SIGXFSZ (so exceeding the limit is a write error, not a kill) and
    // lowering this process's own file size limit.
    unsafe {
        libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
        let limit = libc::rlimit {
            rlim_cur: 256 * 1024,
            rlim_max: libc::RLIM_INFINITY,
        };
        assert_eq!(libc::setrlimit(libc::RLIMIT_FSIZE, &limit), 0);
    }
    let recorder = Recorder::start(
        &path,
        &FlightMetadata::default(),
        RecorderOptions {
            queue_frames: 1 << 16,
            flush_every_ns: 100_000_000,
            wall_clock_flush: false,
            writer: WriterOptions {
                chunk_size: 16 * 1024,
                ..WriterOptions::default()
            },
            ..RecorderOptions::default()
        },
    )
    .unwrap();
    // Incompressible frames, 4 KiB each, 30 a second: the limit is reached after ≈ 2 s.
    let mut state = 0x2545_f491_4f6c_dd1du64;
    let mut noise = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        state
    };
    let mut seq = 0u64;
    while !recorder.failed() && seq < 100_000 {
        let t = 1_000_000_000 + seq * 33_333_333;
        let data: Vec<u8> = (0..512).flat_map(|_| noise().to_le_bytes()).collect();
        recorder.image(
            t,
            seq,
            CompressedImage {
                header: Header::new(t, "camera"),
                format: "jpeg".into(),
                data,
            },
        );
        recorder.estimate(
            t,
            CblEstimate {
                frame_seq: seq,
                ..Default::default()
            },
        );
        seq += 1;
        if seq.is_multiple_of(64) {
            std::thread::yield_now();
        }
    }
    assert!(recorder.failed(), "the writer never failed ({seq} frames)");
    let error = recorder.finish().unwrap_err().to_string();
    unsafe {
        let limit = libc::rlimit {
            rlim_cur: libc::RLIM_INFINITY,
            rlim_max: libc::RLIM_INFINITY,
        };
        libc::setrlimit(libc::RLIMIT_FSIZE, &limit);
    }
    assert!(
        error.contains("full.mcap"),
        "the error names the file: {error}"
    );
    assert!(error.contains("File too large"), "{error}");
    assert!(!path.exists(), "nothing under the final name");
    let part = dir.path().join("full.mcap.part");
    let log = FlightLog::open(&part).unwrap();
    assert!(matches!(log.integrity(), Integrity::Truncated { .. }));
    let kept = log
        .channel_by_topic(TOPIC_IMAGE)
        .and_then(|c| log.message_counts().get(&c.id).copied())
        .unwrap_or(0);
    assert!(kept > 20, "{kept} frames kept of {seq}");
    let fixed = dir.path().join("fixed.mcap");
    let report = flightlog::recover(&part, &fixed).unwrap();
    assert!(report.messages_recovered() > 40);
    assert!(FlightLog::open(&fixed).unwrap().integrity().is_complete());
}
