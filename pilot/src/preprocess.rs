//! Turning a camera frame into the networks' input (docs/CONVENTIONS.md): resize to the model's size,
//! channels in the model's order (BGR for the paper's models), scale to [0, 1], normalise per
//! channel with the ImageNet mean and standard deviation, NCHW float32.

use image::RgbImage;

use crate::{Error, Result};

/// Channel order of the network input.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ChannelOrder {
    /// Blue, green, red (the paper's, from OpenCV).
    Bgr,
    /// Red, green, blue.
    Rgb,
}

/// How frames become tensors for one model.
#[derive(Debug, Clone, PartialEq)]
pub struct Preprocessing {
    /// Input width, px.
    pub width: u32,
    /// Input height, px.
    pub height: u32,
    /// Channel order.
    pub order: ChannelOrder,
    /// Per-channel mean, in `order`.
    pub mean: [f64; 3],
    /// Per-channel standard deviation, in `order`.
    pub std: [f64; 3],
}

impl Default for Preprocessing {
    /// The paper's: 320×180, BGR, ImageNet statistics.
    fn default() -> Self {
        Self {
            width: 320,
            height: 180,
            order: ChannelOrder::Bgr,
            mean: [0.406, 0.456, 0.485],
            std: [0.225, 0.224, 0.229],
        }
    }
}

fn triple(text: &str, key: &str) -> std::result::Result<[f64; 3], String> {
    let values: Vec<f64> = text
        .split(',')
        .map(|v| v.trim().parse::<f64>())
        .collect::<std::result::Result<_, _>>()
        .map_err(|_| format!("metadata {key}={text:?} is not three numbers"))?;
    let values: [f64; 3] = values
        .try_into()
        .map_err(|_| format!("metadata {key}={text:?} is not three numbers"))?;
    if values.iter().any(|v| !v.is_finite()) {
        return Err(format!("metadata {key}={text:?} is not finite"));
    }
    Ok(values)
}

impl Preprocessing {
    /// The preprocessing a model declares in its metadata (`input_width`, `input_height`,
    /// `channel_order`, `mean`, `std`), the paper's values for what it does not declare.
    pub fn from_metadata(
        get: impl Fn(&str) -> Option<String>,
    ) -> std::result::Result<Self, String> {
        let mut p = Self::default();
        let dim = |key: &str, default: u32| -> std::result::Result<u32, String> {
            match get(key) {
                None => Ok(default),
                Some(v) => v
                    .trim()
                    .parse::<u32>()
                    .ok()
                    .filter(|&n| (1..=8192).contains(&n))
                    .ok_or_else(|| format!("metadata {key}={v:?} is not a size in pixels")),
            }
        };
        p.width = dim("input_width", p.width)?;
        p.height = dim("input_height", p.height)?;
        if let Some(order) = get("channel_order") {
            p.order = match order.trim().to_ascii_uppercase().as_str() {
                "BGR" => ChannelOrder::Bgr,
                "RGB" => ChannelOrder::Rgb,
                other => {
                    return Err(format!(
                        "metadata channel_order={other:?} is neither BGR nor RGB"
                    ));
                }
            };
        }
        if let Some(mean) = get("mean") {
            p.mean = triple(&mean, "mean")?;
        }
        if let Some(std) = get("std") {
            p.std = triple(&std, "std")?;
            if p.std.iter().any(|s| *s <= 0.0) {
                return Err(format!("metadata std={std:?} has a value ≤ 0"));
            }
        }
        Ok(p)
    }

    /// One line for the flight log's `cbl.pilot` record.
    pub fn describe(&self) -> String {
        format!(
            "resize {}x{}, {}, /255, mean {:?}, std {:?}, NCHW f32",
            self.width,
            self.height,
            match self.order {
                ChannelOrder::Bgr => "BGR",
                ChannelOrder::Rgb => "RGB",
            },
            self.mean,
            self.std
        )
    }

    /// Floats per image.
    pub fn tensor_len(&self) -> usize {
        3 * self.width as usize * self.height as usize
    }

    /// For each input channel (in `order`), the normalised value of every 8-bit level,
    /// computed in f64 and rounded once.
    fn tables(&self) -> [[f32; 256]; 3] {
        let mut tables = [[0f32; 256]; 3];
        for ((table, mean), std) in tables.iter_mut().zip(self.mean).zip(self.std) {
            for (level, out) in table.iter_mut().enumerate() {
                *out = ((level as f64 / 255.0 - mean) / std) as f32;
            }
        }
        tables
    }

    /// Appends the CHW tensor of `rgb` to `out` (resized with a triangle filter when its size
    /// differs from the model's).
    pub fn append_tensor(&self, rgb: &RgbImage, out: &mut Vec<f32>) {
        let resized;
        let image = if rgb.dimensions() == (self.width, self.height) {
            rgb
        } else {
            resized = image::imageops::resize(
                rgb,
                self.width,
                self.height,
                image::imageops::FilterType::Triangle,
            );
            &resized
        };
        let tables = self.tables();
        let source_channel = match self.order {
            ChannelOrder::Bgr => [2, 1, 0],
            ChannelOrder::Rgb => [0, 1, 2],
        };
        let raw = image.as_raw();
        out.reserve(self.tensor_len());
        for (table, src) in tables.iter().zip(source_channel) {
            out.extend(raw.chunks_exact(3).map(|px| {
                px.get(src)
                    .and_then(|&v| table.get(usize::from(v)))
                    .copied()
                    .unwrap_or(0.0)
            }));
        }
    }

    /// Appends `tensors` (CHW tensors of this size, concatenated) mirrored left-right to `out`:
    /// each row reversed, exactly the tensor of the mirrored image.
    pub fn append_mirrored(&self, tensors: &[f32], out: &mut Vec<f32>) {
        out.reserve(tensors.len());
        for row in tensors.chunks(self.width.max(1) as usize) {
            out.extend(row.iter().rev());
        }
    }

    /// The CHW tensor of `rgb`.
    pub fn tensor(&self, rgb: &RgbImage) -> Vec<f32> {
        let mut out = Vec::with_capacity(self.tensor_len());
        self.append_tensor(rgb, &mut out);
        out
    }
}

/// Decodes JPEG or PNG bytes into RGB; `what` names the frame in the error.
pub fn decode_image(bytes: &[u8], what: &str) -> Result<RgbImage> {
    let format = image::guess_format(bytes).map_err(|_| Error::Image {
        what: what.to_string(),
        reason: format!(
            "not an image ({} bytes, no JPEG or PNG signature)",
            bytes.len()
        ),
    })?;
    image::load_from_memory_with_format(bytes, format)
        .map(|img| img.to_rgb8())
        .map_err(|e| Error::Image {
            what: what.to_string(),
            reason: e.to_string(),
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn metadata_overrides_and_errors() {
        let meta = |pairs: &'static [(&'static str, &'static str)]| {
            move |key: &str| {
                pairs
                    .iter()
                    .find(|(k, _)| *k == key)
                    .map(|(_, v)| v.to_string())
            }
        };
        assert_eq!(
            Preprocessing::from_metadata(meta(&[])).unwrap(),
            Preprocessing::default()
        );
        let p = Preprocessing::from_metadata(meta(&[
            ("input_width", "64"),
            ("channel_order", "rgb"),
            ("mean", "0.5, 0.5,0.5"),
        ]))
        .unwrap();
        assert_eq!(
            (p.width, p.height, p.order, p.mean),
            (64, 180, ChannelOrder::Rgb, [0.5; 3])
        );
        assert!(Preprocessing::from_metadata(meta(&[("mean", "1,2")])).is_err());
        assert!(Preprocessing::from_metadata(meta(&[("std", "1,0,1")])).is_err());
        assert!(Preprocessing::from_metadata(meta(&[("input_height", "-3")])).is_err());
        assert!(Preprocessing::from_metadata(meta(&[("channel_order", "YUV")])).is_err());
    }

    #[test]
    fn channel_order_and_resize() {
        let mut img = RgbImage::new(4, 2);
        img.put_pixel(0, 0, image::Rgb([255, 0, 0]));
        let p = Preprocessing {
            width: 4,
            height: 2,
            ..Preprocessing::default()
        };
        let t = p.tensor(&img);
        assert_eq!(t.len(), 24);
        // Red lands in the third (R) plane of a BGR tensor.
        let red = ((1.0 - 0.485) / 0.229) as f32;
        assert_eq!(t[16], red);
        assert_eq!(t[0], ((0.0 - 0.406) / 0.225) as f32);
        let bigger = Preprocessing {
            width: 8,
            height: 4,
            ..p
        };
        assert_eq!(bigger.tensor(&img).len(), 96);
    }

    #[test]
    fn non_images_are_refused() {
        assert!(decode_image(b"not an image", "x").is_err());
        assert!(decode_image(&[0xff, 0xd8, 0xff, 0x00], "cut jpeg").is_err());
    }
}
