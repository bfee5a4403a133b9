//! Rendering a corridor from a pose, by casting one ray per pixel against the corridor box.
//!
//! The camera is level, so each image column has one horizontal ray direction (one side-wall or
//! end-wall hit) and each row one vertical slope (one floor or ceiling distance); a pixel is
//! whichever of the two is nearer. That makes a frame a few multiplications per pixel plus the
//! material lookup.

use image::RgbImage;

use crate::camera::{Camera, Pose};
use crate::corridor::{Color, Corridor, FeatureKind, FloorPattern, Side, WallFeature};

/// Resolution of the precomputed lighting profile along the corridor, metres.
const LIGHT_STEP_M: f32 = 0.02;
/// The corridor is closed behind its start too, at this x.
const BACK_WALL_X_M: f64 = -1.0;
/// Colour of the CBL overlay.
pub const OVERLAY_RED: [u8; 3] = [255, 0, 0];

/// Renders frames of one corridor; holds what does not change between frames.
#[derive(Debug, Clone)]
pub struct Renderer {
    corridor: Corridor,
    /// Light along x from `x = -2 m`, every `LIGHT_STEP_M`.
    light_profile: Vec<f32>,
}

/// What one image column sees on the walls, and its ray (the floor and ceiling pixels of the
/// column share it).
struct Column<'a> {
    /// The ray's direction on the floor plan (per metre of x-y travel of the optical axis) and
    /// its length.
    dx: f64,
    dy: f64,
    norm: f64,
    t_wall: f64,
    wall: Wall,
    hit_y: f32,
    light: f32,
    feature: Option<&'a WallFeature>,
    on_frame: bool,
}

#[derive(Clone, Copy, PartialEq)]
enum Wall {
    Left,
    Right,
    Front,
    Back,
}

#[inline(always)]
fn hash(mut x: u64) -> u64 {
    x = (x ^ (x >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    x ^ (x >> 31)
}

/// The sensor noise of a 16-bit draw `i`, `i / 65535 - 0.5`, for every `i`: the same `f32`
/// operations as computing it per pixel (so the same bits), done once instead of three
/// divisions per pixel.
fn noise_levels() -> &'static [f32] {
    static LEVELS: std::sync::OnceLock<Vec<f32>> = std::sync::OnceLock::new();
    LEVELS.get_or_init(|| {
        (0..=u16::MAX)
            .map(|i| f32::from(i) / 65535.0 - 0.5)
            .collect()
    })
}

#[inline(always)]
fn scale(c: Color, k: f32) -> Color {
    [c[0] * k, c[1] * k, c[2] * k]
}

impl Renderer {
    /// A renderer for `corridor`.
    pub fn new(corridor: &Corridor) -> Self {
        let n = ((corridor.length_m as f32 + 4.0) / LIGHT_STEP_M) as usize + 2;
        let spacing = corridor.light_spacing_m;
        let light_profile = (0..n)
            .map(|i| {
                let x = i as f32 * LIGHT_STEP_M - 2.0;
                let wave = 1.0
                    + corridor.exposure_wave
                        * libm::sinf(
                            std::f32::consts::TAU * x / corridor.exposure_wavelength_m + 0.7,
                        );
                // Brighter under each ceiling light.
                let phase = (x / spacing - libm::floorf(x / spacing) - 0.5) * std::f32::consts::PI;
                let pool = 0.75 + 0.35 * libm::sinf(phase + std::f32::consts::FRAC_PI_2).powi(2);
                corridor.exposure * wave * pool
            })
            .collect();
        Self {
            corridor: corridor.clone(),
            light_profile,
        }
    }

    /// The corridor this renders.
    pub fn corridor(&self) -> &Corridor {
        &self.corridor
    }

    #[inline(always)]
    fn light_at(&self, x: f32) -> f32 {
        let i = ((x + 2.0) / LIGHT_STEP_M) as isize;
        let last = self.light_profile.len().saturating_sub(1) as isize;
        let i = i.clamp(0, last) as usize;
        self.light_profile.get(i).copied().unwrap_or(1.0)
    }

    #[inline(always)]
    fn fog(&self, distance: f32) -> f32 {
        1.0 / (1.0 + distance / self.corridor.falloff_m)
    }

    #[inline(always)]
    fn floor_color(&self, x: f32, y: f32) -> Color {
        let c = &self.corridor;
        match &c.floor {
            FloorPattern::Checker { a, b, tile_m } => {
                let parity = ((x / tile_m).floor() as i64 + (y / tile_m).floor() as i64) & 1;
                if parity == 0 { *a } else { *b }
            }
            FloorPattern::Tiles {
                color,
                grout,
                tile_m,
            } => {
                let fx = x / tile_m - (x / tile_m).floor();
                let fy = y / tile_m - (y / tile_m).floor();
                let line = 0.03 / tile_m;
                if fx < line || fy < line {
                    *grout
                } else {
                    *color
                }
            }
            FloorPattern::Planks { a, b, width_m } => {
                if ((y / width_m).floor() as i64) & 1 == 0 {
                    *a
                } else {
                    *b
                }
            }
        }
    }

    #[inline(always)]
    fn ceiling_color(&self, x: f32, y: f32) -> (Color, bool) {
        let c = &self.corridor;
        let along = x - (x / c.light_spacing_m).floor() * c.light_spacing_m;
        if along < c.light_length_m && y.abs() < c.light_width_m / 2.0 {
            (c.light, true)
        } else {
            (c.ceiling, false)
        }
    }

    fn column<'a>(
        &'a self,
        camera: &Camera,
        pose: &Pose,
        u: u32,
        sin: f64,
        cos: f64,
    ) -> Column<'a> {
        let c = &self.corridor;
        let f = camera.focal_px();
        let a = -(f64::from(u) + 0.5 - camera.cu()) / f;
        let dx = cos - a * sin;
        let dy = sin + a * cos;
        let half = c.width_m / 2.0;
        let (t_side, side) = if dy > 0.0 {
            ((half - pose.y_m) / dy, Wall::Left)
        } else if dy < 0.0 {
            ((-half - pose.y_m) / dy, Wall::Right)
        } else {
            (f64::INFINITY, Wall::Left)
        };
        let (t_end, end) = if dx > 0.0 {
            ((c.length_m - pose.x_m) / dx, Wall::Front)
        } else if dx < 0.0 {
            ((BACK_WALL_X_M - pose.x_m) / dx, Wall::Back)
        } else {
            (f64::INFINITY, Wall::Front)
        };
        let (t_wall, wall) = if t_side < t_end {
            (t_side, side)
        } else {
            (t_end, end)
        };
        let hit_x = (pose.x_m + t_wall * dx) as f32;
        let hit_y = (pose.y_m + t_wall * dy) as f32;
        let feature = match wall {
            Wall::Left | Wall::Right => {
                let features = c.features(if wall == Wall::Left {
                    Side::Left
                } else {
                    Side::Right
                });
                let i = features.partition_point(|f| f.x1_m < hit_x);
                features.get(i).filter(|f| f.x0_m <= hit_x)
            }
            _ => None,
        };
        let on_frame = feature.is_some_and(|f| {
            f.kind == FeatureKind::Door && (hit_x - f.x0_m < 0.05 || f.x1_m - hit_x < 0.05)
        });
        let norm = (dx * dx + dy * dy).sqrt();
        let distance = (t_wall * norm) as f32;
        let shade = match wall {
            Wall::Left => 0.92,
            Wall::Right => 0.82,
            Wall::Front | Wall::Back => 1.0,
        };
        Column {
            dx,
            dy,
            norm,
            t_wall,
            wall,
            hit_y,
            light: self.light_at(hit_x) * self.fog(distance) * shade,
            feature,
            on_frame,
        }
    }

    #[inline(always)]
    fn wall_color(&self, column: &Column<'_>, z: f32) -> Color {
        let c = &self.corridor;
        if column.wall == Wall::Front || column.wall == Wall::Back {
            let door = column.wall == Wall::Front && column.hit_y.abs() < 0.55 && z < 2.1;
            return if door {
                scale(c.front_wall, 0.6)
            } else {
                c.front_wall
            };
        }
        if z < c.skirting_m {
            return c.skirting;
        }
        if let Some(f) = column.feature
            && z >= f.z0_m
            && z <= f.z1_m
        {
            if column.on_frame || (f.kind == FeatureKind::Door && f.z1_m - z < 0.05) {
                return scale(f.color, 0.55);
            }
            return match f.kind {
                FeatureKind::Window => [
                    (f.color[0] * 1.2).min(1.0),
                    (f.color[1] * 1.2).min(1.0),
                    (f.color[2] * 1.3).min(1.0),
                ],
                _ => f.color,
            };
        }
        c.wall
    }

    /// Renders the corridor seen from `pose`. `noise_seed` drives the sensor noise (use the
    /// frame number): the same arguments give the same bytes, on any x86-64 or other CPU.
    pub fn render(&self, camera: &Camera, pose: &Pose, noise_seed: u64) -> RgbImage {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2 (and so SSE4.1), checked just above.
            return unsafe { self.render_avx2(camera, pose, noise_seed) };
        }
        self.render_portable(camera, pose, noise_seed)
    }

    /// [`Renderer::render`] compiled for the baseline instruction set: what runs on a CPU
    /// without AVX2 (tests hold both to the same bytes; benchmarks compare them).
    pub fn render_portable(&self, camera: &Camera, pose: &Pose, noise_seed: u64) -> RgbImage {
        self.render_any_cpu(camera, pose, noise_seed)
    }

    /// [`Renderer::render`] compiled for AVX2: `floor` becomes one instruction and the
    /// arithmetic may use wider registers. IEEE arithmetic is exact whatever the instruction
    /// set (Rust never fuses a multiply and an add on its own), so the bytes are those of
    /// [`Renderer::render_portable`]: tests/render_golden.rs holds both to the same hashes.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn render_avx2(&self, camera: &Camera, pose: &Pose, noise_seed: u64) -> RgbImage {
        self.render_any_cpu(camera, pose, noise_seed)
    }

    /// The renderer, inlined into each instruction-set variant.
    #[inline(always)]
    fn render_any_cpu(&self, camera: &Camera, pose: &Pose, noise_seed: u64) -> RgbImage {
        let (w, h) = (camera.width, camera.height);
        let mut image = RgbImage::new(w, h);
        let (sin, cos) = libm::sincos(pose.yaw_rad);
        let columns: Vec<Column<'_>> = (0..w)
            .map(|u| self.column(camera, pose, u, sin, cos))
            .collect();
        let f = camera.focal_px();
        let cam_h = camera.height_m;
        let ceiling_above = self.corridor.height_m - cam_h;
        let noise_amp = self.corridor.noise * 3f32.sqrt() * 2.0;
        let noise_levels = noise_levels();
        let seed = hash(noise_seed ^ self.corridor.seed.rotate_left(17));
        let row_bytes = (w as usize * 3).max(1);
        for (v, row) in (0..h).zip(image.chunks_exact_mut(row_bytes)) {
            let b = -(f64::from(v) + 0.5 - camera.cv()) / f;
            let (t_plane, is_floor) = if b < 0.0 {
                (-cam_h / b, true)
            } else if b > 0.0 {
                (ceiling_above / b, false)
            } else {
                (f64::INFINITY, true)
            };
            for (u, (column, px)) in columns.iter().zip(row.chunks_exact_mut(3)).enumerate() {
                let color = if t_plane < column.t_wall {
                    let x = (pose.x_m + t_plane * column.dx) as f32;
                    let y = (pose.y_m + t_plane * column.dy) as f32;
                    let distance = (t_plane * column.norm) as f32;
                    if is_floor {
                        scale(
                            self.floor_color(x, y),
                            self.light_at(x) * self.fog(distance),
                        )
                    } else {
                        let (color, lamp) = self.ceiling_color(x, y);
                        if lamp {
                            color
                        } else {
                            scale(color, self.light_at(x) * self.fog(distance))
                        }
                    }
                } else {
                    let z = (cam_h + column.t_wall * b) as f32;
                    scale(self.wall_color(column, z), column.light)
                };
                let noise = hash(seed ^ (u64::from(v) << 20 | u as u64));
                for (k, (out, c)) in px.iter_mut().zip(color).enumerate() {
                    let n = noise_levels
                        .get(((noise >> (k * 16)) & 0xffff) as usize)
                        .copied()
                        .unwrap_or(0.0);
                    let value = (c + n * noise_amp) * 255.0 + 0.5;
                    *out = value.clamp(0.0, 255.0) as u8;
                }
            }
        }
        image
    }
}

/// Draws the CBL onto `image` in pure red, as the paper's bisector images: from the bottom edge
/// up to where the CBL meets the front wall (up to the vanishing point for an endless corridor).
/// Returns the number of pixels drawn (0 when the CBL is not in view).
pub fn draw_cbl(
    image: &mut RgbImage,
    camera: &Camera,
    pose: &Pose,
    corridor_length_m: f64,
) -> usize {
    if camera.labels(pose).is_none() {
        return 0;
    }
    let (w, h) = (image.width() as f64, image.height() as f64);
    let u_vp = camera.vanishing_u(pose);
    let slope = camera.cbl_slope(pose);
    let v_far = camera
        .project(pose, [corridor_length_m, 0.0, 0.0])
        .map(|(_, v)| v)
        .unwrap_or(h)
        .max(camera.cv());
    let u_at = |v: f64| u_vp + slope * (v - camera.cv());
    let (u0, u1) = (u_at(v_far), u_at(h));
    let length = ((u1 - u0).powi(2) + (h - v_far).powi(2)).sqrt();
    let steps = ((length * 4.0).ceil() as usize).min(200_000);
    let mut drawn = 0;
    for i in 0..=steps {
        let v = v_far + (h - v_far) * i as f64 / steps.max(1) as f64;
        let u = u_at(v);
        let row = v.floor();
        if row < 0.0 || row >= h {
            continue;
        }
        for du in [-0.5, 0.5] {
            let col = (u + du).floor();
            if col >= 0.0 && col < w {
                let px = image.get_pixel_mut(col as u32, row as u32);
                if px.0 != OVERLAY_RED {
                    px.0 = OVERLAY_RED;
                    drawn += 1;
                }
            }
        }
    }
    drawn
}
