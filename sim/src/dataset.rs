//! NITRCorrV1-style labelled image sets (the paper's §4): for every corridor, horizontal lines
//! across it at intervals along its length; on each line the paper's 9 poses (centre, extreme
//! left, extreme right × no tilt, left tilt, right tilt) plus jittered random poses.
//!
//! Two subsets, as in the paper, split into train and test **by corridor**:
//! * *translation*: every position, label θ (the angle of the CBL);
//! * *rotation*: on the CBL, tilted, label d (the distance of the CBL).

use std::io::Write;
use std::path::{Path, PathBuf};

use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use crate::camera::{Camera, Pose};
use crate::corridor::{Corridor, CorridorFamily};
use crate::render::{Renderer, draw_cbl};
use crate::{Error, Result};

/// Image file format.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ImageFormat {
    /// Lossless.
    Png,
    /// JPEG at the given quality (1–100).
    Jpeg(u8),
}

impl ImageFormat {
    fn extension(self) -> &'static str {
        match self {
            ImageFormat::Png => "png",
            ImageFormat::Jpeg(_) => "jpg",
        }
    }
}

/// What to export.
#[derive(Debug, Clone)]
pub struct DatasetConfig {
    /// Corridor family seed.
    pub family_seed: u64,
    /// Corridors in all (the paper: 80).
    pub corridors: u32,
    /// Of which held out for testing (the paper: 21).
    pub test_corridors: u32,
    /// The camera.
    pub camera: Camera,
    /// Translation images for training (the paper: 35 000).
    pub translation_train: usize,
    /// Translation images for testing (the paper: 600).
    pub translation_test: usize,
    /// Rotation images for training (the paper: 21 000).
    pub rotation_train: usize,
    /// Rotation images for testing (the paper: 300).
    pub rotation_test: usize,
    /// Jittered random poses per line, besides the 9 (translation) or 3 (rotation) fixed ones.
    pub jitter_per_line: usize,
    /// Distance of the "extreme" left and right positions from the walls, m.
    pub extreme_margin_m: f64,
    /// Tilt of the left- and right-tilted poses, degrees.
    pub tilt_deg: f64,
    /// Largest yaw of a jittered pose, degrees.
    pub max_jitter_yaw_deg: f64,
    /// Image format.
    pub format: ImageFormat,
    /// Also write each image with the CBL drawn (the paper's bisector images).
    pub bisector_images: bool,
}

impl Default for DatasetConfig {
    /// The size of the paper's NITRCorrV1.
    fn default() -> Self {
        Self {
            family_seed: 0,
            corridors: 80,
            test_corridors: 21,
            camera: Camera::default(),
            translation_train: 35_000,
            translation_test: 600,
            rotation_train: 21_000,
            rotation_test: 300,
            jitter_per_line: 3,
            extreme_margin_m: 0.35,
            tilt_deg: 20.0,
            max_jitter_yaw_deg: 30.0,
            format: ImageFormat::Jpeg(90),
            bisector_images: false,
        }
    }
}

/// The two subsets.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Subset {
    /// All positions, label θ.
    Translation,
    /// On the CBL, tilted, label d.
    Rotation,
}

impl Subset {
    fn name(self) -> &'static str {
        match self {
            Subset::Translation => "translation",
            Subset::Rotation => "rotation",
        }
    }
}

/// One image to make.
#[derive(Debug, Clone)]
struct Job {
    subset: Subset,
    split: &'static str,
    corridor: u32,
    index: usize,
    pose: Pose,
    kind: String,
}

/// What was written.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DatasetSummary {
    /// The output directory.
    pub out: PathBuf,
    /// Images per (subset, split).
    pub counts: Vec<(String, String, usize)>,
    /// Corridor indices in the test split.
    pub test_corridors: Vec<u32>,
    /// Bytes of image data written.
    pub image_bytes: u64,
}

impl DatasetSummary {
    /// Images written in all.
    pub fn images(&self) -> usize {
        self.counts.iter().map(|c| c.2).sum()
    }
}

/// Corridor indices of the test split: a seeded shuffle of all corridors, first `test` of it.
pub fn test_corridors(config: &DatasetConfig) -> Vec<u32> {
    let mut all: Vec<u32> = (0..config.corridors).collect();
    all.shuffle(&mut ChaCha8Rng::seed_from_u64(config.family_seed ^ 0x7e57));
    let mut test: Vec<u32> = all
        .into_iter()
        .take(config.test_corridors as usize)
        .collect();
    test.sort();
    test
}

/// Poses of one subset in one corridor, `count` of them, line by line along the corridor.
fn poses(
    config: &DatasetConfig,
    corridor: &Corridor,
    subset: Subset,
    count: usize,
    rng: &mut ChaCha8Rng,
) -> Vec<(Pose, String)> {
    if count == 0 {
        return Vec::new();
    }
    let tilt = config.tilt_deg.to_radians();
    let max_yaw = config.max_jitter_yaw_deg.to_radians();
    let side = (corridor.width_m / 2.0 - config.extreme_margin_m).max(0.0);
    let tilts = [
        (0.0, "straight"),
        (tilt, "tilt-left"),
        (-tilt, "tilt-right"),
    ];
    let places: &[(f64, &str)] = match subset {
        Subset::Translation => &[(0.0, "centre"), (side, "left"), (-side, "right")],
        Subset::Rotation => &[(0.0, "centre")],
    };
    let fixed: Vec<(f64, f64, String)> = places
        .iter()
        .flat_map(|&(y, place)| {
            tilts
                .iter()
                .map(move |&(yaw, how)| (y, yaw, format!("{place}-{how}")))
        })
        .collect();
    let per_line = fixed.len() + config.jitter_per_line;
    let lines = count.div_ceil(per_line);
    let (x_start, x_end) = (1.0, (corridor.length_m - 3.0).max(1.5));
    let spacing = (x_end - x_start) / lines as f64;
    let mut out = Vec::with_capacity(count);
    for line in 0..lines {
        let x = x_start + spacing * (line as f64 + 0.5);
        for (y, yaw, name) in &fixed {
            out.push((
                Pose {
                    x_m: x,
                    y_m: *y,
                    yaw_rad: *yaw,
                },
                name.clone(),
            ));
        }
        for _ in 0..config.jitter_per_line {
            let y = match subset {
                Subset::Translation => rng.random_range(-side..=side),
                Subset::Rotation => 0.0,
            };
            let pose = Pose {
                x_m: x + rng.random_range(-0.5..0.5) * spacing,
                y_m: y,
                yaw_rad: rng.random_range(-max_yaw..=max_yaw),
            };
            out.push((pose, "jitter".to_string()));
        }
    }
    out.truncate(count);
    out
}

fn share(total: usize, parts: usize, i: usize) -> usize {
    total / parts + usize::from(i < total % parts)
}

/// Writes the dataset into `out` (made as `out.part`, renamed when complete; `out` must not
/// exist). `progress` is called with the number of images done so far, from worker threads.
pub fn export(
    config: &DatasetConfig,
    out: &Path,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<DatasetSummary> {
    if config.test_corridors == 0 || config.test_corridors >= config.corridors {
        return Err(Error::Config(format!(
            "test corridors ({}) must be between 1 and corridors − 1 ({})",
            config.test_corridors,
            config.corridors.saturating_sub(1)
        )));
    }
    if out.exists() {
        return Err(Error::Config(format!(
            "{}: already exists; choose a new directory",
            out.display()
        )));
    }
    let family = CorridorFamily {
        seed: config.family_seed,
    };
    let test = test_corridors(config);
    let train: Vec<u32> = (0..config.corridors)
        .filter(|c| !test.contains(c))
        .collect();
    let mut jobs = Vec::new();
    for (subset, split, total, corridors) in [
        (
            Subset::Translation,
            "train",
            config.translation_train,
            &train,
        ),
        (Subset::Translation, "test", config.translation_test, &test),
        (Subset::Rotation, "train", config.rotation_train, &train),
        (Subset::Rotation, "test", config.rotation_test, &test),
    ] {
        for (i, &c) in corridors.iter().enumerate() {
            let corridor = family.corridor(c);
            let mut rng = ChaCha8Rng::seed_from_u64(corridor.seed ^ (subset as u64 + 1) << 40);
            let n = share(total, corridors.len(), i);
            // `index` counts within the corridor's share of this subset and split, so an image's
            // name, pose and noise do not depend on how many images the other splits hold.
            for (index, (pose, kind)) in poses(config, &corridor, subset, n, &mut rng)
                .into_iter()
                .enumerate()
            {
                jobs.push(Job {
                    subset,
                    split,
                    corridor: c,
                    index,
                    pose,
                    kind,
                });
            }
        }
    }

    let part = {
        let mut name = out.as_os_str().to_owned();
        name.push(".part");
        PathBuf::from(name)
    };
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| Error::Io { path, source }
    };
    if part.exists() {
        std::fs::remove_dir_all(&part).map_err(io(&part))?;
    }
    for subset in ["translation", "rotation"] {
        for split in ["train", "test"] {
            let dir = part.join(subset).join(split).join("images");
            std::fs::create_dir_all(&dir).map_err(io(&dir))?;
            if config.bisector_images {
                let dir = part.join(subset).join(split).join("bisector");
                std::fs::create_dir_all(&dir).map_err(io(&dir))?;
            }
        }
    }

    let renderers: Vec<Renderer> = (0..config.corridors)
        .map(|c| Renderer::new(&family.corridor(c)))
        .collect();
    let done = std::sync::atomic::AtomicUsize::new(0);
    let ext = config.format.extension();
    let camera = config.camera;
    let results: Vec<Result<(String, u64)>> = jobs
        .par_iter()
        .map(|job| {
            let Some(renderer) = renderers.get(job.corridor as usize) else {
                return Err(Error::Config(format!(
                    "no corridor {} among {}",
                    job.corridor,
                    renderers.len()
                )));
            };
            let noise_seed = (job.index as u64) | (job.subset as u64) << 32;
            let mut image = renderer.render(&camera, &job.pose, noise_seed);
            let name = format!("c{:02}_{:05}.{ext}", job.corridor, job.index);
            let dir = part.join(job.subset.name()).join(job.split);
            let path = dir.join("images").join(&name);
            let mut bytes = save(&image, &path, config.format)?;
            if config.bisector_images {
                draw_cbl(&mut image, &camera, &job.pose, renderer.corridor().length_m);
                bytes += save(&image, &dir.join("bisector").join(&name), config.format)?;
            }
            let labels = camera
                .labels(&job.pose)
                .ok_or_else(|| Error::Config("a dataset pose faces backwards".into()))?;
            let row = format!(
                "{name},{},{},{:.6},{:.6},{:.8},{:.8},{:.6},{:.8},{}",
                job.corridor,
                renderer.corridor().seed,
                job.pose.x_m,
                job.pose.y_m,
                job.pose.yaw_rad,
                labels.angle_rad,
                labels.angle_rad.to_degrees(),
                labels.distance,
                job.kind
            );
            progress(done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1);
            Ok((row, bytes))
        })
        .collect();

    let mut image_bytes = 0;
    let mut counts = Vec::new();
    for (subset, split) in [
        ("translation", "train"),
        ("translation", "test"),
        ("rotation", "train"),
        ("rotation", "test"),
    ] {
        let path = part.join(subset).join(split).join("labels.csv");
        let mut csv = String::from(
            "file,corridor,corridor_seed,x_m,y_m,yaw_rad,angle_rad,angle_deg,distance,pose\n",
        );
        let mut n = 0;
        for (job, result) in jobs.iter().zip(&results) {
            if job.subset.name() == subset && job.split == split {
                let (row, bytes) = match result {
                    Ok(r) => r,
                    Err(e) => return Err(Error::Config(e.to_string())),
                };
                csv.push_str(row);
                csv.push('\n');
                image_bytes += bytes;
                n += 1;
            }
        }
        std::fs::write(&path, csv).map_err(io(&path))?;
        counts.push((subset.to_string(), split.to_string(), n));
    }
    let mut corridors =
        String::from("index,seed,split,width_m,height_m,length_m,left_features,right_features\n");
    for c in 0..config.corridors {
        let corridor = family.corridor(c);
        corridors.push_str(&format!(
            "{c},{},{},{:.3},{:.3},{:.3},{},{}\n",
            corridor.seed,
            if test.contains(&c) { "test" } else { "train" },
            corridor.width_m,
            corridor.height_m,
            corridor.length_m,
            corridor.left.len(),
            corridor.right.len()
        ));
    }
    let path = part.join("corridors.csv");
    std::fs::write(&path, corridors).map_err(io(&path))?;
    let path = part.join("README.md");
    let mut readme = std::fs::File::create(&path).map_err(io(&path))?;
    readme
        .write_all(readme_text(config, &counts, &test).as_bytes())
        .map_err(io(&path))?;
    drop(readme);
    std::fs::rename(&part, out).map_err(io(out))?;
    Ok(DatasetSummary {
        out: out.to_path_buf(),
        counts,
        test_corridors: test,
        image_bytes,
    })
}

fn save(image: &image::RgbImage, path: &Path, format: ImageFormat) -> Result<u64> {
    let err = |source| Error::Image {
        path: path.to_path_buf(),
        source,
    };
    let file = std::fs::File::create(path).map_err(|source| Error::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let mut writer = std::io::BufWriter::new(file);
    match format {
        ImageFormat::Png => image
            .write_to(&mut writer, image::ImageFormat::Png)
            .map_err(err)?,
        ImageFormat::Jpeg(quality) => {
            let encoder = image::codecs::jpeg::JpegEncoder::new_with_quality(&mut writer, quality);
            image.write_with_encoder(encoder).map_err(err)?
        }
    }
    writer.flush().map_err(|source| Error::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let len = std::fs::metadata(path).map(|m| m.len()).unwrap_or(0);
    Ok(len)
}

fn readme_text(config: &DatasetConfig, counts: &[(String, String, usize)], test: &[u32]) -> String {
    let table: String = counts
        .iter()
        .map(|(subset, split, n)| format!("| {subset} | {split} | {n} |\n"))
        .collect();
    format!(
        "# Simulated corridor dataset (NITRCorrV1-style)\n\n\
Written by `cbl sim dataset` from corridor family seed {seed}: {corridors} procedurally generated \
corridors, {test_n} of them held out for testing (by corridor, as the paper's 59/21 split).\n\n\
| subset | split | images |\n|---|---|---|\n{table}\n\
* `translation/`: every position across the corridor; the target is the angle θ (`angle_rad`).\n\
* `rotation/`: on the CBL, tilted; the target is the distance d (`distance`).\n\n\
Each `labels.csv` has one row per image: `file, corridor, corridor_seed, x_m, y_m, yaw_rad, \
angle_rad, angle_deg, distance, pose`. `pose` is one of the paper's 9 poses \
(`centre|left|right`-`straight|tilt-left|tilt-right`, extreme positions {margin} m from the walls, \
tilts ±{tilt}°) or `jitter` (random position and yaw up to ±{jitter}°). Labels are exact, from the \
projection geometry: θ = atan2(h·cos ψ, y), d = (c_u + f·tan ψ)/W (see docs/CONVENTIONS.md of cbl).\n\n\
Camera: {w}×{h} px, horizontal field of view {fov:.1}°, {cam_h} m above the floor. Corridor frame: \
x forward along the CBL, y to the left (y > 0: left of the CBL), yaw counter-clockwise.\n\n\
Test corridors: {test:?}. `corridors.csv` lists every corridor's seed, split and size.\n",
        seed = config.family_seed,
        corridors = config.corridors,
        test_n = test.len(),
        margin = config.extreme_margin_m,
        tilt = config.tilt_deg,
        jitter = config.max_jitter_yaw_deg,
        w = config.camera.width,
        h = config.camera.height,
        fov = config.camera.hfov_rad.to_degrees(),
        cam_h = config.camera.height_m,
    )
}
