//! Procedurally generated corridors: geometry, materials, wall features and lighting.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// An sRGB colour, components in [0, 1].
pub type Color = [f32; 3];

/// How the floor is laid.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum FloorPattern {
    /// Two-colour checkerboard of square tiles.
    Checker {
        /// First colour.
        a: Color,
        /// Second colour.
        b: Color,
        /// Tile edge, metres.
        tile_m: f32,
    },
    /// One-colour square tiles with grout lines.
    Tiles {
        /// Tile colour.
        color: Color,
        /// Grout colour.
        grout: Color,
        /// Tile edge, metres.
        tile_m: f32,
    },
    /// Planks running along the corridor in alternating shades.
    Planks {
        /// First shade.
        a: Color,
        /// Second shade.
        b: Color,
        /// Plank width, metres.
        width_m: f32,
    },
}

/// Kinds of things on the side walls.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum FeatureKind {
    /// A door from the floor up.
    Door,
    /// A window, bright.
    Window,
    /// A pillar, full height, in another shade.
    Pillar,
    /// A notice board at eye height.
    NoticeBoard,
}

/// Which side wall.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Side {
    /// y = +width/2.
    Left,
    /// y = −width/2.
    Right,
}

/// A rectangle on a side wall.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WallFeature {
    /// What it is.
    pub kind: FeatureKind,
    /// Along the corridor, metres.
    pub x0_m: f32,
    /// End along the corridor, metres.
    pub x1_m: f32,
    /// Bottom edge above the floor, metres.
    pub z0_m: f32,
    /// Top edge, metres.
    pub z1_m: f32,
    /// Its colour.
    pub color: Color,
}

/// One corridor: a box from x = 0 to x = length, closed by a front wall.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Corridor {
    /// Seed it was generated from.
    pub seed: u64,
    /// Wall to wall, metres.
    pub width_m: f64,
    /// Floor to ceiling, metres.
    pub height_m: f64,
    /// Start to front wall, metres.
    pub length_m: f64,
    /// Floor.
    pub floor: FloorPattern,
    /// Side walls.
    pub wall: Color,
    /// Skirting board colour.
    pub skirting: Color,
    /// Skirting board height, metres.
    pub skirting_m: f32,
    /// Ceiling.
    pub ceiling: Color,
    /// Ceiling light panels: colour, spacing along x, length, width (metres).
    pub light: Color,
    /// Distance between ceiling lights.
    pub light_spacing_m: f32,
    /// Length of a light panel along x.
    pub light_length_m: f32,
    /// Width of a light panel across.
    pub light_width_m: f32,
    /// Front (end) wall.
    pub front_wall: Color,
    /// Features on the left wall, sorted by x, not overlapping.
    pub left: Vec<WallFeature>,
    /// Features on the right wall, sorted by x, not overlapping.
    pub right: Vec<WallFeature>,
    /// Overall exposure.
    pub exposure: f32,
    /// Relative amplitude of the slow brightness change along the corridor.
    pub exposure_wave: f32,
    /// Its wavelength, metres.
    pub exposure_wavelength_m: f32,
    /// Distance at which light has fallen to half, metres.
    pub falloff_m: f32,
    /// Standard deviation of per-pixel sensor noise, in [0, 1] units.
    pub noise: f32,
}

fn color(rng: &mut ChaCha8Rng, lo: f32, hi: f32) -> Color {
    let base = rng.random_range(lo..hi);
    let tint: [f32; 3] = [
        rng.random_range(-0.08..0.08),
        rng.random_range(-0.08..0.08),
        rng.random_range(-0.08..0.08),
    ];
    tint.map(|t| (base + t).clamp(0.0, 1.0))
}

fn features(rng: &mut ChaCha8Rng, length: f32, height: f32) -> Vec<WallFeature> {
    let mut out = Vec::new();
    let mut x = rng.random_range(0.5..3.0f32);
    while x < length - 1.5 {
        let kind = match rng.random_range(0..10) {
            0..=3 => FeatureKind::Door,
            4..=5 => FeatureKind::Window,
            6..=7 => FeatureKind::Pillar,
            _ => FeatureKind::NoticeBoard,
        };
        let (width, z0, z1, color) = match kind {
            FeatureKind::Door => (
                rng.random_range(0.85..1.3),
                0.0,
                rng.random_range(2.0..2.3f32).min(height - 0.1),
                color(rng, 0.2, 0.6),
            ),
            FeatureKind::Window => (
                rng.random_range(0.8..2.5),
                rng.random_range(0.9..1.2),
                rng.random_range(1.8..2.2f32).min(height - 0.1),
                color(rng, 0.75, 0.95),
            ),
            FeatureKind::Pillar => (
                rng.random_range(0.3..0.7),
                0.0,
                height,
                color(rng, 0.4, 0.85),
            ),
            FeatureKind::NoticeBoard => (
                rng.random_range(0.6..1.6),
                rng.random_range(1.0..1.3),
                rng.random_range(1.6..1.9),
                color(rng, 0.3, 0.9),
            ),
        };
        let x1 = (x + width).min(length - 0.5);
        out.push(WallFeature {
            kind,
            x0_m: x,
            x1_m: x1,
            z0_m: z0,
            z1_m: z1,
            color,
        });
        x = x1 + rng.random_range(0.6..6.0);
    }
    out
}

impl Corridor {
    /// The corridor of `seed`: every parameter drawn from it, the same on every host.
    pub fn generate(seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let width_m = rng.random_range(1.6..4.0);
        let height_m = rng.random_range(2.5..3.6);
        let length_m = rng.random_range(10.0..80.0);
        let floor = match rng.random_range(0..3) {
            0 => FloorPattern::Checker {
                a: color(&mut rng, 0.5, 0.9),
                b: color(&mut rng, 0.1, 0.5),
                tile_m: rng.random_range(0.3..0.7),
            },
            1 => FloorPattern::Tiles {
                color: color(&mut rng, 0.35, 0.85),
                grout: color(&mut rng, 0.1, 0.4),
                tile_m: rng.random_range(0.3..0.8),
            },
            _ => FloorPattern::Planks {
                a: color(&mut rng, 0.3, 0.6),
                b: color(&mut rng, 0.25, 0.55),
                width_m: rng.random_range(0.1..0.3),
            },
        };
        let length = length_m as f32;
        let height = height_m as f32;
        Self {
            seed,
            width_m,
            height_m,
            length_m,
            floor,
            wall: color(&mut rng, 0.55, 0.95),
            skirting: color(&mut rng, 0.1, 0.5),
            skirting_m: rng.random_range(0.06..0.16),
            ceiling: color(&mut rng, 0.7, 0.98),
            light: [1.0, 1.0, rng.random_range(0.85..1.0)],
            light_spacing_m: rng.random_range(2.0..5.0),
            light_length_m: rng.random_range(0.5..1.2),
            light_width_m: rng.random_range(0.2..0.6),
            front_wall: color(&mut rng, 0.3, 0.9),
            left: features(&mut rng, length, height),
            right: features(&mut rng, length, height),
            exposure: rng.random_range(0.75..1.15),
            exposure_wave: rng.random_range(0.0..0.3),
            exposure_wavelength_m: rng.random_range(5.0..25.0),
            falloff_m: rng.random_range(10.0..35.0),
            noise: rng.random_range(0.003..0.015),
        }
    }

    /// The wall features of `side`.
    pub fn features(&self, side: Side) -> &[WallFeature] {
        match side {
            Side::Left => &self.left,
            Side::Right => &self.right,
        }
    }
}

/// A family of corridors: corridor `i` of family `f` has its own seed, derived from both.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct CorridorFamily {
    /// The family seed.
    pub seed: u64,
}

impl CorridorFamily {
    /// The seed of corridor `index` (a SplitMix64 step over family seed and index).
    pub fn corridor_seed(&self, index: u32) -> u64 {
        let mut z = self.seed.wrapping_mul(0x9e37_79b9_7f4a_7c15).wrapping_add(
            u64::from(index)
                .wrapping_add(1)
                .wrapping_mul(0xbf58_476d_1ce4_e5b9),
        );
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Corridor `index` of the family.
    pub fn corridor(&self, index: u32) -> Corridor {
        Corridor::generate(self.corridor_seed(index))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_corridor() {
        assert_eq!(Corridor::generate(7), Corridor::generate(7));
        assert_ne!(Corridor::generate(7), Corridor::generate(8));
    }

    #[test]
    fn eighty_distinct_corridors_within_bounds() {
        let family = CorridorFamily { seed: 0 };
        let corridors: Vec<_> = (0..80).map(|i| family.corridor(i)).collect();
        for (i, c) in corridors.iter().enumerate() {
            assert!((1.6..4.0).contains(&c.width_m));
            assert!((10.0..80.0).contains(&c.length_m));
            for side in [Side::Left, Side::Right] {
                let f = c.features(side);
                assert!(
                    f.windows(2).all(|w| w[0].x1_m < w[1].x0_m),
                    "corridor {i} overlaps"
                );
                assert!(f.iter().all(|f| f.x1_m as f64 <= c.length_m));
            }
            for other in &corridors[..i] {
                assert_ne!(other.seed, c.seed);
                assert_ne!(other.width_m, c.width_m);
            }
        }
    }
}
