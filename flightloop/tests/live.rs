//! A live source (a camera on a wire): the loop sends each decision as soon as it is made,
//! never waiting for the next frame first, and a frame that arrived while the pilot was busy
//! waits for it (the newest one wins), as with a read-ahead source.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use flightlog::messages::*;
use flightlog::metadata::FlightInfo;
use flightloop::{Ending, FlyOptions, FrameProcessor, Source, SourceFrame, TimeMode, fly};
use pilot::{Decision, MeasuredStages, Step};
use recorder::{FlightSink, RecordingSummary};

type Log = Arc<Mutex<Vec<String>>>;

/// Frames that arrive at fixed wall times; the clock (ns) moves as the loop waits for one and
/// as the pilot works.
struct Camera {
    frames: VecDeque<SourceFrame>,
    now: Arc<AtomicU64>,
    log: Log,
}

impl Source for Camera {
    fn describe(&self) -> FlightInfo {
        FlightInfo::default()
    }
    fn next_frame(&mut self) -> flightloop::Result<Option<SourceFrame>> {
        let frame = self.frames.pop_front();
        if let Some(f) = &frame {
            self.now.fetch_max(f.arrival_ns, Ordering::Relaxed);
            self.log
                .lock()
                .unwrap()
                .push(format!("waited for {}", f.seq));
        }
        Ok(frame)
    }
    fn live(&self) -> bool {
        true
    }
    fn arrived_frame(&mut self) -> flightloop::Result<Option<SourceFrame>> {
        let now = self.now.load(Ordering::Relaxed);
        if self.frames.front().is_some_and(|f| f.arrival_ns <= now) {
            let frame = self.frames.pop_front();
            if let Some(f) = &frame {
                self.log.lock().unwrap().push(format!("took {}", f.seq));
            }
            return Ok(frame);
        }
        Ok(None)
    }
    fn now_ns(&self) -> u64 {
        self.now.load(Ordering::Relaxed)
    }
    fn closed_loop(&self) -> bool {
        true
    }
    fn send(&mut self, sent_ns: u64, _decision: &Decision) {
        self.log
            .lock()
            .unwrap()
            .push(format!("sent at {}", sent_ns / 1_000_000));
    }
}

/// A pilot that takes 50 ms a frame and decides FORWARD.
struct SlowPilot(Arc<AtomicU64>);

impl FrameProcessor for SlowPilot {
    fn process(&mut self, _frame: &SourceFrame) -> Result<Step, String> {
        self.0.fetch_add(50_000_000, Ordering::Relaxed);
        Ok(Step {
            angle_rad: std::f64::consts::FRAC_PI_2,
            distance: Some(0.5),
            decision: Decision {
                action: Action::Forward,
                pitch: 0.3,
                roll: 0.0,
                yaw: 0.0,
                out_of_bounds_s: 0.0,
            },
            measured: MeasuredStages {
                decode_ns: 10_000_000,
                preprocess_ns: 10_000_000,
                angle_ns: 20_000_000,
                distance_ns: Some(10_000_000),
                control_ns: 0,
            },
        })
    }
}

#[derive(Default)]
struct Messages {
    commands: Vec<u64>,
}

impl FlightSink for Messages {
    fn image(&mut self, _: u64, _: u64, _: CompressedImage) -> bool {
        true
    }
    fn estimate(&mut self, _: u64, _: CblEstimate) {}
    fn command(&mut self, _: u64, m: ControlCommand) {
        self.commands.push(m.frame_seq);
    }
    fn timing(&mut self, _: u64, _: StageTiming) {}
    fn event(&mut self, _: u64, _: FlightEvent) {}
    fn truth(&mut self, _: u64, _: TruthState) {}
    fn flown(&mut self, _: u64, _: FlownCommand) {}
    fn frames_dropped(&self) -> u64 {
        0
    }
    fn close(self: Box<Self>) -> recorder::Result<RecordingSummary> {
        unreachable!("not closed in this test")
    }
}

fn frame(seq: u64, arrival_ms: u64) -> SourceFrame {
    SourceFrame {
        seq,
        capture_ns: arrival_ms * 1_000_000 - 5_000_000,
        arrival_ns: arrival_ms * 1_000_000,
        data: vec![0xff, 0xd8],
        format: "jpeg".into(),
        truth: None,
        prepared: None,
    }
}

#[test]
fn decisions_go_out_before_the_loop_waits_and_the_newest_waiting_frame_wins() {
    let log: Log = Arc::default();
    let now = Arc::new(AtomicU64::new(0));
    // Frames 1 and 2 arrive while frame 0 is processed (100 → 150 ms); frame 3 much later.
    let mut camera = Camera {
        frames: [frame(0, 100), frame(1, 120), frame(2, 140), frame(3, 400)].into(),
        now: now.clone(),
        log: log.clone(),
    };
    let mut sink = Messages::default();
    let options = FlyOptions {
        time_mode: TimeMode::Measured,
        max_duration_ns: 10_000_000_000,
        ..FlyOptions::default()
    };
    let report = fly(
        &mut camera,
        &mut SlowPilot(now),
        &mut sink,
        &options,
        &AtomicBool::new(false),
        &mut |_| {},
    )
    .unwrap();
    assert_eq!(report.ending, Ending::SourceEnded);
    assert_eq!(report.frames, 4);
    // Frame 1 was superseded by frame 2 while the pilot was busy.
    assert_eq!(sink.commands, [0, 2, 3]);
    let log = log.lock().unwrap().clone();
    // Frame 0's command (done at 150 ms) is sent before the loop waits for frame 3 (400 ms),
    // and frames that had arrived meanwhile are taken without waiting.
    assert_eq!(
        log,
        [
            "waited for 0",
            "took 1",
            "took 2",
            "sent at 150",
            "sent at 200",
            "waited for 3",
            "sent at 450",
        ],
        "{log:?}"
    );
}
