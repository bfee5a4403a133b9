//! `cbl sim`: the corridor simulator by hand: one frame for a pose, or a labelled dataset.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use serde_json::json;
use sim::dataset::{DatasetConfig, ImageFormat};
use sim::{Camera, CorridorFamily, Pose, Renderer, draw_cbl};

use crate::shared::Outcome;
use crate::shared::output::{bytes, print_json, progress, write_atomic};
use crate::shared::ros2::{VehicleArgs, WireArgs};
use crate::shared::simulated::{SimArgs, VehicleModelArg};
use crate::shared::terminal::{errln, outln};

/// The corridor simulator: render a frame for a pose, export a labelled dataset.
#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    command: Command,
}

#[derive(clap::Subcommand)]
enum Command {
    /// Render one frame for a pose and print its exact labels θ and d.
    Frame(FrameArgs),
    /// Write a NITRCorrV1-style labelled dataset (translation and rotation subsets, split by
    /// corridor into train and test).
    Dataset(DatasetArgs),
    /// Serve the simulator as a ROS 2 drone: camera out, commands and land in (a generic driver,
    /// or tello_ros, MAVROS, Crazyswarm2, ardrone_autonomy with --vehicle), in real time.
    Serve(ServeArgs),
}

/// `cbl sim serve`.
#[derive(clap::Args)]
#[command(after_help = "\
Flies the simulated corridor in real time as a drone on a ROS 2 wire: publishes its camera at \
its frame rate on --topic (sensor_msgs/msg/CompressedImage, JPEG; --raw: sensor_msgs/msg/Image, \
rgb8), each frame when the simulated link (the AR.Drone's delay) delivers it, stamped with its \
capture time; takes geometry_msgs/msg/Twist on --cmd-topic (linear.x pitch forward, linear.y roll \
left, angular.z yaw left, in [-1, 1]; all zero hovers) and std_msgs/msg/Empty on --land-topic; \
with --vehicle it is that driver instead: its camera, its commands in its units (MAVROS and \
Crazyflie velocities back to setpoints by --max-speed and --max-yaw-rate), its land and take-off \
services answered as the driver does (tello_action and tello_response, mavros cmd/land, \
Crazyswarm2's notify_setpoints_stop, land and takeoff) with the --rmw's service mapping; \
publishes its ground truth (cbl_msgs/msg/TruthState, stamped as its frame) on /cbl/sim/truth and \
its crash or end of corridor (cbl_msgs/msg/FlightEvent) on /cbl/sim/event, and stops there, \
after a land, or after --duration. Fly it with `cbl fly --source ros2:TOPIC` (and the same \
--vehicle).

Exit codes: 0 success, 1 error, 2 bad usage.")]
struct ServeArgs {
    #[command(flatten)]
    simulated: SimArgs,
    /// Vehicle response model.
    #[arg(long, value_enum, default_value_t = VehicleModelArg::Tilt)]
    vehicle_model: VehicleModelArg,
    /// JPEG quality of the frames.
    #[arg(long, default_value_t = 90, value_parser = clap::value_parser!(u8).range(1..=100))]
    jpeg_quality: u8,
    /// The camera topic [default: the --vehicle's own camera (ardrone, tello), else
    /// /camera/image_raw/compressed, or /camera/image_raw with --raw].
    #[arg(long, value_name = "TOPIC")]
    topic: Option<String>,
    /// Publish raw sensor_msgs/msg/Image (rgb8) instead of JPEG CompressedImage (a driver's
    /// own camera is raw already).
    #[arg(long)]
    raw: bool,
    /// Velocity commands taken (default: the --vehicle's).
    #[arg(long, value_name = "TOPIC")]
    cmd_topic: Option<String>,
    /// Land taken, std_msgs/msg/Empty (default: the --vehicle's land topic).
    #[arg(long, value_name = "TOPIC")]
    land_topic: Option<String>,
    #[command(flatten)]
    vehicle: VehicleArgs,
    #[command(flatten)]
    wire: WireArgs,
    /// Stop after this many seconds.
    #[arg(long, default_value_t = 120.0)]
    duration: f64,
    /// Print the summary as JSON.
    #[arg(long)]
    json: bool,
}

/// Which corridor and camera.
#[derive(clap::Args)]
struct WorldArgs {
    /// Corridor family seed.
    #[arg(long, default_value_t = 0)]
    family_seed: u64,
    /// Corridor index in the family.
    #[arg(long, default_value_t = 0)]
    corridor: u32,
    /// Image width, px.
    #[arg(long, default_value_t = 320)]
    width: u32,
    /// Image height, px.
    #[arg(long, default_value_t = 180)]
    height: u32,
    /// Horizontal field of view (a bare number is degrees; or 1.2rad).
    #[arg(long, default_value = "90deg", value_parser = parse_angle)]
    hfov: f64,
    /// Camera height above the floor, m.
    #[arg(long, default_value_t = 1.0)]
    camera_height: f64,
}

impl WorldArgs {
    fn camera(&self) -> Result<Camera> {
        if self.width == 0 || self.height == 0 || self.width > 8192 || self.height > 8192 {
            bail!(
                "image size {}x{} is out of range (1..=8192)",
                self.width,
                self.height
            );
        }
        if !(1f64.to_radians()..179f64.to_radians()).contains(&self.hfov) {
            bail!("horizontal field of view must be between 1° and 179°");
        }
        Ok(Camera {
            width: self.width,
            height: self.height,
            hfov_rad: self.hfov,
            height_m: self.camera_height,
        })
    }
}

#[derive(clap::Args)]
struct FrameArgs {
    #[command(flatten)]
    world: WorldArgs,
    /// Distance along the corridor, m.
    #[arg(long, default_value_t = 2.0)]
    x: f64,
    /// Lateral offset, m; > 0 is left of the CBL.
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    y: f64,
    /// Yaw, > 0 turned left (a bare number is degrees; or -0.1rad).
    #[arg(long, default_value = "0deg", allow_hyphen_values = true, value_parser = parse_angle)]
    yaw: f64,
    /// Draw the CBL in red, as the paper's bisector images.
    #[arg(long)]
    overlay: bool,
    /// Output image (.png or .jpg).
    #[arg(short, long)]
    output: PathBuf,
    /// Print the labels as JSON.
    #[arg(long)]
    json: bool,
}

#[derive(clap::Args)]
struct DatasetArgs {
    /// Output directory (must not exist; written as DIR.part and renamed when complete).
    #[arg(long)]
    out: PathBuf,
    /// Corridor family seed.
    #[arg(long, default_value_t = 0)]
    family_seed: u64,
    /// Corridors in all.
    #[arg(long, default_value_t = 80)]
    corridors: u32,
    /// Corridors held out for testing.
    #[arg(long, default_value_t = 21)]
    test_corridors: u32,
    /// Translation images for training.
    #[arg(long, default_value_t = 35_000)]
    translation_train: usize,
    /// Translation images for testing.
    #[arg(long, default_value_t = 600)]
    translation_test: usize,
    /// Rotation images for training.
    #[arg(long, default_value_t = 21_000)]
    rotation_train: usize,
    /// Rotation images for testing.
    #[arg(long, default_value_t = 300)]
    rotation_test: usize,
    /// Random poses per line besides the fixed 9 (translation) or 3 (rotation).
    #[arg(long, default_value_t = 3)]
    jitter_per_line: usize,
    /// Image format.
    #[arg(long, value_enum, default_value_t = Format::Jpeg)]
    format: Format,
    /// JPEG quality.
    #[arg(long, default_value_t = 90, value_parser = clap::value_parser!(u8).range(1..=100))]
    jpeg_quality: u8,
    /// Also write every image with the CBL drawn (bisector/ beside images/).
    #[arg(long)]
    bisector: bool,
    /// Worker threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Camera width, px.
    #[arg(long, default_value_t = 320)]
    width: u32,
    /// Camera height, px.
    #[arg(long, default_value_t = 180)]
    height: u32,
    /// Print the summary as JSON.
    #[arg(long)]
    json: bool,
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum Format {
    Png,
    Jpeg,
}

/// Parses `5`, `5deg`, `-5°` (degrees) or `0.1rad` into radians.
fn parse_angle(text: &str) -> Result<f64, String> {
    let t = text.trim();
    let (number, to_rad) = if let Some(n) = t.strip_suffix("rad") {
        (n, 1.0)
    } else if let Some(n) = t.strip_suffix("deg").or_else(|| t.strip_suffix('°')) {
        (n, std::f64::consts::PI / 180.0)
    } else {
        (t, std::f64::consts::PI / 180.0)
    };
    let value: f64 = number
        .trim()
        .parse()
        .map_err(|_| format!("{text:?} is not an angle (e.g. -5deg, 0.1rad)"))?;
    if !value.is_finite() {
        return Err(format!("{text:?} is not finite"));
    }
    Ok(value * to_rad)
}

/// Runs `cbl sim`.
pub fn run(args: Args) -> Result<Outcome> {
    match args.command {
        Command::Frame(args) => frame(args),
        Command::Dataset(args) => dataset(args),
        Command::Serve(args) => serve(args),
    }
}

fn frame(args: FrameArgs) -> Result<Outcome> {
    let camera = args.world.camera()?;
    let family = CorridorFamily {
        seed: args.world.family_seed,
    };
    let corridor = family.corridor(args.world.corridor);
    let pose = Pose {
        x_m: args.x,
        y_m: args.y,
        yaw_rad: args.yaw,
    };
    let half = corridor.width_m / 2.0;
    if !(args.y.abs() < half && args.x > -1.0 && args.x < corridor.length_m) {
        bail!(
            "pose x={} y={} is outside corridor {} (length {:.2} m, width {:.2} m)",
            args.x,
            args.y,
            args.world.corridor,
            corridor.length_m,
            corridor.width_m
        );
    }
    let format = match args
        .output
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
    {
        Some(e) if e == "png" => image::ImageFormat::Png,
        Some(e) if e == "jpg" || e == "jpeg" => image::ImageFormat::Jpeg,
        _ => bail!("{}: name a .png or .jpg output", args.output.display()),
    };
    let mut image = Renderer::new(&corridor).render(&camera, &pose, 0);
    if args.overlay {
        draw_cbl(&mut image, &camera, &pose, corridor.length_m);
    }
    let mut encoded = std::io::Cursor::new(Vec::new());
    image
        .write_to(&mut encoded, format)
        .context("encoding the frame")?;
    write_atomic(&args.output, encoded.get_ref())?;
    let labels = camera.labels(&pose);
    if args.json {
        print_json(&json!({
            "output": args.output,
            "corridor": { "family_seed": family.seed, "index": args.world.corridor, "seed": corridor.seed,
                          "width_m": corridor.width_m, "length_m": corridor.length_m },
            "pose": { "x_m": pose.x_m, "y_m": pose.y_m, "yaw_rad": pose.yaw_rad },
            "angle_rad": labels.map(|l| l.angle_rad),
            "angle_deg": labels.map(|l| l.angle_rad.to_degrees()),
            "distance": labels.map(|l| l.distance),
        }))?;
    } else {
        outln!(
            "{}: corridor {} (seed {}, {:.2} m wide, {:.1} m long), x={:.2} m y={:+.2} m yaw={:+.2}°",
            args.output.display(),
            args.world.corridor,
            corridor.seed,
            corridor.width_m,
            corridor.length_m,
            pose.x_m,
            pose.y_m,
            pose.yaw_rad.to_degrees()
        );
        match labels {
            Some(l) => outln!(
                "  θ = {:.3}° ({:.6} rad)   d = {:.4}",
                l.angle_rad.to_degrees(),
                l.angle_rad,
                l.distance
            ),
            None => outln!("  facing backwards: the CBL has no vanishing point ahead, no labels"),
        }
    }
    Ok(Outcome::Clean)
}

fn dataset(args: DatasetArgs) -> Result<Outcome> {
    let config = DatasetConfig {
        family_seed: args.family_seed,
        corridors: args.corridors,
        test_corridors: args.test_corridors,
        camera: Camera {
            width: args.width,
            height: args.height,
            ..Camera::default()
        },
        translation_train: args.translation_train,
        translation_test: args.translation_test,
        rotation_train: args.rotation_train,
        rotation_test: args.rotation_test,
        jitter_per_line: args.jitter_per_line,
        format: match args.format {
            Format::Png => ImageFormat::Png,
            Format::Jpeg => ImageFormat::Jpeg(args.jpeg_quality),
        },
        bisector_images: args.bisector,
        ..DatasetConfig::default()
    };
    let total = (config.translation_train
        + config.translation_test
        + config.rotation_train
        + config.rotation_test) as u64;
    let bar = progress(total, "dataset", "images");
    let start = Instant::now();
    let pool = rayon_pool(args.threads)?;
    let summary = pool.install(|| {
        sim::dataset::export(&config, &args.out, &|done| bar.set_position(done as u64))
    });
    bar.finish_and_clear();
    let summary = summary?;
    let seconds = start.elapsed().as_secs_f64();
    if args.json {
        print_json(&json!({
            "out": summary.out,
            "images": summary.images(),
            "counts": summary.counts.iter().map(|(s, p, n)| json!({"subset": s, "split": p, "images": n})).collect::<Vec<_>>(),
            "test_corridors": summary.test_corridors,
            "image_bytes": summary.image_bytes,
            "seconds": seconds,
        }))?;
    } else {
        outln!(
            "{}: {} images ({}) in {:.1} s, {:.0} images/s",
            summary.out.display(),
            summary.images(),
            bytes(summary.image_bytes as f64),
            seconds,
            summary.images() as f64 / seconds
        );
        for (subset, split, n) in &summary.counts {
            outln!("  {subset:<12} {split:<5} {n}");
        }
        outln!("  test corridors: {:?}", summary.test_corridors);
    }
    Ok(Outcome::Clean)
}

fn rayon_pool(threads: Option<usize>) -> Result<rayon::ThreadPool> {
    let mut builder = rayon::ThreadPoolBuilder::new();
    if let Some(n) = threads {
        builder = builder.num_threads(n.max(1));
    }
    builder.build().context("starting worker threads")
}

fn serve(args: ServeArgs) -> Result<Outcome> {
    if !(args.duration > 0.0 && args.duration < 1e6) {
        bail!("--duration must be a positive number of seconds");
    }
    let setup = args
        .simulated
        .setup(args.vehicle_model, args.jpeg_quality)?;
    let wire = args.wire.wire()?;
    let mut options = ros2link::ServeOptions::new(wire);
    options.vehicle = args
        .vehicle
        .profile(args.cmd_topic.as_deref(), args.land_topic.as_deref())?;
    let own_camera = options.vehicle.camera.clone();
    (options.camera_topic, options.camera_type) = match (&args.topic, own_camera) {
        (Some(topic), _) => (topic.clone(), ros2link::CameraType::Compressed),
        (None, Some((topic, kind))) => (topic, kind),
        (None, None) if args.raw => ("/camera/image_raw".into(), ros2link::CameraType::Raw),
        (None, None) => (
            "/camera/image_raw/compressed".into(),
            ros2link::CameraType::Compressed,
        ),
    };
    if args.raw {
        options.camera_type = ros2link::CameraType::Raw;
    }
    options.max_duration = std::time::Duration::from_secs_f64(args.duration);
    let stop = flightloop::stop_on_signals()?;
    errln!(
        "cbl: serving {} as a {} on {} (domain {}); commands on {}, land by {}",
        setup.corridor_name(),
        options.vehicle.vehicle.name(),
        options.camera_topic,
        options.wire.domain,
        options.vehicle.command.topic(),
        options.vehicle.land.describe()
    );
    let bar = crate::shared::output::spinner();
    let report = ros2link::serve(&setup, &options, &stop, &mut |r| {
        bar.set_message(format!(
            "t {:6.1} s  frames {:5}  commands {:5}  flown {:5.1} m",
            r.seconds, r.frames, r.commands, r.distance_flown_m
        ));
        bar.tick();
    });
    bar.finish_and_clear();
    let report = report?;
    if args.json {
        print_json(&json!({
            "frames": report.frames,
            "commands": report.commands,
            "commands_lost": report.commands_lost,
            "requests": report.requests,
            "ending": report.ending,
            "distance_flown_m": report.distance_flown_m,
            "seconds": report.seconds,
        }))?;
    } else {
        let lost = match report.commands_lost {
            0 => String::new(),
            n => format!(" ({n} sent but never taken: lost on the link)"),
        };
        outln!(
            "served {:.1} s: {} frames, {} commands taken{lost}, {:.1} m flown; {}",
            report.seconds,
            report.frames,
            report.commands,
            report.distance_flown_m,
            report.ending
        );
    }
    Ok(Outcome::Clean)
}
