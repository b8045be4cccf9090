//! A reconstruction in the formats other tools read (docs/pipeline.md §7.3): a binary glTF scene
//! (points + camera frustums), a COLMAP text model, a nerfstudio `transforms.json`, depth resampled
//! to the original frame size, and the PLY point clouds with their confidence. `reconstruct`
//! gathers an [`ExportFrame`] per frame and adds these writers to its all-or-nothing output set.

pub mod colmap;
pub mod glb;
pub mod nerfstudio;

use std::path::Path;

use crate::error::{Error, Result};
use huprior3r_core::HostTensor;

/// The standard formats `--export` selects.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum ExportFormat {
    /// `scene.glb`: binary glTF 2.0 with the fused coloured points and a frustum per camera.
    Glb,
    /// `cameras.txt`, `images.txt`, `points3D.txt`: a COLMAP text model.
    Colmap,
    /// `transforms.json`: nerfstudio's camera file.
    Nerfstudio,
}

impl ExportFormat {
    /// The name `--export` and `summary.json` use.
    pub fn name(self) -> &'static str {
        match self {
            ExportFormat::Glb => "glb",
            ExportFormat::Colmap => "colmap",
            ExportFormat::Nerfstudio => "nerfstudio",
        }
    }
}

/// What a reconstruction writes beyond its fixed outputs, and the clouds' confidence threshold.
/// The default writes none of the extra files and keeps the alignment's threshold.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct OutputOptions {
    /// Points whose confidence exceeds this go into the PLY clouds and the GLB (`--min-conf`);
    /// `None`: the alignment's `min_conf_thr` (3, DUSt3R's). The alignment itself is unchanged.
    pub min_conf: Option<f64>,
    /// The standard formats to write (each at most once).
    pub formats: Vec<ExportFormat>,
    /// Also write `depth_KKKK_input.npy` / `.png`: depth resampled to the original frame size.
    pub depth_at_input_res: bool,
}

impl OutputOptions {
    /// Whether `f` is selected.
    pub fn has(&self, f: ExportFormat) -> bool {
        self.formats.contains(&f)
    }

    /// Adds `f` (once).
    pub fn with(mut self, f: ExportFormat) -> Self {
        if !self.has(f) {
            self.formats.push(f);
        }
        self
    }

    /// The flags' ranges, checked before anything is read.
    pub fn check(&self) -> Result<()> {
        if let Some(c) = self.min_conf {
            if !c.is_finite() || c < 0.0 {
                return Err(Error::input(
                    "--min-conf",
                    format!("must be a finite confidence ≥ 0 (DUSt3R's raw confidences are ≥ 1), got {c}"),
                ));
            }
        }
        Ok(())
    }
}

/// One point of a frame's cloud: the pixel it comes from (row-major index at network resolution),
/// its world position (OpenCV axes), colour and confidence.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CloudSample {
    /// `v · W + u` at network resolution.
    pub px: u32,
    /// World position.
    pub pos: [f32; 3],
    /// The network input's colour at the pixel.
    pub rgb: [u8; 3],
    /// The alignment's confidence at the pixel.
    pub conf: f32,
}

/// What the exports need of one frame.
#[derive(Clone, Debug)]
pub struct ExportFrame<'a> {
    /// The frame file's stem.
    pub stem: String,
    /// The file name of its network-resolution RGB in the output folder (`rgb_KKKK.png`).
    pub image: String,
    /// Camera-to-world, OpenCV axes.
    pub c2w: [[f64; 4]; 4],
    /// K at network resolution, pixel centres at integer coordinates (the aligner's convention).
    pub k: [[f64; 3]; 3],
    /// The cloud (points above the threshold).
    pub samples: &'a [CloudSample],
}

/// How network pixels map to original pixels: the original `(W, H)` is resized to
/// `resized`, then `crop_offset` = (left, top) is where the network's pixel (0, 0) sits in it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InputMapping {
    /// `(W, H)` of the original frame.
    pub original: (usize, usize),
    /// `(W, H)` after the resize, before the crop.
    pub resized: (usize, usize),
    /// `(left, top)` of the crop in resized pixels.
    pub crop_offset: (usize, usize),
}

impl InputMapping {
    /// The mapping the preprocessing of image size `size` applies to an `original` (W, H) frame.
    pub fn of(original: (usize, usize), size: usize) -> InputMapping {
        let (resized, (l, t, _, _)) = huprior3r_geometry::frame_size::target_size(original.0, original.1, size);
        InputMapping {
            original,
            resized,
            crop_offset: (l, t),
        }
    }

    /// `(sx, sy)` = resized / original: a network pixel length is 1/s original pixels.
    pub fn scale(&self) -> (f64, f64) {
        (
            self.resized.0 as f64 / self.original.0 as f64,
            self.resized.1 as f64 / self.original.1 as f64,
        )
    }

    /// K at the original resolution from K at network resolution (same pixel-centre convention):
    /// `f / s`, `(c + offset + 0.5) / s − 0.5`.
    pub fn k_original(&self, k: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
        let (sx, sy) = self.scale();
        let (l, t) = (self.crop_offset.0 as f64, self.crop_offset.1 as f64);
        [
            [k[0][0] / sx, k[0][1] / sx, (k[0][2] + l + 0.5) / sx - 0.5],
            [0.0, k[1][1] / sy, (k[1][2] + t + 0.5) / sy - 0.5],
            [0.0, 0.0, 1.0],
        ]
    }

    /// The network-resolution `[h, w]` map resampled to the original size, bilinearly between the
    /// pixel centres (pixel centres map as `(x + 0.5)·s − 0.5`, Pillow's and OpenCV's rule);
    /// original pixels that the crop cut off are NaN, and a tap that is not finite makes the pixel
    /// NaN (no blending across invalid depth).
    pub fn resample_to_original(&self, map: &HostTensor) -> Result<HostTensor> {
        let (h, w) = match map.shape[..] {
            [h, w] if h > 0 && w > 0 && h * w == map.data.len() => (h, w),
            _ => {
                return Err(Error::output(
                    Path::new("depth at input resolution"),
                    format!("needs an [H, W] map, got {:?}", map.shape),
                ))
            }
        };
        let (ow, oh) = self.original;
        let (sx, sy) = self.scale();
        let (l, t) = (self.crop_offset.0 as f64, self.crop_offset.1 as f64);
        let mut out = vec![f32::NAN; ow * oh];
        for y in 0..oh {
            let yn = (y as f64 + 0.5) * sy - 0.5 - t;
            if yn < -0.5 || yn > h as f64 - 0.5 {
                continue;
            }
            let yc = yn.clamp(0.0, (h - 1) as f64);
            let (y0, fy) = (yc.floor() as usize, yc - yc.floor());
            let y1 = (y0 + 1).min(h - 1);
            for x in 0..ow {
                let xn = (x as f64 + 0.5) * sx - 0.5 - l;
                if xn < -0.5 || xn > w as f64 - 0.5 {
                    continue;
                }
                let xc = xn.clamp(0.0, (w - 1) as f64);
                let (x0, fx) = (xc.floor() as usize, xc - xc.floor());
                let x1 = (x0 + 1).min(w - 1);
                let at = |yy: usize, xx: usize| map.data[yy * w + xx] as f64;
                let v = (at(y0, x0) * (1.0 - fx) + at(y0, x1) * fx) * (1.0 - fy)
                    + (at(y1, x0) * (1.0 - fx) + at(y1, x1) * fx) * fy;
                out[y * ow + x] = v as f32;
            }
        }
        Ok(HostTensor::new(&[oh, ow], out)?)
    }
}

/// The depth of frustums in a scene: a tenth of the median depth over the frames, so cameras are
/// visible at any alignment scale without hiding the points (0.05, DUSt3R's camera size, when the
/// depths have no finite positive value).
pub fn frustum_depth(depths: &[HostTensor]) -> f64 {
    let mut medians: Vec<f32> = depths
        .iter()
        .filter_map(|d| {
            let mut v: Vec<f32> = d.data.iter().copied().filter(|z| z.is_finite() && *z > 0.0).collect();
            if v.is_empty() {
                return None;
            }
            let mid = v.len() / 2;
            Some(*v.select_nth_unstable_by(mid, f32::total_cmp).1)
        })
        .collect();
    if medians.is_empty() {
        return 0.05;
    }
    let mid = medians.len() / 2;
    let m = *medians.select_nth_unstable_by(mid, f32::total_cmp).1 as f64;
    if m.is_finite() && m > 0.0 {
        0.1 * m
    } else {
        0.05
    }
}

/// The `scene.glb` bytes of the frames' clouds and cameras (`wh` = network `(W, H)`).
pub fn scene_glb(frames: &[ExportFrame], wh: (usize, usize), frustum_depth: f64) -> Result<Vec<u8>> {
    let points: Vec<([f32; 3], [u8; 3])> = frames
        .iter()
        .flat_map(|f| f.samples.iter().map(|s| (s.pos, s.rgb)))
        .collect();
    let cams: Vec<glb::GlbCamera> = frames
        .iter()
        .map(|f| glb::GlbCamera { c2w: f.c2w, k: f.k, wh })
        .collect();
    glb::scene_glb(&points, &cams, frustum_depth)
}

/// Adds the writers of the selected formats to a reconstruction's output set (`wh` = network
/// `(W, H)`; `depths` set the frustum size).
pub fn add_writers<'a>(
    files: &mut Vec<(String, crate::outputs::FileWriter<'a>)>,
    frames: &'a [ExportFrame<'_>],
    wh: (usize, usize),
    depths: &[HostTensor],
    opts: &OutputOptions,
) -> Result<()> {
    let text = |s: String| -> crate::outputs::FileWriter<'a> {
        Box::new(move |p: &Path| crate::outputs::write_bytes(p, s.as_bytes()))
    };
    if opts.has(ExportFormat::Glb) {
        let depth = frustum_depth(depths);
        files.push((
            "scene.glb".into(),
            Box::new(move |p: &Path| crate::outputs::write_bytes(p, &scene_glb(frames, wh, depth)?)),
        ));
    }
    if opts.has(ExportFormat::Colmap) {
        let (cameras, images, points) = colmap::model_text(frames, wh);
        files.push(("cameras.txt".into(), text(cameras)));
        files.push(("images.txt".into(), text(images)));
        files.push(("points3D.txt".into(), text(points)));
    }
    if opts.has(ExportFormat::Nerfstudio) {
        let doc = nerfstudio::transforms(frames, wh);
        files.push((
            "transforms.json".into(),
            text(crate::error::to_json("transforms.json", &doc)?),
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_original_intrinsics_undo_the_resize_and_crop() {
        // 640×480 at size 512: resized to 512×384, cropped to 512×384 (no crop), scale 0.8
        let m = InputMapping::of((640, 480), 512);
        assert_eq!(m.resized, (512, 384));
        let k = [[400.0, 0.0, 256.0], [0.0, 400.0, 192.0], [0.0, 0.0, 1.0]];
        let ko = m.k_original(&k);
        assert!((ko[0][0] - 500.0).abs() < 1e-9);
        // the network's principal point maps onto the original's: (256 + 0.5) / 0.8 − 0.5
        assert!((ko[0][2] - 320.125).abs() < 1e-9, "{}", ko[0][2]);
        // a 224 square crop of 640×480: resized 299×224, crop left 37
        let m = InputMapping::of((640, 480), 224);
        assert_eq!(m.crop_offset.1, 0);
        assert!(m.crop_offset.0 > 0);
    }
}
