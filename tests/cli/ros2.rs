//! Live flights over ROS 2, on one machine and never off it: every test here puts DDS on the
//! wire only inside a network namespace it makes itself (its own loopback, multicast routed
//! there), so discovery cannot leave the machine. They need root and `ip` (iproute2), as CI
//! has; without them they say so on stderr and do nothing.

use std::path::Path;
use std::process::{Child, Command, Output, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};

use crate::{stderr, stdout};

/// A network namespace with only a loopback interface, multicast on it; deleted on drop.
struct Netns {
    name: String,
}

impl Netns {
    fn new() -> Option<Self> {
        static N: AtomicU32 = AtomicU32::new(0);
        let is_root = Command::new("id")
            .arg("-u")
            .output()
            .is_ok_and(|o| String::from_utf8_lossy(&o.stdout).trim() == "0");
        if !is_root || Command::new("ip").arg("-V").output().is_err() {
            eprintln!("ros2 tests skipped: a network namespace needs root and iproute2 (`ip`)");
            return None;
        }
        let name = format!(
            "cbl-t{}-{}",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        );
        let ip = |args: &[&str]| {
            let status = Command::new("ip").args(args).status().unwrap();
            assert!(status.success(), "ip {args:?}");
        };
        ip(&["netns", "add", &name]);
        let ns = Netns { name };
        ip(&["-n", &ns.name, "link", "set", "lo", "up"]);
        ip(&["-n", &ns.name, "link", "set", "lo", "multicast", "on"]);
        ip(&["-n", &ns.name, "route", "add", "224.0.0.0/4", "dev", "lo"]);
        Some(ns)
    }

    /// `cbl ARGS` inside the namespace.
    fn cbl(&self, args: &[&str]) -> Command {
        let mut command = Command::new("ip");
        command
            .args(["netns", "exec", &self.name, env!("CARGO_BIN_EXE_cbl")])
            .args(args)
            .env_remove("RUST_BACKTRACE")
            .env_remove("ROS_DOMAIN_ID");
        command
    }
}

impl Drop for Netns {
    fn drop(&mut self) {
        let _ = Command::new("ip")
            .args(["netns", "del", &self.name])
            .status();
    }
}

fn serve(ns: &Netns, args: &[&str]) -> Child {
    ns.cbl(&[&["sim", "serve"], args].concat())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

fn finish(child: Child) -> Output {
    child.wait_with_output().unwrap()
}

/// `cbl fly FLY_ARGS` in the namespace against the running `server`; both must end well (fly
/// 0 or 3, serve 0). (fly's output, serve's output).
fn fly_served(ns: &Netns, server: Child, fly_args: &[&str]) -> (Output, Output) {
    let fly = ns.cbl(&[&["fly"], fly_args].concat()).output().unwrap();
    let served = finish(server);
    assert!(
        fly.status.code().is_some_and(|c| c == 0 || c == 3),
        "fly: {}",
        stderr(&fly)
    );
    assert!(served.status.success(), "serve: {}", stderr(&served));
    (fly, served)
}

#[test]
fn a_raw_served_camera_is_on_image_raw_and_flown_there() {
    // `--raw` alone: sensor_msgs/msg/Image on /camera/image_raw (it was published under the
    // compressed topic's name).
    let Some(ns) = Netns::new() else { return };
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("raw.mcap");
    let server = serve(&ns, &["--raw", "--duration", "10"]);
    let (fly, served) = fly_served(
        &ns,
        server,
        &[
            "--source",
            "ros2:/camera/image_raw",
            "--duration",
            "3",
            "-o",
            out.to_str().unwrap(),
            "--json",
        ],
    );
    assert!(
        stderr(&served).contains("on /camera/image_raw (domain"),
        "{}",
        stderr(&served)
    );
    let summary: serde_json::Value = serde_json::from_slice(&fly.stdout).unwrap();
    assert!(summary["processed"].as_u64().unwrap() > 10, "{summary}");
}

#[test]
fn a_live_flight_over_ros2_against_the_served_simulator_is_recorded_and_analysed() {
    let Some(ns) = Netns::new() else { return };
    let dir = tempfile::tempdir().unwrap();
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let tuned = root.join("samples/configs/tuned.toml");
    let out = dir.path().join("live.mcap");
    let server = serve(&ns, &["--corridor", "3", "--duration", "60"]);
    let (fly, served) = fly_served(
        &ns,
        server,
        &[
            "--source",
            "ros2:/camera/image_raw/compressed",
            "--config",
            tuned.to_str().unwrap(),
            "--duration",
            "60",
            "-o",
            out.to_str().unwrap(),
            "--json",
        ],
    );
    let summary: serde_json::Value = serde_json::from_slice(&fly.stdout).unwrap();
    assert_eq!(
        summary["ending"],
        "reached the end of the corridor",
        "{summary}\nfly: {}\nserve: {}{}",
        stderr(&fly),
        stdout(&served),
        stderr(&served)
    );
    assert!(summary["processed"].as_u64().unwrap() > 20, "{summary}");
    // The recording is a flight like any other: analysed with its truth, replayed.
    let analyze = crate::cbl(["analyze", out.to_str().unwrap(), "--json"]);
    assert!(analyze.status.success(), "{}", stderr(&analyze));
    let v: serde_json::Value = serde_json::from_slice(&analyze.stdout).unwrap();
    let flight = &v["flights"][0];
    assert!(
        flight["near_cbl_truth"].is_object(),
        "truth recorded: {flight}"
    );
    let info = crate::cbl(["info", out.to_str().unwrap(), "--json"]);
    let v: serde_json::Value = serde_json::from_slice(&info.stdout).unwrap();
    let record = &v[0]["metadata"]["cbl.flight"];
    assert_eq!(record["source"], "ros2");
    assert_eq!(record["ros2_topic"], "/camera/image_raw/compressed");
    assert_eq!(record["ros2_type"], "sensor_msgs/msg/CompressedImage");
    assert_eq!(record["time_mode"], "measured");
    let replayed = dir.path().join("replayed.mcap");
    let replay = crate::cbl([
        "replay",
        out.to_str().unwrap(),
        "--angle-model",
        root.join("samples/models/angle_v2.onnx").to_str().unwrap(),
        "--distance-model",
        root.join("samples/models/distance_v2.onnx")
            .to_str()
            .unwrap(),
        "-o",
        replayed.to_str().unwrap(),
    ]);
    assert!(replay.status.success(), "{}", stderr(&replay));
    // Shown in Rerun and in the report like any other, the report saying where it came from.
    let rrd = dir.path().join("live.rrd");
    let rerun = crate::cbl([
        "rerun",
        out.to_str().unwrap(),
        "--save",
        rrd.to_str().unwrap(),
    ]);
    assert!(rerun.status.success() && rrd.exists(), "{}", stderr(&rerun));
    let html = dir.path().join("live.html");
    let report = crate::cbl([
        "report",
        out.to_str().unwrap(),
        "-o",
        html.to_str().unwrap(),
    ]);
    assert!(report.status.success(), "{}", stderr(&report));
    let page = std::fs::read_to_string(&html).unwrap();
    assert!(
        page.contains("Live flight over ROS 2: camera <code>/camera/image_raw/compressed</code>"),
        "the report names the live source"
    );
}

#[test]
fn no_camera_on_the_wire_is_one_line_and_no_file() {
    let Some(ns) = Netns::new() else { return };
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("none.mcap");
    let fly = ns
        .cbl(&[
            "fly",
            "--source",
            "ros2:/camera/image_raw/compressed",
            "--wait",
            "1",
            "-o",
            out.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert_eq!(fly.status.code(), Some(1), "{}", stderr(&fly));
    let err = stderr(&fly);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(
        err.contains("no frame on /camera/image_raw/compressed"),
        "{err}"
    );
    assert!(!out.exists() && std::fs::read_dir(dir.path()).unwrap().next().is_none());
}

#[test]
fn an_interrupted_live_flight_lands_the_vehicle_and_keeps_a_clean_file() {
    let Some(ns) = Netns::new() else { return };
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("interrupted.mcap");
    let server = serve(&ns, &["--corridor", "3", "--duration", "60"]);
    let fly = ns
        .cbl(&[
            "fly",
            "--source",
            "ros2:/camera/image_raw/compressed",
            "--duration",
            "60",
            "-o",
            out.to_str().unwrap(),
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // `ip netns exec` execs cbl: the child's pid is cbl's. Interrupt once frames flow.
    std::thread::sleep(std::time::Duration::from_secs(5));
    // SAFETY: sending a signal to our own child.
    unsafe { libc::kill(fly.id() as i32, libc::SIGINT) };
    let flown = finish(fly);
    let served = finish(server);
    assert!(
        flown.status.code().is_some_and(|c| c == 0 || c == 3),
        "{}",
        stderr(&flown)
    );
    assert!(
        stderr(&flown).contains("land sent to the vehicle"),
        "{}",
        stderr(&flown)
    );
    assert!(
        stdout(&served).contains("landed"),
        "serve: {}{}",
        stdout(&served),
        stderr(&served)
    );
    let info = crate::cbl(["info", out.to_str().unwrap(), "--json"]);
    assert_eq!(
        info.status.code(),
        Some(0),
        "a complete file: {}",
        stderr(&info)
    );
}

/// The number before `what` in a line such as `663 frames, 144 commands taken`.
fn count_before(text: &str, what: &str) -> Option<u64> {
    let at = text.find(what)?;
    text[..at].split_whitespace().last()?.parse().ok()
}

#[test]
fn a_shadow_flight_publishes_nothing_records_what_flew_and_compares_with_it() {
    let Some(ns) = Netns::new() else { return };
    let dir = tempfile::tempdir().unwrap();
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let tuned = root.join("samples/configs/tuned.toml");
    let flown = dir.path().join("flown.mcap");
    let shadowed = dir.path().join("shadow.mcap");
    let server = serve(&ns, &["--corridor", "3", "--duration", "60"]);
    let fly = |out: &Path, extra: &[&str]| {
        ns.cbl(
            &[
                &[
                    "fly",
                    "--source",
                    "ros2:/camera/image_raw/compressed",
                    "--config",
                    tuned.to_str().unwrap(),
                    "--duration",
                    "60",
                    "-o",
                    out.to_str().unwrap(),
                    "--json",
                ],
                extra,
            ]
            .concat(),
        )
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
    };
    // The shadow runs the same models and configuration as the navigator that flies.
    let shadow = fly(&shadowed, &["--shadow", "--engine", "onnxruntime"]);
    let pilot = fly(&flown, &["--engine", "onnxruntime"]);
    let (pilot, shadow, served) = (finish(pilot), finish(shadow), finish(server));
    let context = format!(
        "pilot: {}\nshadow: {}\nserve: {}{}",
        stderr(&pilot),
        stderr(&shadow),
        stdout(&served),
        stderr(&served)
    );
    assert!(
        pilot.status.code().is_some_and(|c| c == 0 || c == 3),
        "{context}"
    );
    assert!(
        shadow.status.code().is_some_and(|c| c == 0 || c == 3),
        "{context}"
    );
    let pilot_summary: serde_json::Value = serde_json::from_slice(&pilot.stdout).unwrap();
    let summary: serde_json::Value = serde_json::from_slice(&shadow.stdout).unwrap();
    assert_eq!(
        pilot_summary["ending"], "reached the end of the corridor",
        "{context}"
    );
    // The shadow ends with the vehicle, and saw what it flew.
    assert_eq!(
        summary["ending"], "reached the end of the corridor",
        "{summary}"
    );
    assert_eq!(summary["shadow"], true);
    let processed = pilot_summary["processed"].as_u64().unwrap();
    let seen = summary["flown_commands"].as_u64().unwrap();
    assert!(
        seen + 5 >= processed && seen <= processed + 2,
        "the shadow saw {seen} of the {processed} commands sent\n{context}"
    );
    // Nothing was published by the shadow: the vehicle took the pilot's commands only.
    let taken = count_before(&stdout(&served), "commands taken").unwrap();
    assert!(
        taken <= processed + 2,
        "{taken} commands taken, {processed} sent by the pilot\n{context}"
    );
    let info = crate::cbl(["info", shadowed.to_str().unwrap(), "--json"]);
    let v: serde_json::Value = serde_json::from_slice(&info.stdout).unwrap();
    assert_eq!(v[0]["metadata"]["cbl.flight"]["ros2_shadow"], "true", "{v}");
    // compare of the shadow alone: what flew (A) against what the shadow decided (B). Same
    // models, same configuration, same frames: they agree on nearly every frame (not all: two
    // live pilots sharing two cores with the simulator each skip frames while busy, so their
    // controllers' timers and dwell see different frame sequences; both run ONNX Runtime, the
    // faster engine here, so that fewer frames are skipped while the other tests load the
    // machine). Measured under the whole suite's load: 0.94–0.96 (alone: 0.97).
    let compare = crate::cbl(["compare", shadowed.to_str().unwrap(), "--json"]);
    assert!(compare.status.success(), "{}", stderr(&compare));
    let c: serde_json::Value = serde_json::from_slice(&compare.stdout).unwrap();
    let paired = c["shadow"]["paired"].as_u64().unwrap();
    // At most 2 % unpaired (measured under the whole suite's load, with the pilot also
    // publishing its state: 918 of 929).
    assert!(
        paired * 100 >= processed * 98,
        "{paired} paired of {processed}: {c}"
    );
    let agreement = c["command_agreement"].as_f64().unwrap();
    assert!(agreement >= 0.9, "agreement {agreement}: {c}");
    // A shadow is a flight like any other for the rest of the toolkit.
    let analyze = crate::cbl(["analyze", shadowed.to_str().unwrap(), "--json"]);
    assert!(analyze.status.success(), "{}", stderr(&analyze));
    // Its replay keeps what flew, so the replay compares with it too: every flown command,
    // each at its recorded time.
    let replayed = dir.path().join("shadow.replay.mcap");
    let replay = crate::cbl([
        "replay",
        shadowed.to_str().unwrap(),
        "--reuse-estimates",
        "-o",
        replayed.to_str().unwrap(),
    ]);
    assert!(replay.status.success(), "{}", stderr(&replay));
    let flown_in = |path: &Path| -> Vec<(u64, Vec<u8>)> {
        let log = flightlog::FlightLog::open(path).unwrap();
        log.decoded(Some(&[flightlog::messages::TOPIC_FLOWN_COMMAND]))
            .unwrap()
            .map(|m| {
                let m = m.unwrap();
                (m.raw.log_time_ns, m.raw.data.to_vec())
            })
            .collect()
    };
    assert_eq!(flown_in(&shadowed).len() as u64, seen);
    assert_eq!(flown_in(&replayed), flown_in(&shadowed));
    let compare = crate::cbl(["compare", replayed.to_str().unwrap(), "--json"]);
    assert!(compare.status.success(), "{}", stderr(&compare));
    // And not a shadow, compare alone says so in one line.
    let alone = crate::cbl(["compare", flown.to_str().unwrap()]);
    assert_eq!(alone.status.code(), Some(1));
    assert!(
        stderr(&alone).contains("not a shadow flight"),
        "{}",
        stderr(&alone)
    );
}

#[test]
fn a_publisher_this_subscription_does_not_take_is_named_not_silently_missed() {
    let Some(ns) = Netns::new() else { return };
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("none.mcap");
    // The served camera is best effort (rmw's sensor data); frames taken reliable only.
    let server = serve(&ns, &["--corridor", "3", "--duration", "8"]);
    let fly = ns
        .cbl(&[
            "fly",
            "--source",
            "ros2:/camera/image_raw/compressed",
            "--qos",
            "reliable",
            "--wait",
            "4",
            "-o",
            out.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    let _ = finish(server);
    assert_eq!(fly.status.code(), Some(1), "{}", stderr(&fly));
    let err = stderr(&fly);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(
        err.contains("offers best effort") && err.contains("--qos best_effort"),
        "{err}"
    );
    assert!(!out.exists());
    // Raw frames on the topic a compressed camera is expected on: the type is named.
    let server = serve(
        &ns,
        &[
            "--corridor",
            "3",
            "--duration",
            "8",
            "--raw",
            "--topic",
            "/camera/image",
        ],
    );
    let fly = ns
        .cbl(&[
            "fly",
            "--source",
            "ros2:/camera/image",
            "--camera-type",
            "compressed",
            "--wait",
            "4",
            "-o",
            out.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    let _ = finish(server);
    assert_eq!(fly.status.code(), Some(1), "{}", stderr(&fly));
    let err = stderr(&fly);
    assert!(
        err.contains("sends sensor_msgs::msg::dds_::Image_") && err.contains("--camera-type"),
        "{err}"
    );
}

/// `cbl sim serve --vehicle X` is that driver on the wire and `cbl fly --vehicle X` flies it:
/// the driver's camera, commands in its units, land (and take-off) through its services with
/// the Fast DDS mapping (`--rmw` default), a land confirmed and the served vehicle landed.
#[test]
fn each_driver_profile_flies_the_simulator_served_as_that_driver() {
    let Some(ns) = Netns::new() else { return };
    let dir = tempfile::tempdir().unwrap();
    // (vehicle, fly's arguments, the requests served in order, serve's arguments)
    type Case<'a> = (&'a str, &'a [&'a str], &'a [&'a str], &'a [&'a str]);
    let cases: [Case; 3] = [
        (
            "tello",
            &["--source", "ros2", "--takeoff"],
            &["tello_action: \"takeoff\"", "tello_action: \"land\""],
            &[],
        ),
        (
            "mavros",
            &[
                "--source",
                "ros2:/camera/image_raw/compressed",
                "--max-speed",
                "0.5",
            ],
            &["cmd/land"],
            &["--max-speed", "0.5"],
        ),
        (
            "crazyflie",
            &["--source", "ros2:/camera/image_raw/compressed", "--takeoff"],
            &["takeoff", "notify_setpoints_stop", "land"],
            &[],
        ),
    ];
    for (vehicle, fly_args, requests, serve_args) in cases {
        let out = dir.path().join(format!("{vehicle}.mcap"));
        let server = serve(
            &ns,
            &[
                &[
                    "--corridor",
                    "3",
                    "--duration",
                    "30",
                    "--json",
                    "--vehicle",
                    vehicle,
                ],
                serve_args,
            ]
            .concat(),
        );
        let fly = ns
            .cbl(
                &[
                    &[
                        "fly",
                        "--vehicle",
                        vehicle,
                        "--duration",
                        "4",
                        "-o",
                        out.to_str().unwrap(),
                        "--json",
                    ],
                    fly_args,
                ]
                .concat(),
            )
            .output()
            .unwrap();
        let served = finish(server);
        assert_eq!(
            fly.status.code(),
            Some(0),
            "{vehicle}: fly: {}",
            stderr(&fly)
        );
        assert!(
            served.status.success(),
            "{vehicle}: serve: {}",
            stderr(&served)
        );
        let summary: serde_json::Value = serde_json::from_slice(&fly.stdout).unwrap();
        let report: serde_json::Value = serde_json::from_slice(&served.stdout).unwrap();
        assert!(
            summary["land_not_confirmed"].is_null(),
            "{vehicle}: {summary}"
        );
        assert_eq!(report["ending"], "landed", "{vehicle}: {report}");
        let taken: Vec<&str> = report["requests"]
            .as_array()
            .unwrap()
            .iter()
            .map(|r| r.as_str().unwrap())
            .collect();
        assert_eq!(taken, requests.to_vec(), "{vehicle}: {report}");
        // Every decision reached the served vehicle (and the hover and land after them).
        assert!(
            report["commands"].as_u64().unwrap() >= summary["processed"].as_u64().unwrap(),
            "{vehicle}: {report} {summary}"
        );
        assert!(
            summary["processed"].as_u64().unwrap() > 20,
            "{vehicle}: {summary}"
        );
    }
}
