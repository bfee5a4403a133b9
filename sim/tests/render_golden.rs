//! The renderer's pixels are part of every simulated flight: a re-fly of a recorded flight
//! renders its frames again and must get the same bytes. These hashes of raw frames (every
//! floor pattern, walls, doors, windows, the end wall, turned and offset poses, the sensor
//! noise) were taken from the renderer before it was made faster; any change to a pixel fails
//! here. `CBL_BLESS=1` prints the current hashes instead of checking them.

use sim::{Camera, CorridorFamily, Pose, Renderer};

/// FNV-1a, 64 bits: enough to tell frames apart, no dependency.
fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    })
}

fn cases() -> Vec<(u64, u32, Pose, u64)> {
    let mut cases = Vec::new();
    for (family, index) in [(0u64, 0u32), (0, 3), (0, 15), (1, 7), (2, 11), (5, 2)] {
        for (k, (x, y, yaw_deg)) in [
            (1.0, 0.0, 0.0),
            (6.5, 0.4, 12.0),
            (14.0, -0.6, -25.0),
            (0.2, 0.1, 80.0),
            (20.0, 0.0, 178.0),
        ]
        .into_iter()
        .enumerate()
        {
            let pose = Pose {
                x_m: x,
                y_m: y,
                yaw_rad: f64::to_radians(yaw_deg),
            };
            cases.push((family, index, pose, k as u64 * 7 + family));
        }
    }
    cases
}

const EXPECTED: [u64; 30] = [
    0xea0d75052457cc96,
    0x78e3d01c8050d221,
    0x68bf680ba06230e8,
    0x9a2478f2d54d9caa,
    0xdb6fda8b2389b466,
    0xb14461ff4754e330,
    0x41e80d0f351da21b,
    0x45c55408a023b045,
    0xcbe36dae3447eb2e,
    0xab4f6f54fec8dce2,
    0x18e1d6b86c440780,
    0x96c172d09345322f,
    0xa425531057619445,
    0xbb966b8f96dc9b2d,
    0x2814c63982c5d129,
    0x9dcd00095af02e6b,
    0xd2721d01387c55b2,
    0x4026ce8a3bad8775,
    0xe240f321b3c68182,
    0x291489310d7d78cf,
    0xdf6cb285cb58038d,
    0xf466d76973327f99,
    0xf4320841a94786e1,
    0x6ace3538b68b9f80,
    0x7bc2e7c3d70a11a7,
    0xd2ad0a045e3d20e7,
    0x583454dcb9297701,
    0xbd8bb0dfc3938a53,
    0xd5b17803cc309965,
    0xab1c704c6ba0d328,
];

#[test]
fn frames_are_the_same_bytes_as_before_the_renderer_was_made_faster() {
    let bless = std::env::var_os("CBL_BLESS").is_some();
    let mut got = Vec::new();
    for (family, index, pose, seed) in cases() {
        let corridor = CorridorFamily { seed: family }.corridor(index);
        for camera in [
            Camera::default(),
            Camera {
                width: 64,
                height: 37,
                hfov_rad: f64::to_radians(70.0),
                height_m: 1.3,
            },
        ] {
            let renderer = Renderer::new(&corridor);
            let frame = renderer.render(&camera, &pose, seed);
            got.push(fnv1a(frame.as_raw()));
            if !bless {
                let portable = renderer.render_portable(&camera, &pose, seed);
                assert!(
                    frame == portable,
                    "the instruction sets disagree on a frame"
                );
            }
        }
    }
    let got: Vec<u64> = got.chunks(2).map(|c| c[0] ^ c[1].rotate_left(1)).collect();
    if bless {
        println!("const EXPECTED: [u64; {}] = {got:#018x?};", got.len());
        return;
    }
    assert_eq!(got, EXPECTED);
}
