//! Replay, controller-only replay and re-fly: each is the live flight loop with another source,
//! processor or selection.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

use flightlog::messages::*;
use flightlog::metadata::{FlightMetadata, ModelInfo, RecorderInfo, ReplayInfo};
use flightloop::sim_record::SimSetup;
use flightloop::{
    FlightReport, FlyOptions, FrameProcessor, Progress, Selection, SimSource, SourceFrame, TimeMode,
};
use pilot::{Controller, ControllerConfig, Engine, Pilot, Step};
use recorder::{DirectRecorder, FlightTap, RecorderOptions, TappedSink};

use crate::ahead::{self, Wanted};
use crate::recorded::RecordedFlight;
use crate::settings::{Overrides, Resolved, resolve};
use crate::{Error, Result};

/// Which frames a replay processes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum FrameSelection {
    /// Exactly the frames the original processed, started when it started them: the two runs
    /// compare frame for frame.
    #[default]
    Recorded,
    /// Re-derived from the new pilot's (virtual) compute time, as a live flight with it would
    /// have: busy pilot, newest frame.
    Schedule,
    /// Every frame, each as it arrives.
    EveryFrame,
}

impl FrameSelection {
    /// The name in `cbl.replay`.
    pub fn name(self) -> &'static str {
        match self {
            FrameSelection::Recorded => "recorded",
            FrameSelection::Schedule => "schedule",
            FrameSelection::EveryFrame => "every-frame",
        }
    }
}

/// What watches a run's output as it is written (a live view): given the output's path and
/// metadata before the first message, it returns the taps that will see every message. The
/// output is the same with or without them.
#[derive(Clone, Default)]
pub struct Watch(Option<WatchFn>);

type WatchFn =
    std::sync::Arc<dyn Fn(&Path, &FlightMetadata) -> Vec<Box<dyn FlightTap>> + Send + Sync>;

impl Watch {
    /// Watched by the taps `f` makes.
    pub fn new(
        f: impl Fn(&Path, &FlightMetadata) -> Vec<Box<dyn FlightTap>> + Send + Sync + 'static,
    ) -> Self {
        Self(Some(std::sync::Arc::new(f)))
    }

    fn taps(&self, output: &Path, metadata: &FlightMetadata) -> Vec<Box<dyn FlightTap>> {
        self.0
            .as_ref()
            .map(|f| f(output, metadata))
            .unwrap_or_default()
    }
}

impl std::fmt::Debug for Watch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(if self.0.is_some() {
            "Watch(on)"
        } else {
            "Watch(off)"
        })
    }
}

/// How to replay.
#[derive(Debug, Clone, Default)]
pub struct ReplayOptions {
    /// Models, configuration and settings that differ from the flight.
    pub overrides: Overrides,
    /// Which frames are processed.
    pub selection: FrameSelection,
    /// Re-run only Algorithm 1 on the recorded θ and d (no models, no images needed).
    pub reuse_estimates: bool,
    /// Write the camera images into the output (otherwise it refers to the source file).
    pub include_frames: bool,
    /// The toolkit writing the output (`cbl.recorder`).
    pub recorder: RecorderInfo,
    /// Read, decode and preprocess the frames to process on a second thread while the models
    /// run on this one (the output is the same either way; worth it when a core is free).
    pub pipeline: bool,
    /// What watches the output as it is written (a live view).
    pub watch: Watch,
}

/// Whether [`ReplayOptions::pipeline`] pays with `concurrent` replays running at once in this
/// process: only when that leaves a core free (the cores this process may use, as the
/// scheduler's affinity and cgroup quota say).
pub fn pipeline_pays(concurrent: usize) -> bool {
    std::thread::available_parallelism().map_or(1, usize::from) > concurrent.max(1)
}

/// What a replay or re-fly did.
#[derive(Debug, Clone)]
pub struct ReplayOutcome {
    /// The output file.
    pub output: PathBuf,
    /// Its size, bytes.
    pub file_bytes: u64,
    /// Messages written.
    pub messages: u64,
    /// The loop's report (frames, processed, ending, actions).
    pub report: FlightReport,
    /// The settings used and how they were chosen.
    pub resolved: Resolved,
    /// The models that ran.
    pub models: Vec<ModelInfo>,
    /// Frames the original processed that this run could not (no image in the source file).
    pub frames_missing: u64,
    /// Decisions that needed a distance the original never computed (controller-only).
    pub distance_missing: u64,
    /// Damage in the source flight (it was replayed as far as it goes).
    pub source_problems: Vec<String>,
    /// How the run's estimates and decisions compare with the flight's, when it ran the
    /// flight's own pilot (models, configuration and compute time): a reproduction.
    pub reproduction: Option<crate::Reproduction>,
}

impl ReplayOutcome {
    /// Whether the source was damaged or frames could not be replayed (exit code 3).
    pub fn data_lost(&self) -> bool {
        !self.source_problems.is_empty() || self.frames_missing > 0
    }
}

/// Refuses an output that would overwrite the input.
fn check_output(input: &Path, output: &Path) -> Result<()> {
    let canonical_input = std::fs::canonicalize(input).ok();
    let canonical_output = output
        .parent()
        .map(|p| {
            if p.as_os_str().is_empty() {
                Path::new(".")
            } else {
                p
            }
        })
        .and_then(|p| std::fs::canonicalize(p).ok())
        .zip(output.file_name())
        .map(|(dir, name)| dir.join(name));
    if canonical_input.is_some() && canonical_input == canonical_output {
        return Err(Error::Settings(format!(
            "{}: the output is the input flight; choose another -o",
            output.display()
        )));
    }
    Ok(())
}

/// Algorithm 1 on the recorded θ and d of each frame (controller-only replay).
struct ReuseEstimates {
    estimates: BTreeMap<u64, CblEstimate>,
    controller: Controller,
    distance_missing: u64,
}

impl FrameProcessor for ReuseEstimates {
    fn process(&mut self, frame: &SourceFrame) -> std::result::Result<Step, String> {
        let Some(e) = self.estimates.get(&frame.seq) else {
            return Err("no recorded estimate for this frame".into());
        };
        let angle_rad = e.angle_rad;
        let wants = self.controller.wants_distance(frame.capture_ns, angle_rad);
        let recorded = e.distance_evaluated.then_some(e.distance);
        if wants && recorded.is_none() {
            self.distance_missing += 1;
        }
        Ok(Step::on_estimates(
            &mut self.controller,
            frame.capture_ns,
            angle_rad,
            recorded,
        ))
    }
}

fn load_pilot(resolved: &Resolved) -> Result<Pilot> {
    let angle = resolved
        .angle_model
        .as_deref()
        .ok_or_else(|| Error::Settings("no angle model".into()))?;
    Ok(Pilot::load(
        Engine::open(resolved.engine)?,
        angle,
        resolved.distance_model.as_deref(),
        resolved.controller.clone(),
    )?)
}

fn file_name(path: &Path) -> String {
    path.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default()
}

fn writer_options() -> RecorderOptions {
    RecorderOptions {
        wall_clock_flush: false,
        ..RecorderOptions::default()
    }
}

/// Finishes `sink` after the loop, or removes its `.part` file when the loop failed.
fn finish(
    sink: DirectRecorder,
    output: &Path,
    report: std::result::Result<FlightReport, flightloop::Error>,
) -> Result<(FlightReport, recorder::RecordingSummary)> {
    match report {
        Ok(report) => Ok((report, sink.finish()?)),
        Err(e) => {
            drop(sink);
            let _ = std::fs::remove_file(flightlog::PartFile::part_path_for(output));
            Err(e.into())
        }
    }
}

/// Replays the flight at `input` into `output`: the recorded frames, on their recorded
/// timeline, through a pilot with the new models and configuration (or, with
/// `reuse_estimates`, Algorithm 1 alone on the recorded estimates).
pub fn replay(
    input: &Path,
    output: &Path,
    options: &ReplayOptions,
    progress: &mut dyn FnMut(&Progress),
) -> Result<ReplayOutcome> {
    check_output(input, output)?;
    let flight = RecordedFlight::open(input)?;
    replay_flight(&flight, output, options, progress)
}

/// [`replay`] of a flight already read.
pub fn replay_flight(
    flight: &RecordedFlight,
    output: &Path,
    options: &ReplayOptions,
    progress: &mut dyn FnMut(&Progress),
) -> Result<ReplayOutcome> {
    check_output(&flight.path, output)?;
    let needs_models = !options.reuse_estimates;
    let mut resolved = resolve(
        &flight.path,
        &flight.metadata,
        &options.overrides,
        needs_models,
    )?;
    if needs_models && !flight.has_images() {
        return Err(Error::Input(format!(
            "{}: the flight has no camera frames ({TOPIC_IMAGE}) to run models on; use --reuse-estimates to re-run the controller alone",
            flight.path.display()
        )));
    }
    if options.reuse_estimates {
        let recorded = crate::settings::flight_controller(&flight.metadata, &mut Vec::new())?;
        if recorded.estimates != resolved.controller.estimates {
            return Err(Error::Settings(format!(
                "the configuration changes how estimates are made ([estimates] mirror_average = {}, the flight's {}), but a controller-only run keeps the recorded estimates: run the models again (`cbl replay` without --reuse-estimates, `cbl sweep` with --angle-model)",
                resolved.controller.estimates.mirror_average, recorded.estimates.mirror_average
            )));
        }
    }
    if options.reuse_estimates && flight.estimates.is_empty() {
        return Err(Error::Input(format!(
            "{}: the flight has no estimates ({TOPIC_ESTIMATE}) to re-run the controller on",
            flight.path.display()
        )));
    }
    let mut pilot = if needs_models {
        Some(load_pilot(&resolved)?)
    } else {
        None
    };
    let mut reuse = ReuseEstimates {
        estimates: flight
            .estimates
            .iter()
            .map(|e| (e.message.frame_seq, e.message.clone()))
            .collect(),
        controller: Controller::new(resolved.controller.clone()),
        distance_missing: 0,
    };
    let pilot_info = pilot.as_ref().map(Pilot::metadata);
    let models = pilot_info
        .as_ref()
        .map(|i| i.models.clone())
        .unwrap_or_default();
    let max_duration_ns = match flight.metadata.flight.duration_limit_ns {
        Some(limit) => limit,
        None => match original_timeout_ns(flight) {
            Some(limit) => {
                resolved.assumed.push(format!(
                    "time limit: {:.3} s, where the original timed out (not recorded in this flight)",
                    limit as f64 * 1e-9
                ));
                limit
            }
            None => u64::MAX,
        },
    };
    let starts = flight.processed_starts(&flight.metadata.flight.compute.unwrap_or_default());
    let selection = match (options.reuse_estimates, options.selection) {
        (true, _) | (false, FrameSelection::Recorded) => Selection::Given(starts.clone()),
        (false, FrameSelection::Schedule) => Selection::Newest,
        (false, FrameSelection::EveryFrame) => Selection::Every,
    };

    let mut metadata = flight.metadata.clone();
    metadata.flight.time_mode = "virtual".into();
    metadata.flight.compute = Some(resolved.compute);
    metadata.recorder = options.recorder.clone();
    if pilot_info.is_some() {
        metadata.pilot = pilot_info;
    } else if let Some(p) = &mut metadata.pilot {
        p.controller_toml = resolved.controller.to_toml();
    }
    let include_frames = options.include_frames && needs_models;
    metadata.replay = Some(ReplayInfo {
        mode: if options.reuse_estimates {
            "controller-only"
        } else {
            "replay"
        }
        .into(),
        selection: if options.reuse_estimates {
            FrameSelection::Recorded.name()
        } else {
            options.selection.name()
        }
        .into(),
        source_file: file_name(&flight.path),
        source_sha256: flight.sha256.clone(),
        source_flight_id: flight.metadata.flight.id.clone(),
        frames_included: include_frames,
        overrides: resolved.overrides.clone(),
        assumed: resolved.assumed.clone(),
        models: models.clone(),
        extra: Default::default(),
    });

    metadata.flight.duration_limit_ns = Some(max_duration_ns).filter(|l| *l != u64::MAX);
    let fly_options = FlyOptions {
        time_mode: TimeMode::Virtual(resolved.compute),
        realtime: false,
        max_duration_ns,
        record_measured: false,
        selection,
        record_images: true,
        ..FlyOptions::default()
    };
    let mut sink = DirectRecorder::create(output, &metadata, &writer_options())?;
    if !include_frames {
        sink = sink.without_images();
    }
    let mut sink = TappedSink::new(sink, options.watch.taps(output, &metadata));
    let mut source = flight.source(needs_models)?;
    let wanted = match options.selection {
        FrameSelection::Recorded => Wanted::Only(starts.keys().copied().collect()),
        FrameSelection::Schedule | FrameSelection::EveryFrame => Wanted::Every,
    };
    let report = std::thread::scope(|scope| {
        let mut ahead;
        let processor: &mut dyn FrameProcessor = match (&mut pilot, options.pipeline) {
            (Some(p), true) => {
                ahead = ahead::pipelined(scope, flight, p, wanted);
                &mut ahead
            }
            (Some(p), false) => p,
            (None, _) => &mut reuse,
        };
        flightloop::fly(
            &mut source,
            processor,
            &mut sink,
            &fly_options,
            &AtomicBool::new(false),
            progress,
        )
    });
    let (report, summary) = finish(sink.into_inner(), output, report)?;
    let mut source_problems = flight.problems.clone();
    source_problems.extend(source.problems.iter().cloned());
    // Frames the original processed, up to the last frame this run saw, that never arrived
    // (their image is not in the source file: dropped by its recorder, or damaged).
    let frames_missing = if needs_models {
        let last = source.last_seq();
        starts
            .keys()
            .filter(|seq| last.is_some_and(|l| **seq <= l) && !source.saw(**seq))
            .count() as u64
    } else {
        0
    };
    let reproduction =
        if resolved.reproduces_the_pilot() && options.selection == FrameSelection::Recorded {
            let replayed = RecordedFlight::open(&summary.file.path)?;
            Some(crate::reproduce::compare(
                flight,
                &replayed,
                pilot.as_ref().map(|p| p.engine().platform()),
                false,
            ))
        } else {
            None
        };
    Ok(ReplayOutcome {
        output: summary.file.path.clone(),
        file_bytes: summary.file.file_bytes,
        messages: summary.messages,
        report,
        resolved,
        models,
        frames_missing,
        distance_missing: reuse.distance_missing,
        source_problems,
        reproduction,
    })
}

/// The time limit of a flight that recorded none, from its TIMEOUT event.
fn original_timeout_ns(flight: &RecordedFlight) -> Option<u64> {
    let takeoff = flight
        .events
        .iter()
        .find(|e| e.message.kind == EventKind::Takeoff)?
        .log_time_ns;
    let timeout = flight
        .events
        .iter()
        .find(|e| e.message.kind == EventKind::Timeout)?
        .log_time_ns;
    Some(timeout.saturating_sub(takeoff))
}

/// How to re-fly.
#[derive(Debug, Clone, Default)]
pub struct ReflyOptions {
    /// Models, configuration and settings that differ from the flight.
    pub overrides: Overrides,
    /// The toolkit writing the output (`cbl.recorder`).
    pub recorder: RecorderInfo,
    /// Leave the camera frames out of the output (only the frames the pilot processes are
    /// rendered; the pilot sees the same bytes).
    pub no_images: bool,
    /// With `no_images`: make the frame the pilot takes next on a second thread while it works
    /// (`flightloop::SimSource::speculate`; the same output). Worth it where a core is free
    /// ([`pipeline_pays`]).
    pub pipeline: bool,
    /// What watches the output as it is written (a live view).
    pub watch: Watch,
}

/// The simulated set-up of a flight: its `cbl.sim` record, or for flights recorded before it
/// existed, what `cbl.flight` says (corridor and seed) with defaults for the rest.
pub fn sim_setup(
    metadata: &FlightMetadata,
    path: &Path,
    assumed: &mut Vec<String>,
) -> Result<SimSetup> {
    if let Some(sim) = &metadata.sim {
        return SimSetup::from_record(sim)
            .map_err(|e| Error::Input(format!("{}: {e}", path.display())));
    }
    let flight = &metadata.flight;
    if flight.source != "sim" {
        return Err(Error::Input(format!(
            "{}: not a simulated flight (source {:?}); only simulated flights can be re-flown",
            path.display(),
            flight.source
        )));
    }
    // "family F corridor I (seed …)" in flights recorded before cbl.sim.
    let words: Vec<&str> = flight.corridor.split_whitespace().collect();
    let number_after = |word: &str| {
        words
            .iter()
            .position(|w| *w == word)
            .and_then(|i| words.get(i + 1))
            .and_then(|w| w.parse::<u64>().ok())
    };
    let (Some(family), Some(index)) = (number_after("family"), number_after("corridor")) else {
        return Err(Error::Input(format!(
            "{}: no cbl.sim record and the corridor {:?} names no family and index",
            path.display(),
            flight.corridor
        )));
    };
    let index = u32::try_from(index).map_err(|_| {
        Error::Input(format!(
            "{}: corridor index {index} is too large",
            path.display()
        ))
    })?;
    let mut setup = SimSetup::new(family, index, 90);
    setup.jpeg_encoder = sim::JpegEncoder::Image;
    setup.config.seed = flight.seed.parse().unwrap_or(0);
    // The only vehicle model before cbl.sim existed.
    setup.config.vehicle.model = sim::VehicleModel::Velocity;
    if flight.start_time_ns != 0 {
        setup.config.start_ns = flight.start_time_ns;
    }
    assumed.push("simulation: no cbl.sim record; corridor and seed from cbl.flight, wind 0.1 m/s, start pose x=1 y=0 yaw=0, JPEG quality 90 (the image crate's encoder), the velocity vehicle model (the only one then) and the default link and camera assumed".into());
    Ok(setup)
}

/// Re-flies a simulated flight closed loop: the same corridor, start pose and disturbance
/// sequence, with the pilot resolved from the overrides (the original's when none).
pub fn refly(
    input: &Path,
    output: &Path,
    options: &ReflyOptions,
    progress: &mut dyn FnMut(&Progress),
) -> Result<ReplayOutcome> {
    check_output(input, output)?;
    let flight = RecordedFlight::open(input)?;
    let mut assumed = Vec::new();
    let setup = sim_setup(&flight.metadata, input, &mut assumed)?;
    let mut resolved = resolve(input, &flight.metadata, &options.overrides, true)?;
    resolved.assumed.extend(assumed);
    let mut pilot = load_pilot(&resolved)?;
    let models = pilot.metadata().models;
    let duration_limit_ns = match flight.metadata.flight.duration_limit_ns {
        Some(limit) => limit,
        None => {
            let last = flight
                .events
                .iter()
                .map(|e| e.log_time_ns)
                .max()
                .unwrap_or(0);
            let start = flight.events.first().map(|e| e.log_time_ns).unwrap_or(0);
            resolved
                .assumed
                .push("time limit: not recorded; the original's length plus 60 s".into());
            last.saturating_sub(start).saturating_add(60_000_000_000)
        }
    };

    let mut metadata = flight.metadata.clone();
    metadata.flight.time_mode = "virtual".into();
    metadata.flight.compute = Some(resolved.compute);
    metadata.flight.duration_limit_ns = Some(duration_limit_ns);
    metadata.pilot = Some(pilot.metadata());
    metadata.recorder = options.recorder.clone();
    metadata.sim = Some(setup.to_record());
    metadata.replay = Some(ReplayInfo {
        mode: "refly".into(),
        selection: String::new(),
        source_file: file_name(input),
        source_sha256: flight.sha256.clone(),
        source_flight_id: flight.metadata.flight.id.clone(),
        frames_included: true,
        overrides: resolved.overrides.clone(),
        assumed: resolved.assumed.clone(),
        models: models.clone(),
        extra: Default::default(),
    });
    let fly_options = FlyOptions {
        time_mode: TimeMode::Virtual(resolved.compute),
        realtime: false,
        max_duration_ns: duration_limit_ns,
        record_measured: false,
        selection: Selection::Newest,
        record_images: !options.no_images,
        ..FlyOptions::default()
    };
    let mut source = SimSource::from_setup(&setup);
    if options.pipeline && options.no_images {
        source.speculate(Some(pilot.preparer()));
    }
    let sink = DirectRecorder::create(output, &metadata, &writer_options())?;
    let mut sink = TappedSink::new(sink, options.watch.taps(output, &metadata));
    let report = flightloop::fly(
        &mut source,
        &mut pilot,
        &mut sink,
        &fly_options,
        &AtomicBool::new(false),
        progress,
    );
    let (report, summary) = finish(sink.into_inner(), output, report)?;
    let reproduction = if resolved.reproduces_the_pilot() {
        let reflown = RecordedFlight::open(&summary.file.path)?;
        Some(crate::reproduce::compare(
            &flight,
            &reflown,
            Some(pilot.engine().platform()),
            true,
        ))
    } else {
        None
    };
    Ok(ReplayOutcome {
        output: summary.file.path.clone(),
        file_bytes: summary.file.file_bytes,
        messages: summary.messages,
        report,
        resolved,
        models,
        frames_missing: 0,
        distance_missing: 0,
        source_problems: flight.problems.clone(),
        reproduction,
    })
}

/// Algorithm 1 alone over recorded estimates `(capture_ns, θ, d if evaluated)`, in order, until
/// the first LAND: the controller-only fast path of sweeps. Returns the decisions and how many
/// needed a distance that was not recorded.
pub fn decide_all(
    config: &ControllerConfig,
    estimates: &[(u64, f64, Option<f64>)],
) -> (Vec<pilot::Decision>, u64) {
    let mut controller = Controller::new(config.clone());
    let mut missing = 0;
    let mut out = Vec::with_capacity(estimates.len());
    for &(t_ns, angle_rad, recorded) in estimates {
        let wants = controller.wants_distance(t_ns, angle_rad);
        if wants && recorded.is_none() {
            missing += 1;
        }
        let decision = controller.decide(t_ns, angle_rad, recorded.filter(|_| wants));
        out.push(decision);
        if decision.action == Action::Land {
            break;
        }
    }
    (out, missing)
}
