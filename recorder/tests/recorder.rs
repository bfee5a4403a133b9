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
