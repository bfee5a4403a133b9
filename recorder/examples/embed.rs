//! Embedding the recorder in another flight loop: a stand-in camera and controller at 30 Hz,
//! every stage logged. `cargo run --release -p recorder --example embed -- OUT.mcap`.
//!
//! The loop only enqueues; the recorder's thread encodes and writes. Call `finish` at the end
//! (dropping the recorder finishes it too, without reporting errors).

use std::path::PathBuf;

use flightlog::messages::*;
use flightlog::metadata::{FlightInfo, FlightMetadata, RecorderInfo};
use recorder::{Recorder, RecorderOptions};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let out = PathBuf::from(
        std::env::args()
            .nth(1)
            .unwrap_or_else(|| "embedded.mcap".into()),
    );
    let metadata = FlightMetadata {
        flight: FlightInfo {
            id: "embedded-demo".into(),
            source: "my-camera".into(),
            vehicle: "my-drone".into(),
            ..Default::default()
        },
        recorder: RecorderInfo {
            toolkit_version: "my-stack 1.0".into(),
            ..Default::default()
        },
        ..Default::default()
    };
    let recorder = Recorder::start(&out, &metadata, RecorderOptions::default())?;
    let t0 = 1_700_000_000_000_000_000u64;
    for seq in 0..90u64 {
        // A 30 Hz loop would wait for its camera here; a short pause keeps this one honest.
        std::thread::sleep(std::time::Duration::from_millis(3));
        let capture = t0 + seq * 33_333_333;
        // Your camera: JPEG bytes and the time they were taken.
        let jpeg = vec![0xff, 0xd8, 0xff, 0xd9];
        recorder.image(
            capture,
            seq,
            CompressedImage {
                header: Header::new(capture, "camera"),
                format: "jpeg".into(),
                data: jpeg,
            },
        );
        // Your networks and controller.
        let decided = capture + 80_000_000;
        recorder.estimate(
            decided,
            CblEstimate {
                header: Header::new(capture, "camera"),
                frame_seq: seq,
                angle_rad: std::f64::consts::FRAC_PI_2,
                distance_evaluated: true,
                distance: 0.5,
            },
        );
        recorder.command(
            decided,
            ControlCommand {
                header: Header::new(decided, "base_link"),
                frame_seq: seq,
                action: Action::Forward,
                pitch: 0.3,
                ..Default::default()
            },
        );
    }
    let summary = recorder.finish()?;
    println!(
        "{}: {} messages, {} frames dropped",
        summary.file.path.display(),
        summary.messages,
        summary.frames_dropped
    );
    Ok(())
}
