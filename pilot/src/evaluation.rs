//! Model accuracy on a labelled dataset (the test splits of `cbl sim dataset`), with the
//! paper's metrics (Tables 2 and 3: MSE, MAE, MRE) and more that say what they mean.

use std::path::{Path, PathBuf};

pub use accuracy::{Metrics, metrics};

use crate::model::{Model, Prediction, Role};
use crate::preprocess::decode_image;
use crate::{Error, Result};

/// One labelled image.
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    /// The image file.
    pub file: PathBuf,
    /// The label: θ in radians (angle) or d (distance).
    pub label: f64,
    /// The corridor it was taken in.
    pub corridor: u32,
}

/// The labelled images of one split for `role` (angle: `translation/SPLIT`, distance:
/// `rotation/SPLIT`).
pub fn read_split(dataset: &Path, role: Role, split: &str) -> Result<Vec<Sample>> {
    let subset = match role {
        Role::Angle => "translation",
        Role::Distance => "rotation",
        Role::Both => {
            return Err(Error::Config(
                "evaluate the angle and distance targets separately".into(),
            ));
        }
    };
    let dir = dataset.join(subset).join(split);
    let csv = dir.join("labels.csv");
    let text = std::fs::read_to_string(&csv).map_err(|e| Error::io(&csv, e))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    let col = |name: &str| {
        header.iter().position(|h| *h == name).ok_or_else(|| {
            Error::Config(format!(
                "{}: no {name:?} column; not a cbl dataset",
                csv.display()
            ))
        })
    };
    let (file_col, corridor_col) = (col("file")?, col("corridor")?);
    let label_col = col(match role {
        Role::Angle => "angle_rad",
        _ => "distance",
    })?;
    let mut samples = Vec::new();
    for (i, line) in lines.enumerate() {
        let fields: Vec<&str> = line.split(',').collect();
        let bad = || Error::Config(format!("{}: line {} is malformed", csv.display(), i + 2));
        let label: f64 = fields
            .get(label_col)
            .and_then(|v| v.parse().ok())
            .ok_or_else(bad)?;
        let corridor: u32 = fields
            .get(corridor_col)
            .and_then(|v| v.parse().ok())
            .ok_or_else(bad)?;
        let file = dir
            .join("images")
            .join(fields.get(file_col).ok_or_else(bad)?);
        samples.push(Sample {
            file,
            label,
            corridor,
        });
    }
    if samples.is_empty() {
        return Err(Error::Config(format!("{}: no samples", csv.display())));
    }
    Ok(samples)
}

/// Predictions of `model` for `samples`, in batches, and with `mirror_average` also the
/// mirror-averaged ones ([`Model::mirror_averaged`]) from the same decoded images and plain
/// runs; `progress` gets the count done.
pub fn predict(
    model: &mut Model,
    samples: &[Sample],
    batch: usize,
    mirror_average: bool,
    progress: &mut dyn FnMut(usize),
) -> Result<(Vec<f64>, Option<Vec<f64>>)> {
    let value = |role: Role, p: &Prediction| {
        match role {
            Role::Distance => p.distance,
            _ => p.angle_rad,
        }
        .map(f64::from)
        .unwrap_or(f64::NAN)
    };
    let role = model.info().role;
    let mut plain = Vec::with_capacity(samples.len());
    let mut averaged = mirror_average.then(|| Vec::with_capacity(samples.len()));
    let mut tensor = Vec::new();
    let mut mirrored = Vec::new();
    for chunk in samples.chunks(batch.max(1)) {
        tensor.clear();
        for sample in chunk {
            let bytes = std::fs::read(&sample.file).map_err(|e| Error::io(&sample.file, e))?;
            let image = decode_image(&bytes, &sample.file.display().to_string())?;
            model
                .info()
                .preprocessing
                .append_tensor(&image, &mut tensor);
        }
        let predictions = model.run(&tensor, chunk.len())?;
        if let Some(averaged) = &mut averaged {
            let both = model.mirror_averaged(&tensor, &predictions, &mut mirrored)?;
            averaged.extend(both.iter().map(|p| value(role, p)));
        }
        plain.extend(predictions.iter().map(|p| value(role, p)));
        progress(plain.len());
    }
    Ok((plain, averaged))
}
