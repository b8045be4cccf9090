//! NPY reading (NumPy's `.npy` format, v1–v3): the one parser behind depth-map loading
//! ([`crate::depth_io`]) and the evaluator's arrays and NPZ members ([`crate::eval::npy`]).
//! Writing is [`crate::outputs::write_npy`].

use std::path::Path;

use crate::error::{Error, Result};

/// An array read from an NPY file: its shape and values (converted to f64) in C order.
#[derive(Debug, Clone)]
pub struct NpyArray {
    pub shape: Vec<usize>,
    pub data: Vec<f64>,
}

impl NpyArray {
    pub fn len(&self) -> usize {
        self.data.len()
    }
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }
}

fn err(name: &str, msg: impl Into<String>) -> Error {
    Error::Input {
        name: name.to_string(),
        msg: msg.into(),
    }
}

/// Reads an NPY file.
pub fn read_npy(path: &Path) -> Result<NpyArray> {
    let name = path.display().to_string();
    let bytes = crate::limits::read_capped(path, crate::limits::MAX_ARRAY_FILE_BYTES, "NPY array")?;
    parse_npy(&bytes, &name)
}

/// The NPY header dictionary's fields.
struct NpyHeader {
    descr: String,
    fortran: bool,
    shape: Vec<usize>,
}

/// Parses NPY bytes (v1–v3, C order, little-endian or byte-order-free dtypes `f2 f4 f8 u1 u2 u4
/// i1 i2 i4 i8 b1`, any rank); `name` names the source in errors.
pub fn parse_npy(bytes: &[u8], name: &str) -> Result<NpyArray> {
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
        ('f', 2)
            | ('f', 4)
            | ('f', 8)
            | ('u', 1)
            | ('u', 2)
            | ('u', 4)
            | ('i', 1)
            | ('i', 2)
            | ('i', 4)
            | ('i', 8)
            | ('b', 1)
    );
    if !supported {
        return Err(err(
            name,
            format!("unsupported dtype {d} (expected f2/f4/f8, an integer type u1/u2/u4/i1/i2/i4/i8, or b1)"),
        ));
    }
    let n = hdr
        .shape
        .iter()
        .try_fold(1usize, |a, &b| a.checked_mul(b))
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
    let data: Vec<f64> = match (kind, size) {
        ('f', 2) => body
            .chunks_exact(2)
            .map(|c| f64::from(half::f16::from_le_bytes([c[0], c[1]])))
            .collect(),
        ('f', 4) => body
            .chunks_exact(4)
            .map(|c| f64::from(f32::from_le_bytes([c[0], c[1], c[2], c[3]])))
            .collect(),
        ('f', 8) => body
            .chunks_exact(8)
            .map(|c| f64::from_le_bytes(c.try_into().unwrap_or([0; 8])))
            .collect(),
        ('u', 1) => body.iter().map(|&b| f64::from(b)).collect(),
        ('b', 1) => body.iter().map(|&b| f64::from(u8::from(b != 0))).collect(),
        ('i', 1) => body.iter().map(|&b| f64::from(b as i8)).collect(),
        ('u', 2) => body
            .chunks_exact(2)
            .map(|c| f64::from(u16::from_le_bytes([c[0], c[1]])))
            .collect(),
        ('i', 2) => body
            .chunks_exact(2)
            .map(|c| f64::from(i16::from_le_bytes([c[0], c[1]])))
            .collect(),
        ('u', 4) => body
            .chunks_exact(4)
            .map(|c| f64::from(u32::from_le_bytes([c[0], c[1], c[2], c[3]])))
            .collect(),
        ('i', 4) => body
            .chunks_exact(4)
            .map(|c| f64::from(i32::from_le_bytes([c[0], c[1], c[2], c[3]])))
            .collect(),
        _ => body
            .chunks_exact(8)
            .map(|c| i64::from_le_bytes(c.try_into().unwrap_or([0; 8])) as f64)
            .collect(),
    };
    Ok(NpyArray { shape: hdr.shape, data })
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
