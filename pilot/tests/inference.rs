//! The pilot with real ONNX models on both engines, the exact engine and the ONNX Runtime
//! library from PyPI (`.ort/`, set up by scripts/setup.sh): loading checks, numerics,
//! determinism, batching, preprocessing against NumPy, the distance-model gating, and the two
//! engines against each other on the sample models.

use std::f64::consts::FRAC_PI_2;
use std::path::{Path, PathBuf};

use flightlog::messages::Action;
use pilot::{ControllerConfig, Engine, EngineKind, FrameData, Model, Pilot, Preprocessing, Role};
use sim::{Camera, CorridorFamily, Pose, Renderer};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

/// Both engines (ONNX Runtime from .ort/, scripts/setup.sh).
fn engines() -> [Engine; 2] {
    [
        Engine::Exact,
        Engine::open(EngineKind::OnnxRuntime)
            .expect("ONNX Runtime in .ort/ (run scripts/setup.sh)"),
    ]
}

/// The pilot with the tiny angle and distance models, on the exact engine.
fn tiny_pilot(config: ControllerConfig) -> Pilot {
    let (angle, distance) = (fixture("angle_tiny.onnx"), fixture("distance_tiny.onnx"));
    Pilot::load(Engine::Exact, &angle, Some(&distance), config).unwrap()
}

fn frames(n: usize) -> Vec<image::RgbImage> {
    let family = CorridorFamily { seed: 1 };
    (0..n)
        .map(|k| {
            let corridor = family.corridor(k as u32 % 4);
            let pose = Pose {
                x_m: 1.0 + k as f64 * 0.3,
                y_m: (k as f64 * 0.37).sin() * 0.5,
                yaw_rad: (k as f64 * 0.21).cos() * 0.2,
            };
            Renderer::new(&corridor).render(&Camera::default(), &pose, k as u64)
        })
        .collect()
}

/// Channel means of the normalised tensor (B, G, R planes), in f64.
fn plane_means(tensor: &[f32]) -> [f64; 3] {
    let n = tensor.len() / 3;
    let mut means = [0.0; 3];
    for (c, mean) in means.iter_mut().enumerate() {
        *mean = tensor[c * n..(c + 1) * n]
            .iter()
            .map(|&v| f64::from(v))
            .sum::<f64>()
            / n as f64;
    }
    means
}

#[test]
fn models_compute_what_they_were_built_to() {
    for engine in engines() {
        models_compute_what_they_were_built_to_on(engine);
    }
}

fn models_compute_what_they_were_built_to_on(engine: Engine) {
    let mut angle = Model::load(engine, &fixture("angle_tiny.onnx"), Role::Angle).unwrap();
    let mut distance = Model::load(engine, &fixture("distance_tiny.onnx"), Role::Distance).unwrap();
    let p = Preprocessing::default();
    for frame in frames(4) {
        let tensor = p.tensor(&frame);
        let [b, g, r] = plane_means(&tensor);
        let a = angle.run(&tensor, 1).unwrap()[0].angle_rad.unwrap();
        let d = distance.run(&tensor, 1).unwrap()[0].distance.unwrap();
        assert!(
            (f64::from(a) - (FRAC_PI_2 + 0.3 * (b - r))).abs() < 1e-5,
            "{a}"
        );
        assert!((f64::from(d) - (0.5 + 0.1 * (g - b))).abs() < 1e-5, "{d}");
    }
    let info = angle.info();
    assert_eq!(info.input_shape_text(), "Nx3x180x320");
    assert_eq!(info.version, "tiny-1");
    assert_eq!(
        info.sha256,
        flightlog::sha256_file(&fixture("angle_tiny.onnx")).unwrap()
    );
}

#[test]
fn bad_models_are_refused_at_load_time() {
    for engine in engines() {
        bad_models_are_refused_at_load_time_on(engine);
    }
}

fn bad_models_are_refused_at_load_time_on(rt: Engine) {
    let err = |name: &str, role| {
        Model::load(rt, &fixture(name), role)
            .unwrap_err()
            .to_string()
    };
    let e = err("wrong_input.onnx", Role::Angle);
    assert!(
        e.contains("wrong_input.onnx") && e.contains("1x3x64x64"),
        "{e}"
    );
    let e = err("wrong_output.onnx", Role::Angle);
    assert!(
        e.contains("Nx4") && e.contains("one value per frame"),
        "{e}"
    );
    let e = err("angle_tiny.onnx", Role::Distance);
    assert!(
        e.contains("target=angle") && e.contains("distance model"),
        "{e}"
    );
    let e = err("angle_tiny.onnx", Role::Both);
    assert!(e.contains("target=angle"), "{e}");
    let e = err("pattern.png", Role::Angle);
    assert!(
        e.contains("pattern.png") && e.contains("cannot load"),
        "{e}"
    );
    let e = err("missing.onnx", Role::Angle);
    assert!(e.contains("missing.onnx"), "{e}");
    // Without metadata the paper's preprocessing applies.
    let plain = Model::load(rt, &fixture("no_metadata.onnx"), Role::Angle).unwrap();
    assert_eq!(plain.info().preprocessing, Preprocessing::default());
}

#[test]
fn same_frames_twice_give_the_same_bits_and_batches_match_singles() {
    let frames = frames(6);
    let run = || {
        let mut pilot = tiny_pilot(ControllerConfig::default());
        pilot.estimate_batch(&frames).unwrap()
    };
    let (a, b) = (run(), run());
    let bits = |p: &[pilot::Prediction]| {
        p.iter()
            .map(|p| {
                (
                    p.angle_rad.unwrap().to_bits(),
                    p.distance.unwrap().to_bits(),
                )
            })
            .collect::<Vec<_>>()
    };
    assert_eq!(bits(&a), bits(&b));
    for engine in engines() {
        let mut single = Model::load(engine, &fixture("angle_tiny.onnx"), Role::Angle).unwrap();
        for (frame, batched) in frames.iter().zip(&a) {
            let one = single
                .run(&Preprocessing::default().tensor(frame), 1)
                .unwrap()[0];
            let (x, y) = (one.angle_rad.unwrap(), batched.angle_rad.unwrap());
            match engine {
                // The exact engine runs a batch one frame at a time: the same bits.
                Engine::Exact => assert_eq!(x.to_bits(), y.to_bits()),
                // ONNX Runtime sums the 57 600 values of the global pooling in float32 (the exact
                // engine in float64): they agree to ~1e-6.
                Engine::OnnxRuntime(_) => assert!((x - y).abs() < 1e-5, "{x} {y}"),
            }
        }
    }
}

#[test]
fn combined_model_equals_the_two_models() {
    let frames = frames(3);
    let mut two = tiny_pilot(ControllerConfig::default());
    let mut one = Pilot::load(
        Engine::Exact,
        &fixture("combined_tiny.onnx"),
        None,
        ControllerConfig::default(),
    )
    .unwrap();
    assert_eq!(one.models().len(), 1);
    let (a, b) = (
        two.estimate_batch(&frames).unwrap(),
        one.estimate_batch(&frames).unwrap(),
    );
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(
            x.angle_rad.unwrap().to_bits(),
            y.angle_rad.unwrap().to_bits()
        );
        assert_eq!(x.distance.unwrap().to_bits(), y.distance.unwrap().to_bits());
    }
}

#[test]
fn preprocessing_matches_numpy() {
    let image = image::open(fixture("pattern.png")).unwrap().to_rgb8();
    let p = Preprocessing {
        width: 32,
        height: 18,
        ..Preprocessing::default()
    };
    let ours = p.tensor(&image);
    let bytes = std::fs::read(fixture("pattern_32x18.f32")).unwrap();
    let numpy: Vec<f32> = bytes
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect();
    assert_eq!(ours.len(), numpy.len());
    let worst = ours
        .iter()
        .zip(&numpy)
        .map(|(a, b)| (a - b).abs())
        .fold(0f32, f32::max);
    assert!(worst <= 1e-6, "max abs difference {worst}");
}

#[test]
fn pilot_step_gates_the_distance_model_and_decides() {
    let mut pilot = tiny_pilot(ControllerConfig::default());
    let frame = &frames(1)[0];
    let jpeg = {
        let mut out = std::io::Cursor::new(Vec::new());
        frame.write_to(&mut out, image::ImageFormat::Jpeg).unwrap();
        out.into_inner()
    };
    let step = pilot.step(FrameData::Encoded(&jpeg, "frame 0"), 0).unwrap();
    // The tiny angle model stays within a few degrees of 90° on corridor frames.
    let centred = (step.angle_rad - FRAC_PI_2).abs() <= 5f64.to_radians();
    assert_eq!(step.distance.is_some(), centred);
    assert!(step.measured.decode_ns > 0 && step.measured.angle_ns > 0);
    assert_eq!(step.measured.distance_ns.is_some(), centred);
    if centred {
        assert!(matches!(
            step.decision.action,
            Action::Forward | Action::YawLeft | Action::YawRight
        ));
    }
    let strict = ControllerConfig {
        delta_theta_deg: 0.0,
        ..ControllerConfig::default()
    };
    let mut never = tiny_pilot(strict);
    let step = never.step(FrameData::Rgb(frame), 0).unwrap();
    assert_eq!(
        step.distance, None,
        "not centred: the distance model does not run"
    );
    assert!(matches!(
        step.decision.action,
        Action::RollLeft | Action::RollRight
    ));
    let always = ControllerConfig {
        always_run_distance: true,
        delta_theta_deg: 0.0,
        ..ControllerConfig::default()
    };
    let mut both = tiny_pilot(always);
    assert!(
        both.step(FrameData::Rgb(frame), 0)
            .unwrap()
            .distance
            .is_some()
    );
    let garbage = pilot
        .step(FrameData::Encoded(b"GIF89a not really", "frame 9"), 1)
        .unwrap_err();
    assert!(garbage.to_string().starts_with("frame 9:"), "{garbage}");
}

/// `step` of a frame and `step_prepared` of the same frame prepared on another thread agree
/// bit for bit, with the distance model's input shared with the angle model's and with a
/// distance model of its own preprocessing (a copy of the fixture whose mean differs: the
/// metadata value is edited in place, same length, so the protobuf stays valid).
#[test]
fn a_frame_prepared_ahead_gives_the_step_bit_for_bit() {
    let dir = tempfile::tempdir().unwrap();
    let bytes = std::fs::read(fixture("distance_tiny.onnx")).unwrap();
    // The blue mean: the tiny distance model weighs blue and green, not red.
    let mean = b"0.406,0.456,0.485";
    let at = bytes
        .windows(mean.len())
        .position(|w| w == mean)
        .expect("the fixture's mean");
    let mut own = bytes.clone();
    own[at..at + mean.len()].copy_from_slice(b"0.206,0.456,0.485");
    let own_distance = dir.path().join("distance_own_mean.onnx");
    std::fs::write(&own_distance, own).unwrap();
    let always = ControllerConfig {
        always_run_distance: true,
        ..ControllerConfig::default()
    };
    let angle = fixture("angle_tiny.onnx");
    let mut per_model = Vec::new();
    let cases = engines().into_iter().flat_map(|e| {
        [
            (e, fixture("distance_tiny.onnx")),
            (e, own_distance.clone()),
        ]
    });
    for (engine, distance) in cases {
        let mut inline = Pilot::load(engine, &angle, Some(&distance), always.clone()).unwrap();
        let mut ahead = Pilot::load(engine, &angle, Some(&distance), always.clone()).unwrap();
        let preparer = ahead.preparer();
        let jpegs: Vec<Vec<u8>> = frames(6)
            .iter()
            .map(|f| {
                let mut out = std::io::Cursor::new(Vec::new());
                f.write_to(&mut out, image::ImageFormat::Jpeg).unwrap();
                out.into_inner()
            })
            .collect();
        let prepared = std::thread::scope(|s| {
            s.spawn(|| {
                jpegs
                    .iter()
                    .map(|j| preparer.prepare(FrameData::Encoded(j, "f")).unwrap())
                    .collect::<Vec<_>>()
            })
            .join()
            .unwrap()
        });
        let mut distances = Vec::new();
        for (k, (jpeg, frame)) in jpegs.iter().zip(&prepared).enumerate() {
            let t = k as u64 * 33_333_333;
            let a = inline.step(FrameData::Encoded(jpeg, "f"), t).unwrap();
            let b = ahead.step_prepared(frame, t).unwrap();
            assert_eq!(a.angle_rad.to_bits(), b.angle_rad.to_bits());
            assert_eq!(a.distance.map(f64::to_bits), b.distance.map(f64::to_bits));
            assert_eq!(a.decision, b.decision);
            distances.push(a.distance.unwrap());
        }
        per_model.push(distances);
    }
    assert_ne!(
        per_model[0], per_model[1],
        "the edited mean reaches the distance model"
    );
    assert_ne!(per_model[2], per_model[3]);
    let garbage = tiny_pilot(ControllerConfig::default())
        .preparer()
        .prepare(FrameData::Encoded(b"GIF89a not really", "frame 9"))
        .unwrap_err();
    assert!(garbage.to_string().starts_with("frame 9:"), "{garbage}");
}

/// The exact engine computes what ONNX Runtime computes on the sample models, to within the
/// float32 rounding of another summation order (measured: a few ULP), and far inside the
/// tolerance replays compare estimates of two platforms with.
#[test]
fn the_exact_engine_agrees_with_onnx_runtime_on_the_sample_models() {
    let samples = Path::new(env!("CARGO_MANIFEST_DIR")).join("../samples/models");
    let frames = frames(8);
    let [exact, ort] = engines();
    let mut worst = 0f64;
    for (name, role) in [
        ("angle_v1.onnx", Role::Angle),
        ("angle_v2.onnx", Role::Angle),
        ("distance_v2.onnx", Role::Distance),
    ] {
        let mut a = Model::load(exact, &samples.join(name), role).unwrap();
        let mut b = Model::load(ort, &samples.join(name), role).unwrap();
        let p = a.info().preprocessing.clone();
        for frame in &frames {
            let tensor = p.tensor(frame);
            let (x, y) = (a.run(&tensor, 1).unwrap()[0], b.run(&tensor, 1).unwrap()[0]);
            let value = |p: pilot::Prediction| p.angle_rad.or(p.distance).unwrap();
            let diff = f64::from((value(x) - value(y)).abs());
            worst = worst.max(diff);
            assert!(diff < 1e-5, "{name}: exact {:?}, onnxruntime {:?}", x, y);
        }
    }
    eprintln!("largest |exact − onnxruntime| on the sample models: {worst:.2e}");
}

/// Mirror averaging (`[estimates] mirror_average`): on both engines, each estimate is the mean
/// of the plain pilot's on the frame and on the frame mirrored left-right, mapped back
/// (θ → π − θ, d → 1 − d), and the plain outputs are those of the pilot without it.
#[test]
fn mirror_averaging_is_the_mean_of_the_frame_and_its_mirror() {
    let models = Path::new(env!("CARGO_MANIFEST_DIR")).join("../samples/models");
    let (angle, distance) = (
        models.join("angle_v2.onnx"),
        models.join("distance_v2.onnx"),
    );
    let always = ControllerConfig {
        always_run_distance: true,
        ..ControllerConfig::default()
    };
    let mirrored_config = ControllerConfig {
        estimates: pilot::Estimates {
            mirror_average: true,
        },
        ..always.clone()
    };
    assert!(mirrored_config.to_toml().contains("mirror_average = true"));
    assert!(
        !always.to_toml().contains("estimates"),
        "the default is not written: older flights' records stay as they were"
    );
    for engine in engines() {
        let mut plain = Pilot::load(engine, &angle, Some(&distance), always.clone()).unwrap();
        let mut averaged =
            Pilot::load(engine, &angle, Some(&distance), mirrored_config.clone()).unwrap();
        let mut differs = 0;
        for frame in frames(4) {
            let mirror = image::imageops::flip_horizontal(&frame);
            let a = plain.step(FrameData::Rgb(&frame), 0).unwrap();
            let m = plain.step(FrameData::Rgb(&mirror), 0).unwrap();
            let both = averaged.step(FrameData::Rgb(&frame), 0).unwrap();
            let expect_angle = ((a.angle_rad + (std::f64::consts::PI - m.angle_rad)) * 0.5) as f32;
            assert_eq!(both.angle_rad, f64::from(expect_angle), "{engine:?}");
            let (d, dm) = (a.distance.unwrap(), m.distance.unwrap());
            assert_eq!(
                both.distance,
                Some(f64::from(((d + (1.0 - dm)) * 0.5) as f32)),
                "{engine:?}"
            );
            differs += usize::from(both.angle_rad != a.angle_rad);
        }
        assert!(differs > 0, "averaging changed no estimate");
        // The batch path agrees with the step path (ONNX Runtime's float32 pooling differs in
        // the last bits between a batch and a single frame, as above).
        let batch = averaged.estimate_batch(&frames(4)).unwrap();
        for (frame, p) in frames(4).iter().zip(batch) {
            let s = averaged.step(FrameData::Rgb(frame), 0).unwrap();
            let x = f64::from(p.angle_rad.unwrap());
            match engine {
                Engine::Exact => assert_eq!(x, s.angle_rad),
                Engine::OnnxRuntime(_) => assert!((x - s.angle_rad).abs() < 1e-5),
            }
        }
    }
}
