//! The recorder library: what it drops, and that it says so.

use flightlog::FlightLog;
use flightlog::messages::*;
use flightlog::metadata::FlightMetadata;
use recorder::{Recorder, RecorderOptions};

#[test]
fn a_full_queue_drops_images_only_and_says_so() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("drops.mcap");
    let recorder = Recorder::start(
        &path,
        &FlightMetadata::default(),
        RecorderOptions {
            queue_frames: 0,
            ..RecorderOptions::default()
        },
    )
    .unwrap();
    for seq in 0..5u64 {
        let t = 1_000 + seq;
        let kept = recorder.image(
            t,
            seq,
            CompressedImage {
                header: Header::new(t, "camera"),
                format: "jpeg".into(),
                data: vec![1, 2, 3],
            },
        );
        assert!(!kept);
        recorder.estimate(
            t,
            CblEstimate {
                frame_seq: seq,
                ..Default::default()
            },
        );
        recorder.command(
            t,
            ControlCommand {
                frame_seq: seq,
                ..Default::default()
            },
        );
    }
    let summary = recorder.finish().unwrap();
    assert_eq!(summary.frames_dropped, 5);
    let log = FlightLog::open(&path).unwrap();
    let count = |topic| {
        log.channel_by_topic(topic)
            .map(|c| log.message_counts().get(&c.id).copied().unwrap_or(0))
            .unwrap_or(0)
    };
    assert_eq!(count(TOPIC_IMAGE), 0);
    assert_eq!(count(TOPIC_ESTIMATE), 5);
    assert_eq!(count(TOPIC_COMMAND), 5);
    let events: Vec<FlightEvent> = log
        .read::<FlightEvent>()
        .unwrap()
        .map(|e| e.unwrap().message)
        .collect();
    assert_eq!(events.len(), 5);
    assert!(
        events
            .iter()
            .all(|e| e.kind == EventKind::FrameDropped && e.has_frame_seq)
    );
}

/// The wall-clock flush follows the clock it is given: on a manual clock nothing is flushed
/// until the clock is moved past a second, whatever the real time.
#[test]
fn the_wall_clock_flush_follows_the_clock_it_is_given() {
    use std::sync::Arc;
    use std::time::{Duration, Instant};

    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("clocked.mcap");
    let clock = Arc::new(flightlog::clock::ManualClock::new());
    let recorder = Recorder::start(
        &path,
        &FlightMetadata::default(),
        RecorderOptions {
            flush_every_ns: u64::MAX, // only the wall-clock rule can flush
            wall_clock_flush: true,
            clock: clock.clone(),
            ..RecorderOptions::default()
        },
    )
    .unwrap();
    let part = dir.path().join("clocked.mcap.part");
    let estimates_on_disk = || {
        FlightLog::open(&part)
            .ok()
            .and_then(|log| {
                let channel = log.channel_by_topic(TOPIC_ESTIMATE)?.id;
                Some(log.message_counts().get(&channel).copied().unwrap_or(0))
            })
            .unwrap_or(0)
    };
    let estimate = |seq| CblEstimate {
        frame_seq: seq,
        ..Default::default()
    };
    recorder.estimate(1_000, estimate(0));
    recorder.estimate(2_000, estimate(1));
    assert_eq!(
        estimates_on_disk(),
        0,
        "nothing flushed before the clock moves"
    );
    // Each message after the clock has moved a second past the last flush is followed by a
    // flush (the writer thread may start, or take the first messages, after a move: keep
    // moving the clock until it has seen one).
    let waiting = Instant::now();
    let mut seq = 2;
    while estimates_on_disk() == 0 {
        assert!(
            waiting.elapsed() < Duration::from_secs(30),
            "the writer never flushed after the clock moved"
        );
        clock.advance(Duration::from_millis(1500));
        recorder.estimate(1_000 * (seq + 1), estimate(seq));
        seq += 1;
        std::thread::sleep(Duration::from_millis(1));
    }
    recorder.finish().unwrap();
}
