//! Minimal NPY / NPZ reading for the evaluator: C-order little-endian `<f4`, `<f8`, `<u2`, `<u1`,
//! `<i4`, `<i8` arrays of any rank, returned as f64 (or f32) values with their shape. NPZ archives
//! must be stored uncompressed (what `np.savez` writes); `np.savez_compressed` is rejected with a
//! clear message.

use std::fs;
use std::path::Path;

use crate::{Error, Result};

/// An array read from an NPY file: shape and values (converted to f64) in C order.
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

fn bad(what: &str, msg: impl std::fmt::Display) -> Error {
    Error::Other(format!("{what}: {msg}"))
}

/// Read an NPY file.
pub fn read_npy(path: &Path) -> Result<NpyArray> {
    let bytes = fs::read(path).map_err(|e| Error::Io {
        path: path.display().to_string(),
        source: e,
    })?;
    parse_npy(&bytes, &path.display().to_string())
}

/// Parse NPY bytes; `what` names the source in errors.
pub fn parse_npy(bytes: &[u8], what: &str) -> Result<NpyArray> {
    if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
        return Err(bad(what, "not an NPY file (bad magic)"));
    }
    let major = bytes[6];
    let (hlen, hstart) = match major {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        2 | 3 => {
            if bytes.len() < 12 {
                return Err(bad(what, "truncated NPY header"));
            }
            (
                u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
                12,
            )
        }
        v => return Err(bad(what, format!("unsupported NPY version {v}"))),
    };
    let end = hstart + hlen;
    if bytes.len() < end {
        return Err(bad(what, "truncated NPY header"));
    }
    let header = std::str::from_utf8(&bytes[hstart..end]).map_err(|_| bad(what, "NPY header is not text"))?;
    let descr = dict_value(header, "descr").ok_or_else(|| bad(what, "NPY header lacks 'descr'"))?;
    let q = descr.chars().next().unwrap_or(' ');
    let descr = if q == '\'' || q == '"' {
        let rest = &descr[1..];
        &rest[..rest.find(q).ok_or_else(|| bad(what, "bad 'descr' in NPY header"))?]
    } else {
        descr
    };
    let fortran = dict_value(header, "fortran_order").unwrap_or("False");
    if fortran.starts_with("True") {
        return Err(bad(what, "Fortran-order arrays are not supported (save with C order)"));
    }
    let shape_s = dict_value(header, "shape").ok_or_else(|| bad(what, "NPY header lacks 'shape'"))?;
    let inner = shape_s.trim().trim_start_matches('(');
    let inner = &inner[..inner.find(')').ok_or_else(|| bad(what, "bad shape in NPY header"))?];
    let mut shape = Vec::new();
    for p in inner.split(',') {
        let p = p.trim();
        if p.is_empty() {
            continue;
        }
        shape.push(
            p.parse::<usize>()
                .map_err(|_| bad(what, format!("bad shape entry `{p}`")))?,
        );
    }
    let n: usize = shape.iter().product();
    let (size, conv): (usize, fn(&[u8]) -> f64) = match descr {
        "<f4" => (4, |b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64),
        "<f8" => (8, |b| f64::from_le_bytes(b.try_into().unwrap_or([0; 8]))),
        "<u2" => (2, |b| u16::from_le_bytes([b[0], b[1]]) as f64),
        "|u1" | "<u1" => (1, |b| b[0] as f64),
        "|b1" => (1, |b| (b[0] != 0) as u8 as f64),
        "<i4" => (4, |b| i32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64),
        "<i8" => (8, |b| i64::from_le_bytes(b.try_into().unwrap_or([0; 8])) as f64),
        d => {
            return Err(bad(
                what,
                format!("unsupported NPY dtype `{d}` (want <f4, <f8, <u2, u1, <i4, <i8)"),
            ))
        }
    };
    let data_bytes = &bytes[end..];
    if data_bytes.len() < n * size {
        return Err(bad(
            what,
            format!(
                "NPY data truncated: shape {shape:?} needs {} bytes, file has {}",
                n * size,
                data_bytes.len()
            ),
        ));
    }
    let data = data_bytes[..n * size].chunks_exact(size).map(conv).collect();
    Ok(NpyArray { shape, data })
}

fn dict_value<'a>(header: &'a str, key: &str) -> Option<&'a str> {
    let pat1 = format!("'{key}'");
    let pat2 = format!("\"{key}\"");
    let at = header.find(&pat1).or_else(|| header.find(&pat2))?;
    let rest = &header[at + key.len() + 2..];
    let colon = rest.find(':')?;
    Some(rest[colon + 1..].trim_start())
}

/// Write a C-order `<f4` NPY of `shape` (used by tests and by `eval` outputs).
pub fn write_npy_f32(path: &Path, shape: &[usize], data: &[f32]) -> Result<()> {
    let mut out = crate::outputs::npy_header(shape);
    out.reserve(data.len() * 4);
    for x in data {
        out.extend_from_slice(&x.to_le_bytes());
    }
    fs::write(path, out).map_err(|e| Error::Io {
        path: path.display().to_string(),
        source: e,
    })
}

/// Read one member `<name>.npy` of an uncompressed NPZ (zip) archive.
pub fn read_npz_member(path: &Path, name: &str) -> Result<NpyArray> {
    let what = path.display().to_string();
    let bytes = fs::read(path).map_err(|e| Error::Io {
        path: what.clone(),
        source: e,
    })?;
    let want = format!("{name}.npy");
    let mut names = Vec::new();
    let mut p = 0usize;
    while p + 30 <= bytes.len() && bytes[p..p + 4] == [0x50, 0x4b, 0x03, 0x04] {
        let u16_at = |o: usize| u16::from_le_bytes([bytes[p + o], bytes[p + o + 1]]) as usize;
        let u32_at = |o: usize| {
            u32::from_le_bytes([bytes[p + o], bytes[p + o + 1], bytes[p + o + 2], bytes[p + o + 3]]) as usize
        };
        let flags = u16_at(6);
        let method = u16_at(8);
        let mut csize = u32_at(18);
        let nlen = u16_at(26);
        let elen = u16_at(28);
        let fname_end = p + 30 + nlen;
        if fname_end > bytes.len() {
            break;
        }
        let fname = String::from_utf8_lossy(&bytes[p + 30..fname_end]).to_string();
        let mut data0 = fname_end + elen;
        // zip64 extra field: sizes live there when the 32-bit fields are 0xffffffff
        if csize == 0xffff_ffff {
            let mut e = fname_end;
            while e + 4 <= fname_end + elen {
                let id = u16::from_le_bytes([bytes[e], bytes[e + 1]]);
                let sz = u16::from_le_bytes([bytes[e + 2], bytes[e + 3]]) as usize;
                if id == 1 && sz >= 16 {
                    csize = u64::from_le_bytes(bytes[e + 12..e + 20].try_into().unwrap_or([0; 8])) as usize;
                }
                e += 4 + sz;
            }
        }
        if flags & 8 != 0 && method != 0 {
            return Err(bad(
                &what,
                "NPZ uses streamed compressed entries; re-save with np.savez (uncompressed)",
            ));
        }
        if data0 > bytes.len() {
            break;
        }
        if fname == want {
            if method != 0 {
                return Err(bad(
                    &what,
                    format!("member {want} is compressed (np.savez_compressed); re-save it with np.savez"),
                ));
            }
            let end = (data0 + csize).min(bytes.len());
            return parse_npy(&bytes[data0..end], &format!("{what}:{want}"));
        }
        names.push(fname);
        data0 += csize;
        p = data0;
    }
    Err(bad(
        &what,
        format!("NPZ has no member `{want}` (members: {})", names.join(", ")),
    ))
}
