//! `cbl fly`: a live flight recorded to MCAP. By default the simulator, closed loop, with the
//! v1 sample models; or a ROS 2 bag or a folder of images, open loop.

use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;

use anyhow::{Context, Result, bail};
use flightlog::metadata::FlightMetadata;
use flightloop::sim_record::SimSetup;
use flightloop::{
    BagSource, FlyOptions, FolderSource, SimSource, Source, TimeMode, VirtualCompute,
};
use pilot::Pilot;
use recorder::{DirectRecorder, FlightSink, Recorder, RecorderOptions};
use serde_json::json;

use crate::shared::Outcome;
use crate::shared::inputs::{safe_file_name, sample_model};
use crate::shared::live::{self, LiveArgs};
use crate::shared::output::{bytes, print_json, spinner};
use crate::shared::piloting::{EngineArgs, controller_config, toolkit};
use crate::shared::ros2::{VehicleArgs, WireArgs};
use crate::shared::simulated::{SimArgs, VehicleModelArg};
use crate::shared::terminal::{errln, escape, outln};

/// Fly and record: the simulator closed loop (default), a live drone over ROS 2, or a bag /
/// image folder open loop.
///
/// Live drones (--source ros2[:TOPIC] --vehicle …): a Tello through tello_ros, PX4 or ArduPilot
/// through MAVROS, a Crazyflie through Crazyswarm2, an AR.Drone through ardrone_autonomy, or any
/// driver that takes Twists on /cmd_vel.
#[derive(clap::Args)]
pub struct Args {
    /// Where frames come from: `sim` (closed loop), `ros2:TOPIC` (a live camera on a ROS 2
    /// topic, closed loop: commands go to the --vehicle's driver; `ros2` alone takes the
    /// driver's own camera topic), `bag:PATH.mcap` (a ROS 2 bag, with --topic) or `images:DIR`
    /// (a folder of JPEG/PNG files).
    #[arg(long, default_value = "sim")]
    source: String,
    /// Image topic of a bag source (sensor_msgs/msg/CompressedImage or sensor_msgs/msg/Image).
    #[arg(long, default_value = "/camera/image/compressed")]
    topic: String,
    /// Frame rate of an image folder without timestamps.
    #[arg(long, default_value_t = 30.0)]
    fps: f64,
    #[command(flatten)]
    simulated: SimArgs,
    #[command(flatten)]
    engine: EngineArgs,
    /// Stop after this many seconds of flight time.
    #[arg(long, default_value_t = 120.0)]
    duration: f64,
    /// Angle model (default: samples/models/angle_v1.onnx).
    #[arg(long, value_name = "ONNX")]
    angle_model: Option<PathBuf>,
    /// Distance model (default: samples/models/distance_v1.onnx).
    #[arg(long, value_name = "ONNX")]
    distance_model: Option<PathBuf>,
    /// Controller configuration (TOML).
    #[arg(long, value_name = "TOML")]
    config: Option<PathBuf>,
    /// Where the pilot's θ and d come from: `models` (the networks on each frame) or `truth`
    /// (sim only: the simulator's exact labels, no networks and, with --no-images, no
    /// rendering — the controller alone, to tell what it does from what the estimates' noise
    /// does; the flight records `inference.engine` = ground-truth and no models).
    #[arg(long, value_enum, default_value_t = EstimatesArg::Models)]
    estimates: EstimatesArg,
    /// `virtual`: modelled compute time, deterministic; `measured`: this machine's.
    #[arg(long, value_enum, default_value_t = Mode::Virtual)]
    time_mode: Mode,
    /// Modelled compute time of both networks together in virtual mode, s (the paper: 0.08).
    #[arg(long, default_value_t = 0.08)]
    compute: f64,
    /// Pace the loop to the wall clock.
    #[arg(long)]
    realtime: bool,
    /// In virtual mode, also record measured durations (the file is then not reproducible).
    #[arg(long)]
    record_measured: bool,
    /// Do not record camera frames (telemetry, truth and events only: a small file, and the
    /// simulator renders only the frames the pilot processes, which see the same JPEG bytes as
    /// a recorded flight's). `cbl refly` brings the images back.
    #[arg(long)]
    no_images: bool,
    /// Vehicle response model (sim): `tilt` (the AR.Drone: setpoints tilt the vehicle, drag
    /// sets the speed, all-zero hovers) or `velocity` (setpoints are speeds; the first
    /// simulator's model).
    #[arg(long, value_enum, default_value_t = VehicleModelArg::Tilt)]
    vehicle_model: VehicleModelArg,
    /// JPEG quality of recorded simulator frames.
    #[arg(long, default_value_t = 90, value_parser = clap::value_parser!(u8).range(1..=100))]
    jpeg_quality: u8,
    /// Output file (default: flight-<id>.mcap; written as .part until finished).
    #[arg(short, long)]
    output: Option<PathBuf>,
    /// Also write the Rerun timeline beside the flight (NAME.rrd).
    #[arg(long)]
    rerun: bool,
    /// Print the summary as JSON.
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    live_view: LiveArgs,
    #[command(flatten)]
    ros2: Box<Ros2Args>,
}

/// A live camera on a ROS 2 topic (`--source ros2:TOPIC`).
#[derive(clap::Args)]
#[command(next_help_heading = "ROS 2 source (--source ros2[:TOPIC]; always measured time)")]
struct Ros2Args {
    #[command(flatten)]
    wire: WireArgs,
    #[command(flatten)]
    vehicle: VehicleArgs,
    /// Take off once the camera is up (the driver's way: ardrone and generic a topic, tello
    /// and crazyflie a service; mavros: not done by cbl), and fly from the first frame after.
    #[arg(long, conflicts_with = "shadow")]
    takeoff: bool,
    /// After a take-off on a topic (ardrone, generic), seconds the vehicle is given to climb.
    #[arg(long, default_value_t = 5.0, value_name = "S", requires = "takeoff")]
    takeoff_wait: f64,
    /// Velocity commands: geometry_msgs/msg/Twist (default: the --vehicle's).
    #[arg(long, value_name = "TOPIC")]
    cmd_topic: Option<String>,
    /// Land: std_msgs/msg/Empty (default: the --vehicle's land topic; not for a driver that
    /// lands through a service).
    #[arg(long, value_name = "TOPIC")]
    land_topic: Option<String>,
    /// What the camera topic carries (auto: `…/compressed` is CompressedImage, else Image).
    #[arg(long, value_enum, default_value_t = CameraTypeArg::Auto)]
    camera_type: CameraTypeArg,
    /// How camera frames are taken: best_effort takes any publisher; reliable only reliable
    /// ones.
    #[arg(long, value_enum, default_value_t = QosArg::BestEffort)]
    qos: QosArg,
    /// Seconds to wait for the first frame.
    #[arg(long, default_value_t = 10.0, value_name = "S")]
    wait: f64,
    /// Seconds without a frame before the vehicle is told to hover; it is told to land 2 s
    /// later and the flight ends.
    #[arg(long, default_value_t = 1.0, value_name = "S")]
    link_timeout: f64,
    /// A shadow flight: another navigator flies the vehicle. The models and Algorithm 1 run
    /// on the frames as in flight, nothing is published, and the commands that were really
    /// flown (on --shadow-cmd-topic and --land-topic) are recorded beside this pilot's own:
    /// `cbl compare FILE` then shows where they disagree. The flight ends when the vehicle is
    /// landed, crashes or its camera stops.
    #[arg(long)]
    shadow: bool,
    /// The velocity commands a shadow flight watches (default: --cmd-topic).
    #[arg(long, value_name = "TOPIC", requires = "shadow")]
    shadow_cmd_topic: Option<String>,
    /// Do not publish the navigator's state on the graph. By default a live flight publishes,
    /// on a node of its own (/cbl_state), its estimates (/cbl/estimate,
    /// cbl_msgs/msg/CblEstimate, stamped with the frame's header), its decisions
    /// (/cbl/command, cbl_msgs/msg/ControlCommand), the CBL over the camera image
    /// (/cbl/image_annotations, foxglove_msgs/msg/ImageAnnotations) and once a second
    /// /diagnostics (diagnostic_msgs/msg/DiagnosticArray: frame and decision rates, latency,
    /// link, frames lost); all reliable, keep last 10.
    #[arg(long, conflicts_with = "publish_state")]
    no_publish_state: bool,
    /// Publish the navigator's state in a shadow flight too (off there by default: a shadow
    /// publishes nothing unless asked).
    #[arg(long, requires = "shadow")]
    publish_state: bool,
}

#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum CameraTypeArg {
    Auto,
    Compressed,
    Raw,
}

#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum QosArg {
    BestEffort,
    Reliable,
}

/// How often a live flight's frame loss is reported on stderr.
const LOSS_REPORT_INTERVAL: std::time::Duration = std::time::Duration::from_secs(5);

fn seconds(what: &str, s: f64) -> Result<std::time::Duration> {
    if !(s.is_finite() && s > 0.0 && s < 1e6) {
        bail!("{what} must be a positive number of seconds");
    }
    Ok(std::time::Duration::from_secs_f64(s))
}

impl Ros2Args {
    /// The driver profile, with --cmd-topic and --land-topic over its own.
    fn profile(&self) -> Result<ros2link::VehicleProfile> {
        self.vehicle
            .profile(self.cmd_topic.as_deref(), self.land_topic.as_deref())
    }

    /// The camera topic: the one given, else the driver's own.
    fn camera_topic(&self, given: &str, profile: &ros2link::VehicleProfile) -> Result<String> {
        if !given.is_empty() {
            return Ok(given.to_string());
        }
        match &profile.camera {
            Some((topic, _)) => Ok(topic.clone()),
            None => bail!(
                "--source ros2: a {} driver has no camera topic of its own; name it \
                 (--source ros2:TOPIC)",
                self.vehicle.vehicle.vehicle().name()
            ),
        }
    }

    fn link(&self, topic: &str) -> Result<ros2link::LinkOptions> {
        let profile = self.profile()?;
        if self.takeoff && profile.takeoff.is_none() {
            bail!(
                "--takeoff: cbl does not take a {} off (arm it, take it off and switch it to \
                 offboard with the ground station, then fly without --takeoff)",
                self.vehicle.vehicle.vehicle().name()
            );
        }
        let topic = self.camera_topic(topic, &profile)?;
        let mut link = ros2link::LinkOptions::new(&topic, self.wire.wire()?);
        link.shadow = self.shadow;
        link.shadow_cmd_topic = self.shadow_cmd_topic.clone();
        link.takeoff = self.takeoff;
        link.takeoff_settle = seconds("--takeoff-wait", self.takeoff_wait)?;
        // The driver's camera type, when the topic is its own.
        let own_type = profile
            .camera
            .as_ref()
            .filter(|(t, _)| *t == topic)
            .map(|(_, kind)| *kind);
        link.vehicle = profile;
        link.camera_type = match self.camera_type {
            CameraTypeArg::Auto => {
                own_type.unwrap_or_else(|| ros2link::CameraType::for_topic(&topic))
            }
            CameraTypeArg::Compressed => ros2link::CameraType::Compressed,
            CameraTypeArg::Raw => ros2link::CameraType::Raw,
        };
        link.camera_qos = match self.qos {
            QosArg::BestEffort => ros2link::CameraQos::BestEffort,
            QosArg::Reliable => ros2link::CameraQos::Reliable,
        };
        link.wait = seconds("--wait", self.wait)?;
        link.link_timeout = seconds("--link-timeout", self.link_timeout)?;
        Ok(link)
    }
}

/// What flies: the pilot with its networks, or the controller on the ground truth.
enum Navigator {
    Models(Box<Pilot>),
    Truth(Box<flightloop::TruthPilot>),
}

#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum EstimatesArg {
    Models,
    Truth,
}

#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum Mode {
    Virtual,
    Measured,
}

/// Runs `cbl fly`.
pub fn run(args: Args) -> Result<Outcome> {
    live::check_timeline(args.rerun)?;
    args.live_view.check()?;
    if !(args.duration > 0.0 && args.duration.is_finite()) {
        bail!("--duration must be a positive number of seconds");
    }
    let angle_model = match &args.angle_model {
        Some(p) => p.clone(),
        None => sample_model("angle_v1.onnx")?,
    };
    let distance_model = match &args.distance_model {
        Some(p) => p.clone(),
        None => sample_model("distance_v1.onnx")?,
    };
    let controller = controller_config(args.config.as_deref())?;
    let delta_theta_deg = controller.delta_theta_deg;
    let truth_estimates = args.estimates == EstimatesArg::Truth;
    if truth_estimates && args.source != "sim" {
        bail!("--estimates truth needs the simulator's ground truth: --source sim");
    }
    if truth_estimates && (args.angle_model.is_some() || args.distance_model.is_some()) {
        bail!("--estimates truth runs no models: leave out --angle-model and --distance-model");
    }
    let mut navigator = if truth_estimates {
        Navigator::Truth(Box::new(flightloop::TruthPilot::new(controller)))
    } else {
        Navigator::Models(Box::new(Pilot::load(
            args.engine.open()?,
            &angle_model,
            Some(&distance_model),
            controller,
        )?))
    };

    let mut sim_setup = None;
    let mut state: Option<ros2link::StatePublisher> = None;
    let live = args.source.starts_with("ros2:") || args.source == "ros2";
    if args.ros2.shadow && !live {
        bail!("--shadow watches a live vehicle: it needs --source ros2:TOPIC");
    }
    let time_mode = if live { Mode::Measured } else { args.time_mode };
    let (mut source, id): (Box<dyn Source>, String) = if args.source == "sim" {
        let setup = args
            .simulated
            .setup(args.vehicle_model, args.jpeg_quality)?;
        let mode = if time_mode == Mode::Virtual { "v" } else { "m" };
        let s = &args.simulated;
        let id = format!("sim-f{}-c{}-s{}-{mode}", s.corridor_family, s.corridor, s.seed);
        let mut source = SimSource::from_setup(&setup);
        // --no-images in virtual time: the next frame is made on a second thread while the
        // pilot works (the same flight, byte for byte), where a core is free.
        if let Navigator::Models(pilot) = &navigator
            && args.no_images
            && time_mode == Mode::Virtual
            && replay::pipeline_pays(1)
        {
            source.speculate(Some(pilot.preparer()));
        }
        sim_setup = Some(setup);
        (Box::new(source), id)
    } else if live {
        let given = args.source.strip_prefix("ros2:").unwrap_or_default();
        let link = args.ros2.link(given)?;
        let topic = link.camera_topic.clone();
        let topic = topic.as_str();
        if !args.ros2.no_publish_state && (!args.ros2.shadow || args.ros2.publish_state) {
            let options = ros2link::StateOptions::new(link.wire.clone(), topic, delta_theta_deg);
            state = Some(ros2link::StatePublisher::start(options)?);
        }
        let source = ros2link::Ros2Source::connect(link)?;
        let started = source.describe().start_time_ns / 1_000_000_000;
        // A shadow records beside the navigator that flies: never the same default name.
        let role = if args.ros2.shadow { "-shadow" } else { "" };
        (
            Box::new(source),
            format!("ros2{}{role}-{started}", topic.replace('/', "_")),
        )
    } else if let Some(path) = args.source.strip_prefix("bag:") {
        let path = Path::new(path);
        let stem = path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        (
            Box::new(BagSource::open(path, &args.topic, args.jpeg_quality)?),
            format!("bag-{stem}"),
        )
    } else if let Some(dir) = args.source.strip_prefix("images:") {
        let dir = Path::new(dir);
        let stem = dir
            .file_name()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        (
            Box::new(FolderSource::open(dir, args.fps, sim::SIM_EPOCH_NS)?),
            format!("images-{stem}"),
        )
    } else {
        bail!(
            "--source {:?}: use sim, ros2:TOPIC, bag:PATH or images:DIR",
            args.source
        );
    };

    let output = args
        .output
        .clone()
        // The id holds a bag's or a folder's name: made safe before it names a file.
        .unwrap_or_else(|| PathBuf::from(format!("{}.mcap", safe_file_name(&format!("flight-{id}")))));
    let virtual_mode = time_mode == Mode::Virtual;
    let fly_options = FlyOptions {
        time_mode: if virtual_mode {
            TimeMode::Virtual(VirtualCompute::scaled_to(
                (args.compute.max(0.0) * 1e9) as u64,
            ))
        } else {
            TimeMode::Measured
        },
        realtime: args.realtime,
        max_duration_ns: (args.duration * 1e9) as u64,
        record_measured: args.record_measured,
        selection: flightloop::Selection::Newest,
        record_images: !args.no_images,
        ..FlyOptions::default()
    };
    let mut flight = source.describe();
    flight.id = id;
    flight.time_mode = fly_options.time_mode.name().into();
    if let TimeMode::Virtual(compute) = &fly_options.time_mode {
        flight.compute = Some(*compute);
    }
    flight.duration_limit_ns = Some(fly_options.max_duration_ns);
    let pilot_info = match &navigator {
        Navigator::Models(pilot) => {
            let mut info = pilot.metadata();
            // A measured flight depends on its host anyway: it names the CPU that computed it
            // (a virtual flight keeps only what its estimates' bits depend on).
            if !virtual_mode || args.record_measured {
                info.inference = Some(pilot.engine().platform_with_host());
            }
            info
        }
        Navigator::Truth(truth) => truth.metadata(),
    };
    let metadata = FlightMetadata {
        flight,
        pilot: Some(pilot_info),
        recorder: toolkit(),
        sim: sim_setup.as_ref().map(SimSetup::to_record),
        ..FlightMetadata::default()
    };
    // A virtual flight that is not paced writes in the loop's thread: nothing is dropped and
    // the file is a function of the seed. Live-paced flights write on a background thread.
    let direct = virtual_mode && !args.realtime;
    let options = RecorderOptions {
        wall_clock_flush: !virtual_mode,
        ..RecorderOptions::default()
    };
    let sink: Box<dyn FlightSink> = if direct {
        Box::new(DirectRecorder::create(&output, &metadata, &options)?)
    } else {
        Box::new(Recorder::start(&output, &metadata, options)?)
    };
    let live_view = args.live_view.start(&output, &metadata)?;
    let mut taps: Vec<Box<dyn recorder::FlightTap>> = Vec::new();
    if let Some(view) = &live_view {
        taps.push(Box::new(view.tap()));
    }
    if let Some(state) = &state {
        taps.push(Box::new(state.tap()));
    }
    let mut sink: Box<dyn FlightSink> = Box::new(recorder::TappedSink::new(sink, taps));
    let stop = flightloop::stop_on_signals()?;

    let bar = spinner();
    let mut last_draw = std::time::Instant::now();
    // A live link's loss as a rate, one line per interval with a loss (each gap is a WARNING
    // event in the file).
    let link_loss = source.link_loss();
    let camera = source
        .describe()
        .extra
        .get("ros2_topic")
        .cloned()
        .unwrap_or_else(|| args.source.clone());
    let mut loss_since = (std::time::Instant::now(), flightloop::LinkCounts::default());
    let processor: &mut dyn flightloop::FrameProcessor = match &mut navigator {
        Navigator::Models(pilot) => pilot.as_mut(),
        Navigator::Truth(truth) => truth.as_mut(),
    };
    let report = flightloop::fly(
        source.as_mut(),
        processor,
        sink.as_mut(),
        &fly_options,
        &stop,
        &mut |p| {
            if last_draw.elapsed().as_millis() >= 100 {
                last_draw = std::time::Instant::now();
                bar.set_message(format!(
                    "t {:6.1} s  frames {:5}  processed {:5}  flown {}  command {}",
                    p.flight_s,
                    p.frames,
                    p.processed,
                    p.distance_flown_m
                        .map(|d| format!("{d:5.1} m"))
                        .unwrap_or_else(|| "-".into()),
                    p.action.name()
                ));
                bar.tick();
            }
            if let Some(loss) = &link_loss
                && loss_since.0.elapsed() >= LOSS_REPORT_INTERVAL
            {
                let now = loss.counts();
                let interval = now.since(loss_since.1);
                if interval.lost > 0 {
                    bar.suspend(|| {
                        errln!(
                            "cbl: {}: {} of {} frames lost in the last {:.0} s ({:.1} %); {} of {} \
                             since the start",
                            escape(&camera),
                            interval.lost,
                            interval.received + interval.lost,
                            loss_since.0.elapsed().as_secs_f64(),
                            100.0 * interval.loss_rate(),
                            now.lost,
                            now.received + now.lost
                        )
                    });
                }
                loss_since = (std::time::Instant::now(), now);
            }
        },
    );
    bar.finish_and_clear();
    let interrupted = stop.load(Ordering::Relaxed);
    // A live vehicle is never left flying on its last command: whatever ended the flight (the
    // time limit, a signal, an error in the loop, a silent camera), it is told to land — first,
    // before the file is finished. Not a shadow (it sends nothing), nor a vehicle that landed
    // or said itself that it crashed or reached the end of the corridor.
    let ended_by_vehicle = matches!(
        &report,
        Ok(r) if matches!(
            r.ending,
            flightloop::Ending::Landed
                | flightloop::Ending::Crashed(_)
                | flightloop::Ending::EndOfCorridor
        )
    );
    if source.live() && !source.shadow() && !ended_by_vehicle {
        source.end_flight();
        for c in source.take_commands() {
            sink.command(c.header.stamp.as_ns(), c);
        }
        for e in source.take_events() {
            sink.event(e.header.stamp.as_ns(), e);
        }
        let why = match &report {
            _ if interrupted => "interrupted".to_string(),
            Ok(r) => r.ending.describe(),
            Err(_) => "the flight loop stopped on an error".to_string(),
        };
        errln!("cbl: {}: land sent to the vehicle", escape(&why));
        for damage in source.take_damage() {
            errln!("cbl: WARNING: {}", escape(&damage));
        }
    }
    // Finish the file whatever happened in the loop, then report the loop's error if any.
    let summary = sink.close().context("finishing the flight log");
    let live_view = live::finish(live_view);
    let state = state.map(|s| {
        let summary = s.finish(std::time::Duration::from_secs(2));
        errln!(
            "cbl: navigator state on the graph: {} messages published ({} /diagnostics), {} dropped{}",
            summary.published,
            summary.diagnostics,
            summary.dropped,
            summary
                .error
                .as_ref()
                .map(|e| format!("; {}", escape(e)))
                .unwrap_or_default()
        );
        summary
    });
    let summary = summary?;
    let report = report?;

    if args.json {
        print_json(&json!({
            "output": summary.file.path,
            "frames": report.frames,
            "processed": report.processed,
            "dropped": summary.frames_dropped,
            "bad_frames": report.bad_frames,
            "source_damage": report.source_damage,
            "source_events": report.source_events,
            "ending": report.ending.describe(),
            "crashed": matches!(report.ending, flightloop::Ending::Crashed(_)),
            "landed": matches!(
                report.ending,
                flightloop::Ending::Landed | flightloop::Ending::LandedByNavigator
            ),
            "land_not_confirmed": source.left_flying(),
            "link": link_loss.as_ref().map(|l| {
                let c = l.counts();
                json!({
                    "frames_received": c.received,
                    "frames_lost": c.lost,
                    "gaps": c.gaps,
                    "loss_rate": c.loss_rate(),
                })
            }),
            "duration_s": report.duration_s,
            "distance_flown_m": report.distance_flown_m,
            "actions": report.actions,
            "shadow": source.shadow(),
            "flown_commands": report.flown,
            "messages": summary.messages,
            "file_bytes": summary.file.file_bytes,
            "live_view": live::to_json(&live_view),
            "state_published": state.as_ref().map(|s| json!({
                "published": s.published,
                "diagnostics": s.diagnostics,
                "dropped": s.dropped,
                "error": s.error,
            })),
        }))?;
    } else {
        outln!("{}", summary.file.path.display());
        outln!("  ending     {}", report.ending.describe());
        outln!(
            "  frames     {} received, {} processed, {} dropped, {} undecodable",
            report.frames, report.processed, summary.frames_dropped, report.bad_frames
        );
        outln!(
            "  flight     {:.1} s{}",
            report.duration_s,
            report
                .distance_flown_m
                .map(|d| format!(", {d:.1} m along the corridor"))
                .unwrap_or_default()
        );
        let actions: Vec<String> = report
            .actions
            .iter()
            .map(|(a, n)| format!("{a} {n}"))
            .collect();
        outln!("  commands   {}", actions.join(", "));
        if source.shadow() {
            outln!(
                "  shadow     nothing sent; {} flown commands recorded (cbl compare {})",
                report.flown,
                summary.file.path.display()
            );
        }
        outln!(
            "  file       {} messages, {}",
            summary.messages,
            bytes(summary.file.file_bytes as f64)
        );
    }
    if args.rerun {
        let rrd = live::write_timeline_beside(&summary.file.path)?;
        errln!("cbl: wrote {}", rrd.display());
    }
    if interrupted {
        errln!(
            "cbl: interrupted; {} is complete up to the signal",
            summary.file.path.display()
        );
    }
    // Frames lost on a live link: one total (the rate was printed as it flew).
    for damage in report
        .source_damage
        .iter()
        .filter(|d| link_loss.is_none() || !d.contains(ros2link::source::FRAMES_LOST))
    {
        errln!("cbl: source damaged, read past: {}", escape(damage));
    }
    if let Some(loss) = &link_loss {
        let total = loss.counts();
        if total.lost > 0 {
            errln!(
                "cbl: {} of {} frames lost before they were taken ({:.1} %, in {} gaps; each a \
                 WARNING event in the file)",
                total.lost,
                total.received + total.lost,
                100.0 * total.loss_rate(),
                total.gaps
            );
        }
    }
    for e in &report.source_events {
        errln!("cbl: {}", escape(e));
    }
    // A vehicle told to land that did not confirm it is the operator's at once (exit 1).
    if let Some(why) = source.left_flying() {
        errln!(
            "cbl: DANGER: the vehicle did not confirm the land ({}); it may still be flying: \
             take it over",
            escape(&why)
        );
        return Ok(Outcome::Failed);
    }
    // An interrupted flight's file is complete; lost frames are what exit 3 reports.
    Ok(Outcome::lost_if(
        summary.frames_dropped > 0 || report.bad_frames > 0 || !report.source_damage.is_empty(),
    ))
}
