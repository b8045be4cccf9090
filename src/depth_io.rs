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
use crate::tensor::HostTensor;

fn err(name: &str, msg: impl Into<String>) -> Error {
    Error::Input {
        name: name.to_string(),
        msg: msg.into(),
    }
}

/// Load a depth map as `[H, W]` f32 (see the module docs for formats and errors).
pub fn load_depth(path: &Path, depth_scale: Option<f64>) -> Result<HostTensor> {
    let name = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|source| Error::Io {
        path: name.clone(),
        source,
    })?;
    if let Some(s) = depth_scale {
        if !s.is_finite() {
            return Err(err(&name, format!("depth scale must be finite, got {s}")));
        }
    }
    if bytes.starts_with(b"\x93NUMPY") {
        let t = parse_npy(&bytes, &name)?;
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
    let img = ImageReader::with_format(Cursor::new(bytes), image::ImageFormat::Png)
        .decode()
        .map_err(|e| err(name, format!("cannot decode PNG: {e}")))?;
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
    HostTensor::new(&[h, w], data)
}

/// The NPY header dictionary's fields.
struct NpyHeader {
    descr: String,
    fortran: bool,
    shape: Vec<usize>,
}

fn parse_npy(bytes: &[u8], name: &str) -> Result<HostTensor> {
    if bytes.len() < 10 {
        return Err(err(name, "NPY file is truncated (no header)"));
    }
    let (hlen, hstart): (usize, usize) = match bytes[6] {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        2 | 3 => {
            if bytes.len() < 12 {
                return Err(err(name, "NPY file is truncated (no header)"));
            }
            (
                u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
                12,
            )
        }
        v => return Err(err(name, format!("unsupported NPY version {v}"))),
    };
    let hend = hstart
        .checked_add(hlen)
        .filter(|&e| e <= bytes.len())
        .ok_or_else(|| err(name, "NPY file is truncated (header cut off)"))?;
    let text = std::str::from_utf8(&bytes[hstart..hend]).map_err(|_| err(name, "NPY header is not text"))?;
    let hdr = parse_header(text).map_err(|m| err(name, format!("bad NPY header: {m} in {:?}", text.trim_end())))?;
    if hdr.fortran {
        return Err(err(
            name,
            "NPY array is in Fortran order; save it C-contiguous (np.ascontiguousarray)",
        ));
    }
    let (h, w) = match hdr.shape.as_slice() {
        [h, w] | [h, w, 1] => (*h, *w),
        s => {
            return Err(err(
                name,
                format!("depth map must be 2-D [H, W] (or [H, W, 1]), got shape {s:?}"),
            ))
        }
    };
    let d = hdr.descr.as_str();
    let (order, code) = d.split_at(1.min(d.len()));
    let size: usize = code.get(1..).and_then(|s| s.parse().ok()).unwrap_or(0);
    let kind = code.chars().next().unwrap_or('?');
    if order == ">" && size > 1 {
        return Err(err(
            name,
            format!("big-endian dtype {d} is not supported (use little-endian)"),
        ));
    }
    if !matches!(order, "<" | "|" | "=") {
        return Err(err(name, format!("unsupported dtype {d}")));
    }
    let supported = matches!(
        (kind, size),
        ('f', 2) | ('f', 4) | ('f', 8) | ('u', 1) | ('u', 2) | ('u', 4) | ('i', 1) | ('i', 2) | ('i', 4) | ('i', 8)
    );
    if !supported {
        return Err(err(
            name,
            format!("unsupported dtype {d} (expected f2/f4/f8 or an integer type u1/u2/u4/i1/i2/i4/i8)"),
        ));
    }
    let n = h
        .checked_mul(w)
        .ok_or_else(|| err(name, format!("shape {:?} is too large", hdr.shape)))?;
    let need = n
        .checked_mul(size)
        .ok_or_else(|| err(name, format!("shape {:?} is too large", hdr.shape)))?;
    let body = &bytes[hend..];
    if body.len() < need {
        return Err(err(
            name,
            format!(
                "NPY data is truncated: shape {:?} {d} needs {need} bytes, file has {}",
                hdr.shape,
                body.len()
            ),
        ));
    }
    let body = &body[..need];
    let data: Vec<f32> = match (kind, size) {
        ('f', 2) => body
            .chunks_exact(2)
            .map(|c| half::f16::from_le_bytes([c[0], c[1]]).to_f32())
            .collect(),
        ('f', 4) => body
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect(),
        ('f', 8) => body
            .chunks_exact(8)
            .map(|c| f64::from_le_bytes(c.try_into().unwrap_or([0; 8])) as f32)
            .collect(),
        ('u', 1) => body.iter().map(|&b| f32::from(b)).collect(),
        ('i', 1) => body.iter().map(|&b| f32::from(b as i8)).collect(),
        ('u', 2) => body
            .chunks_exact(2)
            .map(|c| f32::from(u16::from_le_bytes([c[0], c[1]])))
            .collect(),
        ('i', 2) => body
            .chunks_exact(2)
            .map(|c| f32::from(i16::from_le_bytes([c[0], c[1]])))
            .collect(),
        ('u', 4) => body
            .chunks_exact(4)
            .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]) as f32)
            .collect(),
        ('i', 4) => body
            .chunks_exact(4)
            .map(|c| i32::from_le_bytes([c[0], c[1], c[2], c[3]]) as f32)
            .collect(),
        _ => body
            .chunks_exact(8)
            .map(|c| i64::from_le_bytes(c.try_into().unwrap_or([0; 8])) as f32)
            .collect(),
    };
    HostTensor::new(&[h, w], data)
}

/// Parse `{'descr': '<f4', 'fortran_order': False, 'shape': (3, 4), }` (keys in any order).
fn parse_header(text: &str) -> std::result::Result<NpyHeader, String> {
    let t = text.trim();
    let inner = t
        .strip_prefix('{')
        .and_then(|s| s.trim_end().strip_suffix('}'))
        .ok_or("not a dict")?;
    let field = |key: &str| -> std::result::Result<&str, String> {
        let pat_s = format!("'{key}'");
        let pat_d = format!("\"{key}\"");
        let pos = inner
            .find(&pat_s)
            .map(|p| p + pat_s.len())
            .or_else(|| inner.find(&pat_d).map(|p| p + pat_d.len()))
            .ok_or(format!("no '{key}'"))?;
        let rest = inner[pos..].trim_start();
        rest.strip_prefix(':')
            .map(str::trim_start)
            .ok_or(format!("no ':' after '{key}'"))
    };
    let d = field("descr")?;
    let q = d.chars().next().ok_or("empty descr")?;
    if q != '\'' && q != '"' {
        return Err("descr is not a simple dtype string (structured arrays are not supported)".into());
    }
    let descr = d[1..].split(q).next().ok_or("unterminated descr")?.to_string();
    let f = field("fortran_order")?;
    let fortran = if f.starts_with("True") {
        true
    } else if f.starts_with("False") {
        false
    } else {
        return Err("fortran_order is not True/False".into());
    };
    let s = field("shape")?;
    let s = s.strip_prefix('(').ok_or("shape is not a tuple")?;
    let s = &s[..s.find(')').ok_or("unterminated shape")?];
    let shape = s
        .split(',')
        .map(str::trim)
        .filter(|p| !p.is_empty())
        .map(|p| {
            p.trim_end_matches('L')
                .parse::<usize>()
                .map_err(|_| format!("bad dimension {p:?}"))
        })
        .collect::<std::result::Result<Vec<_>, _>>()?;
    Ok(NpyHeader { descr, fortran, shape })
}
