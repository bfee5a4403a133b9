//! `cbl fly` end to end: a recorded flight, byte-identical virtual flights, and crash safety
//! under SIGKILL and SIGINT.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use flightlog::messages::{EventKind, FlightEvent};
use flightlog::{FlightLog, Integrity};

use crate::{cbl, fixture, stderr};

/// A controller that always pitches forward, so a flight lasts (the tiny test models would
/// otherwise steer into a wall within seconds).
fn straight_config(dir: &Path) -> String {
    let path = dir.join("straight.toml");
    std::fs::write(&path, "delta_theta_deg = 89.0\ndelta_d = 0.49\n").unwrap();
    path.to_str().unwrap().to_string()
}

fn fly_args(out: &Path, extra: &[&str]) -> Vec<String> {
    let mut args: Vec<String> = vec![
        "fly".into(),
        "--angle-model".into(),
        fixture("angle_tiny.onnx"),
        "--distance-model".into(),
        fixture("distance_tiny.onnx"),
        "-o".into(),
        out.to_str().unwrap().into(),
    ];
    args.extend(extra.iter().map(|s| s.to_string()));
    args
}

fn spawn(args: &[String]) -> Child {
    Command::new(env!("CARGO_BIN_EXE_cbl"))
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// Starts a 60 s real-time flight that flies straight in still air, recording to `out`.
fn spawn_long_flight(dir: &Path, out: &Path) -> Child {
    let config = straight_config(dir);
    let extra = [
        "--realtime",
        "--duration",
        "60",
        "--wind",
        "0",
        "--config",
        &config,
    ];
    spawn(&fly_args(out, &extra))
}

#[test]
fn records_a_flight_that_info_reports() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("flight.mcap");
    let output = cbl(fly_args(&out, &["--duration", "4", "--json"]));
    assert!(output.status.success(), "{}", stderr(&output));
    let summary: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    assert!(summary["frames"].as_u64().unwrap() > 60);
    assert!(summary["processed"].as_u64().unwrap() > 30);
    let info = cbl(["info", out.to_str().unwrap(), "--json"]);
    assert!(info.status.success(), "{}", stderr(&info));
    let info: serde_json::Value = serde_json::from_slice(&info.stdout).unwrap();
    assert_eq!(info[0]["integrity"], "complete");
    assert_eq!(info[0]["models"].as_array().unwrap().len(), 2);
    assert_eq!(info[0]["metadata"]["cbl.flight"]["source"], "sim");
    assert!(
        info[0]["metadata"]["cbl.pilot"]["controller_toml"]
            .as_str()
            .unwrap()
            .contains("delta_theta_deg")
    );
}

#[test]
fn same_seed_same_sha256() {
    let dir = tempfile::tempdir().unwrap();
    let config = straight_config(dir.path());
    let hash = |name: &str, seed: &str| -> String {
        let out: PathBuf = dir.path().join(name);
        let output = cbl(fly_args(
            &out,
            &["--duration", "3", "--seed", seed, "--config", &config],
        ));
        assert!(output.status.success(), "{}", stderr(&output));
        flightlog::sha256_file(&out).unwrap()
    };
    assert_eq!(hash("a.mcap", "7"), hash("b.mcap", "7"));
    assert_ne!(hash("a.mcap", "7"), hash("c.mcap", "8"));
}

#[test]
fn sigkill_keeps_every_frame_older_than_a_second() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("killed.mcap");
    let mut child = spawn_long_flight(dir.path(), &out);
    // The flight starts when the recorder creates its file: wait for that, then fly 3.5 s.
    let part = dir.path().join("killed.mcap.part");
    let waiting = Instant::now();
    while !part.exists() {
        assert!(
            waiting.elapsed() < Duration::from_secs(30),
            "cbl fly never started"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    let started = Instant::now();
    std::thread::sleep(Duration::from_millis(3500));
    let wall_s = started.elapsed().as_secs_f64();
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    assert!(
        !out.exists(),
        "a killed flight never appears under the final name"
    );
    let log = FlightLog::open(&part).unwrap();
    assert!(!log.integrity().is_complete());
    let (rows, _) = log.frames(true).unwrap();
    let images: Vec<_> = rows
        .iter()
        .filter_map(|r| r.image.as_ref().map(|i| (r.frame_seq, i)))
        .collect();
    assert!(!images.is_empty());
    // No gaps: every frame up to the last recovered one is there.
    for (i, (seq, _)) in images.iter().enumerate() {
        assert_eq!(*seq, i as u64);
    }
    let start = images[0].1.message.header.stamp.as_ns();
    let last = images.last().unwrap().1.log_time_ns;
    let recovered_s = (last - start) as f64 * 1e-9;
    // Real-time pacing: the flight clock ran about as long as the wall clock since the file
    // appeared. A frame is logged when it arrives (0.21 s after capture), and at most one
    // second of flight is unflushed, so everything older than that must be in the file.
    assert!(recovered_s <= wall_s + 0.1, "{recovered_s} > {wall_s}");
    assert!(
        recovered_s >= wall_s - 1.0 - 0.21 - 0.3,
        "recovered {recovered_s} s of {wall_s} s"
    );

    let fixed = dir.path().join("fixed.mcap");
    let output = cbl([
        "recover",
        part.to_str().unwrap(),
        "-o",
        fixed.to_str().unwrap(),
    ]);
    assert_eq!(output.status.code(), Some(3), "{}", stderr(&output));
    let fixed_log = FlightLog::open(&fixed).unwrap();
    assert!(fixed_log.integrity().is_complete());
    assert_eq!(fixed_log.frames(true).unwrap().0.len(), rows.len());
}

#[test]
fn sigint_gives_a_complete_indexed_file() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("interrupted.mcap");
    let child = spawn_long_flight(dir.path(), &out);
    // Interrupt once the flight is under way: its first frames are flushed to the .part
    // (rather than after a fixed wait, which a slow machine could outrun).
    let part = dir.path().join("interrupted.mcap.part");
    let waiting = Instant::now();
    while FlightLog::open(&part).map_or(0, |log| log.message_count()) == 0 {
        assert!(
            waiting.elapsed() < Duration::from_secs(60),
            "cbl fly never flushed a frame"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    // SAFETY: sending a signal to our own child process.
    unsafe {
        libc::kill(child.id() as libc::pid_t, libc::SIGINT);
    }
    let output = child.wait_with_output().unwrap();
    assert_eq!(
        output.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let log = FlightLog::open(&out).unwrap();
    assert_eq!(log.integrity(), &Integrity::Complete);
    assert!(log.is_indexed());
    let events: Vec<EventKind> = log
        .read::<FlightEvent>()
        .unwrap()
        .map(|e| e.unwrap().message.kind)
        .collect();
    assert_eq!(events.last(), Some(&EventKind::Interrupted));
    assert!(!dir.path().join("interrupted.mcap.part").exists());
}

#[test]
fn an_image_folder_flies_open_loop_with_its_timestamps() {
    let dir = tempfile::tempdir().unwrap();
    let frames = dir.path().join("frames");
    std::fs::create_dir(&frames).unwrap();
    let mut csv = String::from("file,timestamp_ns\n");
    for i in 0..12u64 {
        let name = format!("img{i:03}.png");
        let out = cbl([
            "sim",
            "frame",
            "--x",
            &format!("{}", 1.0 + i as f64 * 0.1),
            "-o",
            frames.join(&name).to_str().unwrap(),
        ]);
        assert!(out.status.success(), "{}", stderr(&out));
        csv.push_str(&format!(
            "{name},{}\n",
            1_600_000_000_000_000_000u64 + i * 50_000_000
        ));
    }
    std::fs::write(frames.join("timestamps.csv"), csv).unwrap();
    let out = dir.path().join("folder.mcap");
    let source = format!("images:{}", frames.display());
    let output = cbl(fly_args(&out, &["--source", &source, "--json"]));
    assert!(output.status.success(), "{}", stderr(&output));
    let summary: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    assert_eq!(summary["frames"], 12);
    assert_eq!(summary["ending"], "source ended");
    let log = FlightLog::open(&out).unwrap();
    let (rows, _) = log.frames(true).unwrap();
    let stamps: Vec<u64> = rows
        .iter()
        .map(|r| r.image.as_ref().unwrap().message.header.stamp.as_ns())
        .collect();
    assert_eq!(
        stamps,
        (0..12)
            .map(|i| 1_600_000_000_000_000_000u64 + i * 50_000_000)
            .collect::<Vec<_>>()
    );
    assert!(
        rows.iter()
            .all(|r| r.image.as_ref().unwrap().message.format == "png")
    );
    assert!(
        rows.iter().all(|r| r.truth.is_none()),
        "open loop: no ground truth"
    );

    let empty = dir.path().join("empty");
    std::fs::create_dir(&empty).unwrap();
    let source = format!("images:{}", empty.display());
    let output = cbl(fly_args(&dir.path().join("x.mcap"), &["--source", &source]));
    assert_eq!(output.status.code(), Some(1));
    assert!(
        stderr(&output).contains("no .jpg or .png images"),
        "{}",
        stderr(&output)
    );
}

#[test]
fn no_images_flies_the_same_decisions_and_refly_brings_the_frames_back() {
    let dir = tempfile::tempdir().unwrap();
    let with = dir.path().join("with.mcap");
    let without = dir.path().join("without.mcap");
    let common = ["--duration", "3", "--seed", "4"];
    let output = cbl(fly_args(&with, &common));
    assert!(output.status.success(), "{}", stderr(&output));
    let mut extra = common.to_vec();
    extra.push("--no-images");
    let output = cbl(fly_args(&without, &extra));
    assert!(output.status.success(), "{}", stderr(&output));
    let telemetry = |path: &Path| {
        let out = cbl([
            "cat",
            path.to_str().unwrap(),
            "--topic",
            "/cbl/estimate",
            "--topic",
            "/cbl/command",
            "--topic",
            "/sim/truth",
        ]);
        assert!(out.status.success(), "{}", stderr(&out));
        String::from_utf8(out.stdout).unwrap()
    };
    let recorded = telemetry(&with);
    assert!(recorded.lines().count() > 100);
    assert_eq!(
        recorded,
        telemetry(&without),
        "the pilot saw the same frames"
    );
    let size = |path: &Path| std::fs::metadata(path).unwrap().len();
    assert!(
        size(&without) * 10 < size(&with),
        "{} {}",
        size(&without),
        size(&with)
    );
    // Re-flown from the image-less log, the frames come back, byte for byte.
    let back = dir.path().join("back.mcap");
    let fixtures = PathBuf::from(fixture("angle_tiny.onnx"));
    let out = cbl([
        "refly",
        without.to_str().unwrap(),
        "--models",
        fixtures.parent().unwrap().to_str().unwrap(),
        "-o",
        back.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let images = |path: &Path| {
        let out = cbl([
            "cat",
            path.to_str().unwrap(),
            "--topic",
            "/camera/image/compressed",
            "--json",
        ]);
        String::from_utf8(out.stdout).unwrap()
    };
    assert!(images(&with).lines().count() > 60);
    assert_eq!(images(&without).lines().count(), 0);
    assert_eq!(images(&back), images(&with));
}

#[test]
fn the_vehicle_model_is_recorded_and_chosen() {
    let dir = tempfile::tempdir().unwrap();
    let info_of = |model: &str| {
        let out_path = dir.path().join(format!("{model}.mcap"));
        let output = cbl(fly_args(
            &out_path,
            &["--duration", "2", "--no-images", "--vehicle-model", model],
        ));
        assert!(output.status.success(), "{}", stderr(&output));
        let info = cbl(["info", out_path.to_str().unwrap(), "--json"]);
        let info: serde_json::Value = serde_json::from_slice(&info.stdout).unwrap();
        info[0]["metadata"]["cbl.sim"]["config_toml"]
            .as_str()
            .unwrap()
            .to_string()
    };
    assert!(info_of("tilt").contains("model = \"tilt\""));
    assert!(info_of("velocity").contains("model = \"velocity\""));
}

#[test]
fn a_full_disk_stops_the_flight_with_one_line_and_a_recoverable_file() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("full.mcap");
    let config = straight_config(dir.path());
    // A file size limit of 3 MiB (bash counts KiB): the 60 s flight needs about 25 MiB.
    let args = fly_args(
        &out,
        &["--duration", "60", "--wind", "0", "--config", &config],
    );
    let quoted: Vec<String> = args.iter().map(|a| format!("'{a}'")).collect();
    let script = format!(
        "ulimit -f 3072; exec '{}' {}",
        env!("CARGO_BIN_EXE_cbl"),
        quoted.join(" ")
    );
    let started = Instant::now();
    let output = Command::new("bash")
        .arg("-c")
        .arg(&script)
        .output()
        .unwrap();
    assert!(
        started.elapsed() < Duration::from_secs(60),
        "it must not hang"
    );
    let err = stderr(&output);
    assert_eq!(output.status.code(), Some(1), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "one line: {err}");
    assert!(
        err.contains("full.mcap") && err.contains("too large"),
        "{err}"
    );
    assert!(!out.exists(), "nothing under the final name");
    // What was written stays a readable, recoverable file.
    let part = dir.path().join("full.mcap.part");
    let log = FlightLog::open(&part).unwrap();
    assert!(matches!(log.integrity(), Integrity::Truncated { .. }));
    let recovered = dir.path().join("recovered.mcap");
    let rec = cbl([
        "recover",
        part.to_str().unwrap(),
        "-o",
        recovered.to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(rec.status.code(), Some(3), "{}", stderr(&rec));
    let report: serde_json::Value = serde_json::from_slice(&rec.stdout).unwrap();
    assert!(
        report["messages_recovered"].as_u64().unwrap() > 100,
        "{report}"
    );
}

#[test]
fn a_bag_with_a_damaged_chunk_flies_the_rest_and_says_what_was_lost() {
    let dir = tempfile::tempdir().unwrap();
    // A recorded flight is a ROS 2 bag of camera frames; corrupt one of its image chunks.
    let sample = Path::new(env!("CARGO_MANIFEST_DIR")).join("samples/flights/clean.mcap");
    let mut bytes = std::fs::read(&sample).unwrap();
    let (mut at, mut chunks) = (8usize, Vec::new());
    while at + 9 <= bytes.len() - 8 && bytes[at] != 0x0f {
        let len = u64::from_le_bytes(bytes[at + 1..at + 9].try_into().unwrap()) as usize;
        if bytes[at] == 0x06 && len > 50_000 {
            chunks.push((at, len));
        }
        at += 9 + len;
    }
    assert!(chunks.len() >= 3, "image chunks: {chunks:?}");
    let (start, len) = chunks[1];
    bytes[start + 9 + len / 2] ^= 0xff;
    let bag = dir.path().join("damaged.mcap");
    std::fs::write(&bag, &bytes).unwrap();
    let out = dir.path().join("flown.mcap");
    let source = format!("bag:{}", bag.display());
    let output = cbl(fly_args(&out, &["--source", &source, "--json"]));
    assert_eq!(output.status.code(), Some(3), "{}", stderr(&output));
    assert!(stderr(&output).contains("CRC"), "{}", stderr(&output));
    let summary: serde_json::Value = serde_json::from_slice(&output.stdout).unwrap();
    let frames = summary["frames"].as_u64().unwrap();
    assert!(
        (150..240).contains(&frames),
        "the other chunks flew: {frames} of 240"
    );
    assert_eq!(summary["source_damage"].as_array().unwrap().len(), 1);
    let log = FlightLog::open(&out).unwrap();
    let warnings: Vec<FlightEvent> = log
        .read::<FlightEvent>()
        .unwrap()
        .map(|e| e.unwrap().message)
        .filter(|e| e.kind == EventKind::Warning && e.detail.contains("CRC"))
        .collect();
    assert_eq!(warnings.len(), 1, "the loss is in the flight's own log");
}

#[test]
fn a_flight_on_the_ground_truth_runs_no_model_and_says_so() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("truth.mcap");
    let output = cbl([
        "fly",
        "--estimates",
        "truth",
        "--no-images",
        "--duration",
        "6",
        "--camera-fps",
        "10",
        "--compute",
        "0.025",
        "-o",
        out.to_str().unwrap(),
        "--json",
    ]);
    assert!(output.status.success(), "{}", stderr(&output));
    let log = FlightLog::open(&out).unwrap();
    let meta = log.metadata();
    let pilot = meta.pilot.unwrap();
    assert!(pilot.models.is_empty());
    assert_eq!(pilot.inference.unwrap().engine, "ground-truth");
    // The camera's rate is the flight's, in cbl.sim, and the pilot takes every frame.
    assert_eq!(meta.sim.unwrap().fps, "10");
    let (rows, _) = log.frames(true).unwrap();
    let decided: Vec<_> = rows.iter().filter(|r| r.estimate.is_some()).collect();
    assert!(
        (55..=61).contains(&decided.len()),
        "10 decisions/s for 6 s: {}",
        decided.len()
    );
    // Each estimate is its frame's exact label.
    for r in &decided {
        let (e, t) = (
            &r.estimate.as_ref().unwrap().message,
            &r.truth.as_ref().unwrap().message,
        );
        assert_eq!(e.angle_rad.to_bits(), t.angle_rad.to_bits());
        if e.distance_evaluated {
            assert_eq!(e.distance.to_bits(), t.distance.to_bits());
        }
    }
    // Analysed as any flight: θ exact, the smoothness measures there.
    let analysed = cbl(["analyze", out.to_str().unwrap(), "--json"]);
    assert!(analysed.status.success(), "{}", stderr(&analysed));
    let v: serde_json::Value = serde_json::from_slice(&analysed.stdout).unwrap();
    let f = &v["flights"][0];
    assert_eq!(f["accuracy_theta"]["mae"], 0.0);
    assert!(f["smoothness"]["action_changes_per_s"].is_number());
    assert!(f["smoothness"]["lateral_m"]["rms"].is_number());
    assert!(f["scalars"]["lateral_rms_m"].is_number());
    assert!(v["definitions"]["swing"].as_str().unwrap().contains("Hann"));
    // Re-flying it needs models: said in one line.
    let refly = cbl([
        "refly",
        out.to_str().unwrap(),
        "-o",
        dir.path().join("r.mcap").to_str().unwrap(),
    ]);
    assert_eq!(refly.status.code(), Some(1));
    assert!(
        stderr(&refly).contains("ground truth"),
        "{}",
        stderr(&refly)
    );
    // The ground truth is the simulator's.
    let images = cbl([
        "fly",
        "--estimates",
        "truth",
        "--source",
        "images:/nonexistent",
    ]);
    assert_eq!(images.status.code(), Some(1));
    assert!(
        stderr(&images).contains("--source sim"),
        "{}",
        stderr(&images)
    );
    let rate = cbl([
        "fly",
        "--camera-fps",
        "0",
        "-o",
        dir.path().join("x.mcap").to_str().unwrap(),
    ]);
    assert_eq!(rate.status.code(), Some(1));
    assert!(stderr(&rate).contains("--camera-fps"), "{}", stderr(&rate));
}

/// A port nothing listens on (bound, read, closed).
fn closed_port() -> u16 {
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    listener.local_addr().unwrap().port()
}

#[test]
fn a_live_viewer_that_never_comes_changes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let config = straight_config(dir.path());
    let plain = dir.path().join("plain.mcap");
    let watched = dir.path().join("watched.mcap");
    let common = ["--duration", "3", "--seed", "4", "--config", &config];
    let out = cbl(fly_args(&plain, &common));
    assert!(out.status.success(), "{}", stderr(&out));
    let url = format!("rerun+http://127.0.0.1:{}/proxy", closed_port());
    let mut args = fly_args(&watched, &common);
    args.extend(["--rerun-connect".to_string(), url.clone(), "--json".into()]);
    let started = Instant::now();
    let out = cbl(args);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(started.elapsed() < Duration::from_secs(30));
    assert_eq!(
        flightlog::sha256_file(&plain).unwrap(),
        flightlog::sha256_file(&watched).unwrap(),
        "the flight file is the same with a live view"
    );
    let err = stderr(&out);
    assert!(err.contains(&format!("cbl: live view: {url}")), "{err}");
    assert!(err.contains("not delivered"), "{err}");
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(json["live_view"]["sent"].as_u64().unwrap() > 0, "{json}");
    assert!(
        json["live_view"]["viewer"]
            .as_str()
            .unwrap()
            .starts_with("not delivered"),
        "{json}"
    );
}

#[test]
fn live_view_arguments_are_checked_before_the_flight() {
    let dir = tempfile::tempdir().unwrap();
    let out_path = dir.path().join("f.mcap");
    let cases: [(&[&str], &str); 3] = [
        (
            &["--rerun-connect", "http://127.0.0.1:9876"],
            "a Rerun gRPC URL ends in /proxy",
        ),
        (
            &["--rerun-serve", "127.0.0.1:port"],
            "the port is not a number",
        ),
        (&["--rerun-serve", "nowhere"], "give HOST:PORT"),
    ];
    for (extra, message) in cases {
        let out = cbl(fly_args(&out_path, extra));
        assert_eq!(out.status.code(), Some(1), "{extra:?}: {}", stderr(&out));
        assert!(
            stderr(&out).contains(message),
            "{extra:?}: {}",
            stderr(&out)
        );
        assert_eq!(stderr(&out).lines().count(), 1, "{}", stderr(&out));
        assert!(!out_path.exists());
    }
    // A port already taken: one line naming it, no flight.
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = taken.local_addr().unwrap().to_string();
    let out = cbl(fly_args(&out_path, &["--rerun-serve", &addr]));
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    assert!(
        stderr(&out).contains(&format!("cannot serve the live view on {addr}")),
        "{}",
        stderr(&out)
    );
    assert!(!out_path.exists());
}

/// A live flight's vehicle options that cannot work are one line before anything joins the
/// wire: no DDS participant, no file.
#[test]
fn vehicle_options_that_cannot_fly_are_one_line_before_the_wire() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("never.mcap");
    let out = out.to_str().unwrap();
    let cases: [(&[&str], &str); 6] = [
        (
            &["--source", "ros2", "--vehicle", "mavros", "--takeoff"],
            "does not take a mavros off",
        ),
        (
            &["--source", "ros2", "--vehicle", "crazyflie"],
            "no camera topic of its own",
        ),
        (
            &[
                "--source",
                "ros2",
                "--vehicle",
                "tello",
                "--land-topic",
                "/x",
            ],
            "lands through service /tello_action",
        ),
        (
            &[
                "--source",
                "ros2",
                "--vehicle",
                "tello",
                "--rmw",
                "rmw_zenoh_cpp",
            ],
            "rmw_zenoh_cpp",
        ),
        (
            &[
                "--source",
                "ros2",
                "--vehicle",
                "ardrone",
                "--max-speed",
                "0",
            ],
            "--max-speed must be in (0, 10]",
        ),
        (
            &[
                "--source",
                "ros2",
                "--vehicle",
                "crazyflie",
                "--vehicle-ns",
                "cf5",
            ],
            "a namespace starts with '/'",
        ),
    ];
    for (args, says) in cases {
        let mut all = args.to_vec();
        all.extend(["-o", out]);
        let mut full = vec!["fly"];
        full.extend(all);
        let output = cbl(&full);
        let err = stderr(&output);
        assert_eq!(output.status.code(), Some(1), "{args:?}: {err}");
        assert!(err.contains(says), "{args:?}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{args:?}: {err}");
        assert!(!Path::new(out).exists());
    }
}
