//! Depth map files: `.npy` arrays and 8/16-bit grayscale PNGs → `[H, W]` f32 maps.
//!
//! The format is recognised by content (NPY magic or PNG signature), not by extension.
//! - NPY v1/v2/v3, C order, shape `[H, W]` or `[H, W, 1]`, little-endian (or byte-order-free) dtypes
//!   `f2 f4 f8 u1 u2 u4 i1 i2 i4 i8`. Values are converted to f32 and multiplied by `depth_scale`
//!   when one is given (default 1).
//! - PNG: 8- or 16-bit grayscale; the integer value times `depth_scale`, which is required (a PNG depth
//!   map has no unit). 0 stays 0 (no depth).
//!
//! Errors name the file: unreadable ([`Error::Io`]), unknown format, bad NPY header, unsupported or
//! big-endian dtype, Fortran order, not 2-D, truncated data, colour PNG, missing or non-finite scale.

use std::io::Cursor;
use std::path::Path;

use image::{DynamicImage, ImageReader};

use crate::error::{Error, Result};
use huprior3r_core::HostTensor;

fn err(name: &str, msg: impl Into<String>) -> Error {
    Error::Input {
        name: name.to_string(),
        msg: msg.into(),
    }
}

/// Load a depth map as `[H, W]` f32 (see the module docs for formats and errors).
pub fn load_depth(path: &Path, depth_scale: Option<f64>) -> Result<HostTensor> {
    let name = path.display().to_string();
    if let Some(s) = depth_scale {
        if !(s.is_finite() && s > 0.0) {
            return Err(err(
                "--depth-scale",
                format!("depth scale must be a finite number > 0, got {s} (reading {name})"),
            ));
        }
    }
    let bytes = crate::limits::read_capped(path, crate::limits::MAX_IMAGE_FILE_BYTES, "depth map")?;
    if bytes.starts_with(b"\x93NUMPY") {
        let a = crate::npy::parse_npy(&bytes, &name)?;
        let (h, w) = match a.shape.as_slice() {
            [h, w] | [h, w, 1] => (*h, *w),
            s => {
                return Err(err(
                    &name,
                    format!("depth map must be 2-D [H, W] (or [H, W, 1]), got shape {s:?}"),
                ))
            }
        };
        let t = HostTensor::new(&[h, w], a.data.iter().map(|&x| x as f32).collect())?;
        Ok(match depth_scale {
            Some(s) if s != 1.0 => scale(t, s),
            _ => t,
        })
    } else if bytes.starts_with(b"\x89PNG\r\n\x1a\n") {
        let Some(s) = depth_scale else {
            return Err(err(
                &name,
                "a PNG depth map needs a depth scale (metres per unit, e.g. 0.001 for millimetres)",
            ));
        };
        let t = decode_png(&bytes, &name)?;
        Ok(scale(t, s))
    } else if bytes.is_empty() {
        Err(err(&name, "file is empty, not a depth map"))
    } else {
        Err(err(&name, "not a depth map: expected an .npy array or a grayscale PNG"))
    }
}

fn scale(mut t: HostTensor, s: f64) -> HostTensor {
    for v in &mut t.data {
        *v = (f64::from(*v) * s) as f32;
    }
    t
}

fn decode_png(bytes: &[u8], name: &str) -> Result<HostTensor> {
    let mut r = ImageReader::with_format(Cursor::new(bytes), image::ImageFormat::Png);
    r.no_limits();
    let (w, h) = r
        .into_dimensions()
        .map_err(|e| err(name, format!("cannot read the PNG header: {e}")))?;
    crate::limits::check_size(name, w as usize, h as usize)?;
    let mut r = ImageReader::with_format(Cursor::new(bytes), image::ImageFormat::Png);
    r.limits(crate::limits::image_limits());
    let img = r.decode().map_err(|e| err(name, format!("cannot decode PNG: {e}")))?;
    let (w, h) = (img.width() as usize, img.height() as usize);
    let data: Vec<f32> = match img {
        DynamicImage::ImageLuma16(b) => b.into_raw().into_iter().map(f32::from).collect(),
        DynamicImage::ImageLuma8(b) => b.into_raw().into_iter().map(f32::from).collect(),
        other => {
            return Err(err(
                name,
                format!("PNG depth map must be 8- or 16-bit grayscale, got {:?}", other.color()),
            ))
        }
    };
    Ok(HostTensor::new(&[h, w], data)?)
}
