//! The live loop: source → pilot → vehicle, every stage timestamped on the flight clock.
//!
//! The loop is event driven on the flight clock. Frames arrive from the source; the pilot works
//! on one frame at a time, and a frame that arrives while it is busy is recorded but not
//! processed: when the pilot is free again it takes the newest frame that has arrived, as a
//! ground station does. How long the pilot is busy depends on the time mode: *virtual* models
//! the compute time (the paper's 0.08 s by default), so the same seed gives the same file;
//! *measured* uses the real compute time of this machine (and records it).

use std::collections::BTreeMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use flightlog::clock::Clock;
use flightlog::messages::*;
pub use flightlog::metadata::VirtualCompute;
use pilot::{FrameData, MeasuredStages, Pilot, Step};
use recorder::FlightSink;

use crate::Result;
use crate::sources::{Source, SourceFrame, SourceStatus};

/// How the pilot's compute time is decided.
#[derive(Debug, Clone, PartialEq)]
pub enum TimeMode {
    /// Modelled: each stage takes a fixed time. Deterministic.
    Virtual(VirtualCompute),
    /// Measured: the stages take as long as they take on this machine.
    Measured,
}

impl TimeMode {
    /// `virtual` or `measured`, as in `cbl.flight`.
    pub fn name(&self) -> &'static str {
        match self {
            TimeMode::Virtual(_) => "virtual",
            TimeMode::Measured => "measured",
        }
    }
}

/// Which frames the pilot processes, and when it starts on each.
#[derive(Debug, Clone, PartialEq)]
pub enum Selection {
    /// As a live ground station: one frame at a time; a frame that arrives while the pilot is
    /// busy waits, and a newer one replaces it.
    Newest,
    /// Exactly these frames (by `frame_seq`), each started at the given flight time (never
    /// before it arrives): what a recorded flight processed, for a frame-for-frame replay.
    Given(BTreeMap<u64, u64>),
    /// Every frame, each started as it arrives (as if the pilot were never busy).
    Every,
}

/// What runs on a frame: the pilot, or a stand-in in tests.
pub trait FrameProcessor {
    /// Processes one frame, at flight time `capture_ns`; an error is the reason the frame could
    /// not be processed (recorded as a warning, the flight goes on).
    fn process(&mut self, frame: &SourceFrame) -> std::result::Result<Step, String>;
    /// Whether it reads the frame's image (a source that makes images on demand skips making
    /// them for a processor that does not).
    fn needs_image(&self) -> bool {
        true
    }
}

impl FrameProcessor for Pilot {
    fn process(&mut self, frame: &SourceFrame) -> std::result::Result<Step, String> {
        // Made ahead from these bytes by this pilot's preprocessing: the same step, bit for bit.
        if let Some(prepared) = &frame.prepared {
            return self
                .step_prepared(prepared, frame.capture_ns)
                .map_err(|e| e.to_string());
        }
        let name = format!("frame {}", frame.seq);
        self.step(FrameData::Encoded(&frame.data, &name), frame.capture_ns)
            .map_err(|e| e.to_string())
    }
}

/// Options of a flight.
#[derive(Debug, Clone)]
pub struct FlyOptions {
    /// Virtual or measured compute time.
    pub time_mode: TimeMode,
    /// Pace the loop to the wall clock (otherwise run as fast as possible).
    pub realtime: bool,
    /// Stop after this much flight time.
    pub max_duration_ns: u64,
    /// Record the measured stage durations (always on in measured mode; off by default in
    /// virtual mode so the file stays byte-identical).
    pub record_measured: bool,
    /// Which frames are processed.
    pub selection: Selection,
    /// Record the camera frames (off: the pilot still sees every frame it processes, but
    /// frames are not logged, and a simulator renders only the frames the pilot takes).
    pub record_images: bool,
    /// The clock real-time pacing waits on (the wall clock; tests pass a manual one).
    pub clock: Arc<dyn Clock>,
}

impl Default for FlyOptions {
    fn default() -> Self {
        Self {
            time_mode: TimeMode::Virtual(VirtualCompute::default()),
            realtime: false,
            max_duration_ns: 120_000_000_000,
            record_measured: false,
            selection: Selection::Newest,
            record_images: true,
            clock: flightlog::clock::wall(),
        }
    }
}

/// How a flight ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Ending {
    /// The controller landed the vehicle.
    Landed,
    /// Another navigator landed the vehicle (a shadow flight).
    LandedByNavigator,
    /// The vehicle touched a wall.
    Crashed(String),
    /// It reached the end of the corridor.
    EndOfCorridor,
    /// The time limit.
    Timeout,
    /// The source ran out of frames.
    SourceEnded,
    /// SIGINT or SIGTERM.
    Interrupted,
    /// The recorder could not write (disk full, file size limit): the flight stopped.
    RecordingFailed,
}

impl Ending {
    /// Short text for people.
    pub fn describe(&self) -> String {
        match self {
            Ending::Landed => "landed (Algorithm 1)".into(),
            Ending::LandedByNavigator => "landed by the navigator that flew".into(),
            Ending::Crashed(why) => format!("crashed: {why}"),
            Ending::EndOfCorridor => "reached the end of the corridor".into(),
            Ending::Timeout => "time limit".into(),
            Ending::SourceEnded => "source ended".into(),
            Ending::Interrupted => "interrupted".into(),
            Ending::RecordingFailed => "stopped: the flight log could not be written".into(),
        }
    }
}

/// What happened in a flight.
#[derive(Debug, Clone, PartialEq)]
pub struct FlightReport {
    /// Frames received (and recorded, unless dropped).
    pub frames: u64,
    /// Frames the pilot processed.
    pub processed: u64,
    /// Frames whose image the recorder dropped.
    pub dropped: u64,
    /// Frames that could not be decoded (recorded, not processed).
    pub bad_frames: u64,
    /// Damage the source read past (a corrupt chunk of a bag, a message that is not a frame),
    /// each also logged as a WARNING event.
    pub source_damage: Vec<String>,
    /// The source's own events (a live link lost and restored), `KIND: detail`.
    pub source_events: Vec<String>,
    /// How it ended.
    pub ending: Ending,
    /// Flight time from the first to the last event, s.
    pub duration_s: f64,
    /// Distance flown along the corridor, m (closed loop).
    pub distance_flown_m: Option<f64>,
    /// Decisions per action.
    pub actions: std::collections::BTreeMap<&'static str, u64>,
    /// Commands a shadow flight saw the vehicle fly (recorded on `/cbl/flown_command`).
    pub flown: u64,
}

/// Progress for a progress line.
#[derive(Debug, Clone)]
pub struct Progress {
    /// Frames so far.
    pub frames: u64,
    /// Processed so far.
    pub processed: u64,
    /// Distance flown, m.
    pub distance_flown_m: Option<f64>,
    /// The last command.
    pub action: Action,
    /// Flight time so far, s.
    pub flight_s: f64,
}

struct Busy {
    frame: SourceFrame,
    start_ns: u64,
    step: std::result::Result<Step, String>,
    /// Offsets from the start at which each stage finished.
    stages: Stages,
}

impl Busy {
    fn done_ns(&self) -> u64 {
        self.start_ns + self.stages.decided
    }
}

#[derive(Clone, Copy)]
struct Stages {
    decode: u64,
    preprocess: u64,
    angle: u64,
    distance: Option<u64>,
    decided: u64,
}

fn stages(mode: &TimeMode, measured: &MeasuredStages) -> Stages {
    let (d, p, a, dist, c) = match mode {
        TimeMode::Virtual(v) => (
            v.decode_ns,
            v.preprocess_ns,
            v.angle_ns,
            measured.distance_ns.map(|_| v.distance_ns),
            v.control_ns,
        ),
        TimeMode::Measured => (
            measured.decode_ns,
            measured.preprocess_ns,
            measured.angle_ns,
            measured.distance_ns,
            measured.control_ns,
        ),
    };
    let decode = d;
    let preprocess = decode + p;
    let angle = preprocess + a;
    let distance = dist.map(|x| angle + x);
    Stages {
        decode,
        preprocess,
        angle,
        distance,
        decided: distance.unwrap_or(angle) + c,
    }
}

fn event(t_ns: u64, kind: EventKind, frame_seq: Option<u64>, detail: String) -> FlightEvent {
    FlightEvent {
        header: Header::new(t_ns, ""),
        kind,
        has_frame_seq: frame_seq.is_some(),
        frame_seq: frame_seq.unwrap_or(0),
        detail,
    }
}

fn ns(t: u64) -> i64 {
    i64::try_from(t).unwrap_or(i64::MAX)
}

/// Flies until the vehicle lands, crashes or reaches the end, the source ends, the time limit
/// passes, or `stop` is set (SIGINT/SIGTERM). Everything goes to `sink`.
///
/// The same function runs live flights, replays and re-flies: only the source, the sink, the
/// processor and [`FlyOptions::selection`] differ.
pub fn fly(
    source: &mut dyn Source,
    processor: &mut dyn FrameProcessor,
    sink: &mut dyn FlightSink,
    options: &FlyOptions,
    stop: &AtomicBool,
    progress: &mut dyn FnMut(&Progress),
) -> Result<FlightReport> {
    let mut report = FlightReport {
        frames: 0,
        processed: 0,
        dropped: 0,
        bad_frames: 0,
        source_damage: Vec::new(),
        source_events: Vec::new(),
        ending: Ending::SourceEnded,
        duration_s: 0.0,
        distance_flown_m: None,
        actions: Default::default(),
        flown: 0,
    };
    let on_demand = !options.record_images && source.images_on_demand();
    // A live source is asked for its next frame only when the loop needs it: waiting while
    // the pilot is idle, without waiting while a decision is due.
    let live = source.live();
    let mut source_ended = false;
    let mut next = source.next_frame()?;
    let Some(first) = &next else {
        report.source_damage = source.take_damage();
        return Ok(report);
    };
    let start_ns = first.capture_ns;
    let deadline_ns = start_ns.saturating_add(options.max_duration_ns);
    let clock = options.clock.clone();
    let wall_start = clock.now();
    sink.event(
        start_ns,
        event(start_ns, EventKind::Takeoff, None, source.describe().source),
    );
    drain_source(source, sink, start_ns, &mut report);
    // Frames being processed, soonest finished first (at most one with `Selection::Newest`).
    let mut in_flight: Vec<Busy> = Vec::new();
    let mut pending: Option<SourceFrame> = None;
    let mut last_action = Action::Hover;
    let mut now_ns = start_ns;
    let pace = |t_ns: u64| {
        if options.realtime {
            let due = Duration::from_nanos(t_ns.saturating_sub(start_ns));
            let elapsed = clock.now().saturating_sub(wall_start);
            if let Some(wait) = due.checked_sub(elapsed) {
                clock.sleep(wait);
            }
        }
    };

    // In virtual time the loop knows, before the pilot starts, the two times it can be done
    // at (with or without the distance network): a source making images on demand may make
    // the next frame meanwhile ([`Source::busy_until`]). The likelier time first: as the
    // frame before.
    let busy_times = match (&options.time_mode, &options.selection) {
        (TimeMode::Virtual(v), Selection::Newest) if on_demand => Some(*v),
        _ => None,
    };
    let last_ran_distance = std::cell::Cell::new(true);
    let start_processing = |mut frame: SourceFrame,
                            at_ns: u64,
                            source: &mut dyn Source,
                            processor: &mut dyn FrameProcessor|
     -> Busy {
        let step = match on_demand && processor.needs_image() {
            true => match source.materialize(&mut frame) {
                Ok(()) => {
                    if let Some(v) = &busy_times {
                        let angle_only = MeasuredStages::default();
                        let with_distance = MeasuredStages {
                            distance_ns: Some(0),
                            ..MeasuredStages::default()
                        };
                        let mut done = [with_distance, angle_only]
                            .map(|m| at_ns + stages(&TimeMode::Virtual(*v), &m).decided);
                        if !last_ran_distance.get() {
                            done.reverse();
                        }
                        source.busy_until(frame.seq, at_ns, &done);
                    }
                    processor.process(&frame)
                }
                Err(e) => Err(e.to_string()),
            },
            false => processor.process(&frame),
        };
        if let Ok(step) = &step {
            last_ran_distance.set(step.measured.distance_ns.is_some());
        }
        let measured = step.as_ref().map(|s| s.measured).unwrap_or_default();
        Busy {
            stages: stages(&options.time_mode, &measured),
            frame,
            start_ns: at_ns,
            step,
        }
    };
    let insert = |in_flight: &mut Vec<Busy>, busy: Busy| {
        let key = |b: &Busy| (b.done_ns(), b.frame.seq);
        let index = in_flight.partition_point(|b| key(b) <= key(&busy));
        in_flight.insert(index, busy);
    };

    loop {
        if sink.failed() {
            // Nothing more can be recorded: flying on would only lose it.
            report.ending = Ending::RecordingFailed;
            break;
        }
        if stop.load(Ordering::Relaxed) {
            sink.event(
                now_ns,
                event(
                    now_ns,
                    EventKind::Interrupted,
                    None,
                    "SIGINT or SIGTERM".into(),
                ),
            );
            report.ending = Ending::Interrupted;
            break;
        }
        if live && next.is_none() && !source_ended {
            next = if in_flight.is_empty() {
                source.next_frame()?
            } else {
                source.arrived_frame()?
            };
            source_ended = next.is_none() && in_flight.is_empty();
            drain_source(source, sink, now_ns, &mut report);
        }
        let done_at = in_flight.first().map(Busy::done_ns);
        let arrival = next.as_ref().map(|f| f.arrival_ns);
        let pilot_first = match (done_at, arrival) {
            (Some(d), Some(a)) => d <= a,
            (Some(_), None) => true,
            _ => false,
        };
        // The next event is the pilot finishing or the next frame arriving, whichever is first.
        let next_event_ns = if pilot_first { done_at } else { arrival };
        if next_event_ns.is_some_and(|t| t > deadline_ns) {
            now_ns = deadline_ns;
            sink.event(
                now_ns,
                event(now_ns, EventKind::Timeout, None, String::new()),
            );
            report.ending = Ending::Timeout;
            break;
        }
        if pilot_first {
            let b = in_flight.remove(0);
            let t = b.done_ns();
            pace(t);
            now_ns = t;
            let landed = finish_processing(&b, source, sink, options, &mut report);
            if let Ok(step) = &b.step {
                last_action = step.decision.action;
            }
            if landed && !source.shadow() {
                sink.event(
                    t,
                    event(
                        t,
                        EventKind::Land,
                        Some(b.frame.seq),
                        "commanded by Algorithm 1".into(),
                    ),
                );
                report.ending = Ending::Landed;
                break;
            }
            if let Some(p) = pending.take() {
                let at = if live { t.max(source.now_ns()) } else { t };
                let busy = start_processing(p, at, source, processor);
                insert(&mut in_flight, busy);
            }
            continue;
        }
        let Some(frame) = next.take() else {
            if source.ran_to_time_limit() && deadline_ns != u64::MAX {
                now_ns = deadline_ns;
                sink.event(
                    now_ns,
                    event(now_ns, EventKind::Timeout, None, String::new()),
                );
                report.ending = Ending::Timeout;
                break;
            }
            // A live source ends on its own clock, after what it saw since its last frame (a
            // link lost, a land sent): stamped now, not at the last frame.
            if live {
                now_ns = now_ns.max(source.now_ns());
            }
            // A live vehicle can say it crashed or arrived after its last frame.
            if let Some(ending) = vehicle_ending(source.status(), now_ns, None, sink) {
                report.ending = ending;
                break;
            }
            sink.event(
                now_ns,
                event(now_ns, EventKind::SourceEnded, None, String::new()),
            );
            report.ending = Ending::SourceEnded;
            break;
        };
        pace(frame.arrival_ns);
        now_ns = now_ns.max(frame.arrival_ns);
        report.frames += 1;
        if options.record_images {
            let image = CompressedImage {
                header: Header::new(frame.capture_ns, "camera"),
                format: frame.format.clone(),
                data: frame.data.clone(),
            };
            if !sink.image(frame.arrival_ns, frame.seq, image) {
                report.dropped += 1;
            }
        }
        if let Some(truth) = &frame.truth {
            sink.truth(frame.arrival_ns, truth.clone());
        }
        let t = frame.capture_ns.max(now_ns);
        if let Some(ending) = vehicle_ending(source.status(), t, Some(frame.seq), sink) {
            report.ending = ending;
            break;
        }
        match &options.selection {
            Selection::Newest if in_flight.is_empty() => {
                // A live frame starts when the loop takes it (now), never before it arrived.
                let at = if live {
                    frame.arrival_ns.max(source.now_ns())
                } else {
                    frame.arrival_ns
                };
                let busy = start_processing(frame, at, source, processor);
                insert(&mut in_flight, busy);
            }
            // Busy: this frame waits; an older waiting frame is superseded (recorded, never
            // processed).
            Selection::Newest => pending = Some(frame),
            Selection::Every => {
                let at = frame.arrival_ns;
                let busy = start_processing(frame, at, source, processor);
                insert(&mut in_flight, busy);
            }
            Selection::Given(starts) => {
                if let Some(&start) = starts.get(&frame.seq) {
                    let at = start.max(frame.arrival_ns);
                    let busy = start_processing(frame, at, source, processor);
                    insert(&mut in_flight, busy);
                }
            }
        }
        if live {
            // Asked for again at the top of the loop, when it is needed.
            next = None;
        } else {
            next = source.next_frame()?;
            drain_source(source, sink, now_ns, &mut report);
        }
        progress(&Progress {
            frames: report.frames,
            processed: report.processed,
            distance_flown_m: source.distance_flown_m(),
            action: last_action,
            flight_s: (now_ns - start_ns) as f64 * 1e-9,
        });
    }
    report.duration_s = now_ns.saturating_sub(start_ns) as f64 * 1e-9;
    report.distance_flown_m = source.distance_flown_m();
    report.dropped = sink.frames_dropped();
    Ok(report)
}

/// Logs what the source met since it was last asked: damage as WARNING events at `t_ns` (and
/// in the report), its own events (a live link lost or restored) as they are.
fn drain_source(
    source: &mut dyn Source,
    sink: &mut dyn FlightSink,
    t_ns: u64,
    report: &mut FlightReport,
) {
    for damage in source.take_damage() {
        sink.event(
            t_ns,
            event(t_ns, EventKind::Warning, None, format!("source: {damage}")),
        );
        report.source_damage.push(damage);
    }
    for m in source.take_flown() {
        report.flown += 1;
        sink.flown(m.header.stamp.as_ns(), m);
    }
    for c in source.take_commands() {
        *report.actions.entry(c.action.name()).or_default() += 1;
        sink.command(c.header.stamp.as_ns(), c);
    }
    for e in source.take_events() {
        let t = e.header.stamp.as_ns();
        report
            .source_events
            .push(format!("{}: {}", e.kind.name(), e.detail));
        sink.event(t, e);
    }
}

/// The ending a closed-loop vehicle's status means (a crash, the end of the corridor), its
/// events logged at `t`; `None` while it flies.
fn vehicle_ending(
    status: SourceStatus,
    t: u64,
    frame_seq: Option<u64>,
    sink: &mut dyn FlightSink,
) -> Option<Ending> {
    match status {
        SourceStatus::Flying => None,
        SourceStatus::Crashed(why) => {
            sink.event(t, event(t, EventKind::Crash, frame_seq, why.clone()));
            Some(Ending::Crashed(why))
        }
        SourceStatus::EndOfCorridor => {
            sink.event(
                t,
                event(t, EventKind::EndOfCorridor, frame_seq, String::new()),
            );
            sink.event(
                t,
                event(t, EventKind::Land, frame_seq, "end of the corridor".into()),
            );
            Some(Ending::EndOfCorridor)
        }
        SourceStatus::Landed(why) => {
            sink.event(t, event(t, EventKind::Land, frame_seq, why));
            Some(Ending::LandedByNavigator)
        }
    }
}

/// Records the results of a processed frame and sends its command. Returns true on LAND.
fn finish_processing(
    b: &Busy,
    source: &mut dyn Source,
    sink: &mut dyn FlightSink,
    options: &FlyOptions,
    report: &mut FlightReport,
) -> bool {
    let seq = b.frame.seq;
    let step = match &b.step {
        Ok(step) => step,
        Err(why) => {
            report.bad_frames += 1;
            let t = b.start_ns + b.stages.decided;
            sink.event(
                t,
                event(
                    t,
                    EventKind::Warning,
                    Some(seq),
                    format!("frame not processed: {why}"),
                ),
            );
            return false;
        }
    };
    report.processed += 1;
    let s = b.stages;
    let at = |offset: u64| b.start_ns + offset;
    let estimate_t = at(s.distance.unwrap_or(s.angle));
    sink.estimate(
        estimate_t,
        CblEstimate {
            header: Header::new(b.frame.capture_ns, "camera"),
            frame_seq: seq,
            angle_rad: step.angle_rad,
            distance_evaluated: step.distance.is_some(),
            distance: step.distance.unwrap_or(f64::NAN),
        },
    );
    let d = step.decision;
    let decided = at(s.decided);
    sink.command(
        decided,
        ControlCommand {
            header: Header::new(decided, "base_link"),
            frame_seq: seq,
            action: d.action,
            pitch: d.pitch as f32,
            roll: d.roll as f32,
            yaw: d.yaw as f32,
            out_of_bounds_s: d.out_of_bounds_s,
        },
    );
    *report.actions.entry(d.action.name()).or_default() += 1;
    let record_measured = options.record_measured || options.time_mode == TimeMode::Measured;
    let m = step.measured;
    let measured = |v: u64| if record_measured { ns(v) } else { -1 };
    sink.timing(
        decided,
        StageTiming {
            header: Header::new(decided, ""),
            frame_seq: seq,
            capture_ns: ns(b.frame.capture_ns),
            receive_ns: ns(b.frame.arrival_ns),
            decode_done_ns: ns(at(s.decode)),
            preprocess_done_ns: ns(at(s.preprocess)),
            angle_done_ns: ns(at(s.angle)),
            distance_done_ns: s.distance.map(|o| ns(at(o))).unwrap_or(-1),
            decided_ns: ns(decided),
            sent_ns: ns(decided),
            measured_decode_ns: measured(m.decode_ns),
            measured_preprocess_ns: measured(m.preprocess_ns),
            measured_angle_ns: measured(m.angle_ns),
            measured_distance_ns: m.distance_ns.map(measured).unwrap_or(-1),
            measured_control_ns: measured(m.control_ns),
        },
    );
    source.send(decided, &d);
    d.action == Action::Land
}
