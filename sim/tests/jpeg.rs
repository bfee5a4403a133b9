//! The JPEG encoders of simulated frames: their bytes are part of every simulated flight, so
//! a re-fly must get them again — on this machine, on a CPU without SIMD, and after a
//! dependency update (which would fail the pinned hashes below and need a new encoder name).

use std::process::Command;

use sim::{Camera, CorridorFamily, JpegEncoder, Pose, Renderer};

/// FNV-1a, 64 bits.
fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    })
}

/// Frames of several corridors, sizes (odd ones too) and poses.
fn frames() -> Vec<image::RgbImage> {
    let mut frames = Vec::new();
    for (k, (w, h)) in [(320u32, 180u32), (64, 37), (17, 9), (640, 360)]
        .into_iter()
        .enumerate()
    {
        let camera = Camera {
            width: w,
            height: h,
            ..Camera::default()
        };
        let corridor = CorridorFamily { seed: k as u64 }.corridor(k as u32 * 3);
        let pose = Pose {
            x_m: 1.5 + k as f64,
            y_m: 0.2 - 0.15 * k as f64,
            yaw_rad: 0.1 * k as f64 - 0.12,
        };
        frames.push(Renderer::new(&corridor).render(&camera, &pose, k as u64));
    }
    frames
}

/// The hash of every frame at qualities 50, 90 and 100 with `encoder`.
fn hashes(encoder: JpegEncoder) -> Vec<u64> {
    frames()
        .iter()
        .flat_map(|f| [50, 90, 100].map(|q| fnv1a(&encoder.encode(f, q).unwrap())))
        .collect()
}

/// Run by the test below in a child process with libjpeg-turbo's SIMD code switched off.
#[test]
fn child_prints_the_libjpeg_turbo_hashes() {
    if std::env::var_os("CBL_JPEG_CHILD").is_some() {
        println!("HASHES {:?}", hashes(JpegEncoder::LibjpegTurbo));
    }
}

#[test]
fn libjpeg_turbo_gives_the_same_bytes_with_and_without_its_simd_code() {
    let here = hashes(JpegEncoder::LibjpegTurbo);
    let child = Command::new(std::env::current_exe().unwrap())
        .args([
            "--exact",
            "child_prints_the_libjpeg_turbo_hashes",
            "--nocapture",
        ])
        .env("CBL_JPEG_CHILD", "1")
        .env("JSIMD_FORCENONE", "1")
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&child.stdout);
    let line = stdout
        .lines()
        .find_map(|l| l.strip_prefix("HASHES "))
        .unwrap_or_else(|| panic!("no hashes from the child: {stdout}"));
    assert_eq!(line, format!("{here:?}"));
}

/// Both encoders are pinned: a frame's bytes may not change under an existing name.
#[test]
fn each_encoder_makes_the_bytes_it_made_when_it_was_named() {
    let first = |encoder| hashes(encoder)[..3].to_vec();
    assert_eq!(
        first(JpegEncoder::Image),
        [IMAGE_320X180_Q50, IMAGE_320X180_Q90, IMAGE_320X180_Q100]
    );
    assert_eq!(
        first(JpegEncoder::LibjpegTurbo),
        [TURBO_320X180_Q50, TURBO_320X180_Q90, TURBO_320X180_Q100]
    );
}

const IMAGE_320X180_Q50: u64 = 0x9aa9f9bc71b4fcfe;
const IMAGE_320X180_Q90: u64 = 0x32a172d81adc2846;
const IMAGE_320X180_Q100: u64 = 0x145cc00114cfb595;
const TURBO_320X180_Q50: u64 = 0x1474111810efc56d;
const TURBO_320X180_Q90: u64 = 0x342f30abd099b725;
const TURBO_320X180_Q100: u64 = 0x02f182a491efcb37;

/// Both decode (with the pilot's decoder) to the frame within the loss of their quality, and
/// name themselves.
#[test]
fn both_decode_close_to_the_frame_and_round_trip_their_names() {
    for encoder in JpegEncoder::ALL {
        assert_eq!(JpegEncoder::from_name(encoder.name()), Some(encoder));
        for frame in frames() {
            let jpeg = encoder.encode(&frame, 90).unwrap();
            let back = image::load_from_memory_with_format(&jpeg, image::ImageFormat::Jpeg)
                .unwrap()
                .to_rgb8();
            assert_eq!(back.dimensions(), frame.dimensions());
            let se: f64 = frame
                .as_raw()
                .iter()
                .zip(back.as_raw())
                .map(|(a, b)| (f64::from(*a) - f64::from(*b)).powi(2))
                .sum();
            let psnr = 10.0 * (255f64.powi(2) / (se / frame.as_raw().len() as f64)).log10();
            assert!(psnr > 32.0, "{encoder}: PSNR {psnr:.1} dB");
        }
    }
    assert_eq!(JpegEncoder::from_name("jpeg"), None);
    assert_eq!(JpegEncoder::default(), JpegEncoder::LibjpegTurbo);
}
