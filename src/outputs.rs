//! Writers for pair results: NPY, safetensors, preview PNGs, and an all-or-nothing directory writer.
//!
//! No partial output: every single-file writer writes `.<name>.tmp-<pid>` next to the target and
//! renames it into place only when the write succeeded (the temp file is removed on failure), so a
//! reader never sees a half-written file. [`write_all_atomically`] extends that to a set of files.

use std::collections::HashMap;
use std::fs;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use huprior3r_core::{numel, HostTensor};

fn io_err(path: &Path, source: std::io::Error) -> Error {
    Error::Io {
        path: path.display().to_string(),
        source,
    }
}

fn check_tensor(what: &str, t: &HostTensor) -> Result<()> {
    if numel(&t.shape) != t.data.len() {
        return Err(Error::Output {
            path: what.to_string(),
            msg: format!(
                "tensor of shape {:?} holds {} values, expected {}",
                t.shape,
                t.data.len(),
                numel(&t.shape)
            ),
        });
    }
    Ok(())
}

/// Run `write` on a temp path beside `path`, then rename it onto `path`. On any error the temp
/// file is removed and `path` is untouched.
fn write_via_temp(path: &Path, write: impl FnOnce(&Path) -> Result<()>) -> Result<()> {
    let file_name = path
        .file_name()
        .ok_or_else(|| Error::output(path, "the path has no file name"))?;
    let tmp = path.with_file_name(format!(".{}.tmp-{}", file_name.to_string_lossy(), std::process::id()));
    let result = write(&tmp).and_then(|()| fs::rename(&tmp, path).map_err(|e| io_err(path, e)));
    if result.is_err() {
        let _ = fs::remove_file(&tmp);
    }
    result
}

/// The NPY v1.0 header for a C-order `<f4` array of `shape` (magic, version, length, dict padded
/// with spaces and a final newline so that the data starts at a multiple of 64 bytes).
pub fn npy_header(shape: &[usize]) -> Vec<u8> {
    let shape_str = match shape.len() {
        0 => "()".to_string(),
        1 => format!("({},)", shape[0]),
        _ => format!(
            "({})",
            shape.iter().map(|d| d.to_string()).collect::<Vec<_>>().join(", ")
        ),
    };
    let mut dict = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': {shape_str}, }}");
    let unpadded = 10 + dict.len() + 1;
    dict.push_str(&" ".repeat(unpadded.next_multiple_of(64) - unpadded));
    dict.push('\n');
    let mut out = Vec::with_capacity(10 + dict.len());
    out.extend_from_slice(b"\x93NUMPY\x01\x00");
    out.extend_from_slice(&(dict.len() as u16).to_le_bytes());
    out.extend_from_slice(dict.as_bytes());
    out
}

/// Write `t` as an NPY v1.0 file (`<f4`, C order, shape = `t.shape`), atomically.
pub fn write_npy(path: &Path, t: &HostTensor) -> Result<()> {
    check_tensor(&path.display().to_string(), t)?;
    let header = npy_header(&t.shape);
    if header.len() - 10 > u16::MAX as usize {
        return Err(Error::output(
            path,
            format!("shape {:?} too long for NPY v1.0", t.shape),
        ));
    }
    write_via_temp(path, |tmp| {
        let f = fs::File::create(tmp).map_err(|e| io_err(tmp, e))?;
        let mut w = BufWriter::new(f);
        w.write_all(&header).map_err(|e| io_err(tmp, e))?;
        for x in &t.data {
            w.write_all(&x.to_le_bytes()).map_err(|e| io_err(tmp, e))?;
        }
        w.flush().map_err(|e| io_err(tmp, e))
    })
}

/// Write named f32 tensors to a safetensors file, with optional `__metadata__`, atomically.
pub fn write_safetensors(
    path: &Path,
    tensors: &[(&str, &HostTensor)],
    metadata: Option<HashMap<String, String>>,
) -> Result<()> {
    let mut bytes = Vec::with_capacity(tensors.len());
    for (name, t) in tensors {
        check_tensor(&format!("{}: tensor `{name}`", path.display()), t)?;
        bytes.push(t.data.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>());
    }
    let mut views = Vec::with_capacity(tensors.len());
    for ((name, t), b) in tensors.iter().zip(&bytes) {
        let view = safetensors::tensor::TensorView::new(safetensors::Dtype::F32, t.shape.clone(), b)
            .map_err(|e| Error::output(path, format!("tensor `{name}`: {e}")))?;
        views.push((name.to_string(), view));
    }
    write_via_temp(path, |tmp| {
        safetensors::serialize_to_file(views, metadata, tmp).map_err(|e| Error::output(tmp, e))
    })
}

/// The `q`-quantile (0..=1) of sorted values, nearest rank.
fn quantile(sorted: &[f32], q: f64) -> f32 {
    let i = ((sorted.len() - 1) as f64 * q).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

/// Map finite values to [0, 1] between their 2nd and 98th percentiles (clamped); non-finite →
/// None. `invert` makes the low end 1. A constant map becomes 0.5.
fn to_unit(values: &[f32], invert: bool) -> Vec<Option<f64>> {
    let mut finite: Vec<f32> = values.iter().copied().filter(|v| v.is_finite()).collect();
    if finite.is_empty() {
        return vec![None; values.len()];
    }
    finite.sort_by(f32::total_cmp);
    let (lo, hi) = (quantile(&finite, 0.02) as f64, quantile(&finite, 0.98) as f64);
    values
        .iter()
        .map(|&v| {
            if !v.is_finite() {
                return None;
            }
            let u = if hi > lo {
                ((v as f64 - lo) / (hi - lo)).clamp(0.0, 1.0)
            } else {
                0.5
            };
            Some(if invert { 1.0 - u } else { u })
        })
        .collect()
}

/// matplotlib's viridis at 0, 1/8, …, 1 (sRGB): dark purple → blue → green → yellow, lightness
/// increasing monotonically, so a grey conversion of a preview still orders its values.
const VIRIDIS: [[u8; 3]; 9] = [
    [68, 1, 84],
    [71, 45, 123],
    [59, 82, 139],
    [44, 114, 142],
    [33, 145, 140],
    [39, 173, 129],
    [94, 201, 98],
    [170, 220, 50],
    [253, 231, 37],
];

/// Viridis colour of u ∈ [0, 1] (linear between the anchors); None (invalid) is black, which
/// viridis never produces.
fn viridis(u: Option<f64>) -> [u8; 3] {
    let Some(u) = u else { return [0, 0, 0] };
    let x = u.clamp(0.0, 1.0) * (VIRIDIS.len() - 1) as f64;
    let i = (x.floor() as usize).min(VIRIDIS.len() - 2);
    let t = x - i as f64;
    let (a, b) = (VIRIDIS[i], VIRIDIS[i + 1]);
    [0, 1, 2].map(|c| (a[c] as f64 + t * (b[c] as f64 - a[c] as f64)).round() as u8)
}

fn map_hw(what: &str, path: &Path, t: &HostTensor) -> Result<(u32, u32)> {
    check_tensor(&path.display().to_string(), t)?;
    match t.shape[..] {
        [h, w] if h > 0 && w > 0 => match (u32::try_from(w), u32::try_from(h)) {
            (Ok(w), Ok(h)) => Ok((w, h)),
            _ => Err(Error::output(path, format!("{what} map {h}×{w} too large"))),
        },
        _ => Err(Error::output(
            path,
            format!("{what} preview needs a non-empty [H, W] map, got shape {:?}", t.shape),
        )),
    }
}

fn write_colour_png(path: &Path, w: u32, h: u32, unit: Vec<Option<f64>>) -> Result<()> {
    let rgb: Vec<u8> = unit.into_iter().flat_map(viridis).collect();
    let img =
        image::RgbImage::from_raw(w, h, rgb).ok_or_else(|| Error::output(path, "preview buffer size mismatch"))?;
    write_via_temp(path, |tmp| {
        img.save_with_format(tmp, image::ImageFormat::Png)
            .map_err(|e| Error::output(tmp, e))
    })
}

/// Colour (viridis) RGB PNG of a depth map `[H, W]`: near (small depth) is bright yellow, far is
/// dark purple, scaled between the 2nd and 98th percentiles of the finite values; NaN/±Inf
/// pixels are black.
pub fn depth_preview_png(path: &Path, depth: &HostTensor) -> Result<()> {
    let (w, h) = map_hw("depth", path, depth)?;
    write_colour_png(path, w, h, to_unit(&depth.data, true))
}

/// Colour (viridis) RGB PNG of a confidence map `[H, W]` on a log scale (`ln conf`; DUSt3R
/// confidences are ≥ 1): confident is bright yellow, scaled between the 2nd and 98th percentiles;
/// values ≤ 0 or non-finite are black.
pub fn conf_preview_png(path: &Path, conf: &HostTensor) -> Result<()> {
    let (w, h) = map_hw("confidence", path, conf)?;
    let logc: Vec<f32> = conf
        .data
        .iter()
        .map(|&c| if c > 0.0 && c.is_finite() { c.ln() } else { f32::NAN })
        .collect();
    write_colour_png(path, w, h, to_unit(&logc, false))
}

/// A binary little-endian PLY of coloured points with their confidence: `x y z` float,
/// `red green blue` uchar, `confidence` float (the alignment's raw confidence, ≥ 1 for DUSt3R
/// models; Open3D and trimesh keep it as a custom vertex attribute), atomically.
pub fn write_ply_with_confidence(path: &Path, pts: &[([f32; 3], [u8; 3])], conf: &[f32]) -> Result<()> {
    if pts.len() != conf.len() {
        return Err(Error::output(
            path,
            format!("{} points but {} confidences", pts.len(), conf.len()),
        ));
    }
    write_ply(path, pts, Some(conf))
}

/// The one PLY writer: `x y z` float, `red green blue` uchar, then `confidence` float when given
/// (as many as points: the callers check), written to a temp name and renamed.
pub(crate) fn write_ply(path: &Path, pts: &[([f32; 3], [u8; 3])], conf: Option<&[f32]>) -> Result<()> {
    let mut b = format!(
        "ply\nformat binary_little_endian 1.0\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\n{}end_header\n",
        pts.len(),
        if conf.is_some() { "property float confidence\n" } else { "" }
    )
    .into_bytes();
    b.reserve(pts.len() * if conf.is_some() { 19 } else { 15 });
    for (k, (p, c)) in pts.iter().enumerate() {
        for v in p {
            b.extend_from_slice(&v.to_le_bytes());
        }
        b.extend_from_slice(c);
        if let Some(conf) = conf {
            b.extend_from_slice(&conf[k].to_le_bytes());
        }
    }
    write_via_temp(path, |tmp| fs::write(tmp, &b).map_err(|e| io_err(tmp, e)))
}

/// The PLY of [`write_ply`] with confidences, its `count` points given in `parts` parts (frame by
/// frame) so the whole cloud is never held: the same bytes as one call on the concatenation.
pub(crate) fn write_ply_parts(
    path: &Path,
    count: usize,
    parts: usize,
    part: impl Fn(usize) -> (Vec<([f32; 3], [u8; 3])>, Vec<f32>),
) -> Result<()> {
    use std::io::Write;
    write_via_temp(path, |tmp| {
        let f = fs::File::create(tmp).map_err(|e| io_err(tmp, e))?;
        let mut out = std::io::BufWriter::with_capacity(1 << 20, f);
        let header = format!(
            "ply\nformat binary_little_endian 1.0\nelement vertex {count}\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nproperty float confidence\nend_header\n"
        );
        out.write_all(header.as_bytes()).map_err(|e| io_err(tmp, e))?;
        let mut written = 0;
        for k in 0..parts {
            let (pts, conf) = part(k);
            if pts.len() != conf.len() {
                return Err(Error::output(
                    path,
                    format!("{} points but {} confidences", pts.len(), conf.len()),
                ));
            }
            let mut b = Vec::with_capacity(pts.len() * 19);
            for ((p, c), w) in pts.iter().zip(&conf) {
                for v in p {
                    b.extend_from_slice(&v.to_le_bytes());
                }
                b.extend_from_slice(c);
                b.extend_from_slice(&w.to_le_bytes());
            }
            out.write_all(&b).map_err(|e| io_err(tmp, e))?;
            written += pts.len();
        }
        if written != count {
            return Err(Error::output(
                path,
                format!("{written} points written, the header says {count}"),
            ));
        }
        out.flush().map_err(|e| io_err(tmp, e))
    })
}

/// A 16-bit PNG of raw values already quantised (`[H, W]` row-major), atomically.
pub fn write_png16(path: &Path, w: usize, h: usize, px: Vec<u16>) -> Result<()> {
    let img = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_raw(w as u32, h as u32, px)
        .ok_or_else(|| Error::output(path, "16-bit PNG buffer size mismatch"))?;
    write_via_temp(path, |tmp| {
        img.save_with_format(tmp, image::ImageFormat::Png)
            .map_err(|e| Error::output(tmp, e))
    })
}

/// An RGB8 PNG (`[H, W, 3]` row-major bytes), atomically.
pub fn write_rgb_png(path: &Path, w: usize, h: usize, rgb: Vec<u8>) -> Result<()> {
    let img = image::RgbImage::from_raw(w as u32, h as u32, rgb)
        .ok_or_else(|| Error::output(path, "RGB PNG buffer size mismatch"))?;
    write_via_temp(path, |tmp| {
        img.save_with_format(tmp, image::ImageFormat::Png)
            .map_err(|e| Error::output(tmp, e))
    })
}

/// Bytes written to `path`, atomically.
pub fn write_bytes(path: &Path, bytes: &[u8]) -> Result<()> {
    write_via_temp(path, |tmp| fs::write(tmp, bytes).map_err(|e| io_err(tmp, e)))
}

/// A deferred file writer: called with the path it must create.
pub type FileWriter<'a> = Box<dyn FnOnce(&Path) -> Result<()> + 'a>;

/// Removes the staging directory when dropped (on error or panic), unless disarmed.
struct Staging {
    dir: PathBuf,
    armed: bool,
}

impl Drop for Staging {
    fn drop(&mut self) {
        if self.armed {
            let _ = fs::remove_dir_all(&self.dir);
        }
    }
}

/// Write a set of files into `out_dir`, all or nothing.
///
/// `out_dir` is created if missing. Each writer is called with `out_dir/.partial-<pid>/<name>`;
/// only when every writer has succeeded are the files renamed into `out_dir` (same file system,
/// so each rename is atomic; existing files of the same name are replaced). If any writer fails
/// (or panics), the staging directory is removed, no file appears in `out_dir`, and an `out_dir`
/// this call created is removed again. If a rename itself fails, the files this call had already
/// moved in that did not exist before are removed, so again nothing new is left behind (replaced
/// files cannot be restored). Names must be plain, unique file names (no separators, `.` or `..`).
pub fn write_all_atomically(out_dir: &Path, files: Vec<(String, FileWriter<'_>)>) -> Result<()> {
    let mut seen = std::collections::HashSet::new();
    for (name, _) in &files {
        let plain = !name.is_empty()
            && name != "."
            && name != ".."
            && !name.contains('/')
            && !name.contains('\\')
            && Path::new(name).file_name().map(|f| f == name.as_str()) == Some(true);
        if !plain {
            return Err(Error::output(
                &out_dir.join(name),
                "an output file name must be a plain file name",
            ));
        }
        if !seen.insert(name.as_str()) {
            return Err(Error::output(&out_dir.join(name), "output file name given twice"));
        }
    }
    let created_dir = !out_dir.exists();
    fs::create_dir_all(out_dir).map_err(|e| io_err(out_dir, e))?;
    let remove_created_dir = || {
        if created_dir {
            let _ = fs::remove_dir(out_dir); // only succeeds when empty
        }
    };
    let staging = Staging {
        dir: out_dir.join(format!(".partial-{}", std::process::id())),
        armed: true,
    };
    let _ = fs::remove_dir_all(&staging.dir); // left over from a crashed run with the same pid
    if let Err(e) = fs::create_dir(&staging.dir) {
        remove_created_dir();
        return Err(io_err(&staging.dir, e));
    }
    let mut names = Vec::with_capacity(files.len());
    for (name, write) in files {
        let target = staging.dir.join(&name);
        let res = write(&target).and_then(|()| {
            if target.is_file() {
                Ok(())
            } else {
                Err(Error::output(
                    &target,
                    format!("the writer for `{name}` did not create it"),
                ))
            }
        });
        if let Err(e) = res {
            drop(staging);
            remove_created_dir();
            return Err(e);
        }
        names.push(name);
    }
    let mut moved: Vec<PathBuf> = Vec::new();
    for name in &names {
        let dest = out_dir.join(name);
        let existed = dest.exists();
        if let Err(e) = fs::rename(staging.dir.join(name), &dest) {
            for p in &moved {
                let _ = fs::remove_file(p);
            }
            drop(staging);
            remove_created_dir();
            return Err(io_err(&dest, e));
        }
        if !existed {
            moved.push(dest);
        }
    }
    drop(staging); // now empty: removed
    Ok(())
}
