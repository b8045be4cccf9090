//! Per-view prior preparation for the CLI: depth files → the hybrid prior (huprior3r.md §2) →
//! network-resolution point maps, and the `huprior3r prior` job that writes them.

use std::path::{Path, PathBuf};

use crate::depth_io::load_depth;
use crate::error::{Error, Result};
use crate::outputs::{write_all_atomically, write_npy, FileWriter};
use huprior3r_core::HostTensor;
use huprior3r_geometry::prior::{
    hybrid_prior, resize_bilinear_map, resize_points_to_network, PriorReport, RansacParams,
};

/// Align3R's focal for Depth Anything V2 depths, used when no focal is given (huprior3r.md §2).
pub const DEFAULT_FOCAL: f64 = 200.0;

/// How depth files are read and aligned.
#[derive(Clone, Debug)]
pub struct PriorOptions {
    /// Multiplier for PNG depth values (required for PNG) and NPY values (default 1).
    pub depth_scale: Option<f64>,
    /// Resize depth maps of another size than their image with bilinear interpolation instead
    /// of failing.
    pub resize_priors: bool,
    pub ransac: RansacParams,
}

/// The prior files of one view.
#[derive(Clone, Debug)]
pub struct ViewPriorFiles {
    pub mono: PathBuf,
    /// `None`: no human prior (an all-zero SMPL depth: no body, S = 1, B = 0).
    pub smpl: Option<PathBuf>,
    /// `None`: [`DEFAULT_FOCAL`].
    pub focal: Option<f64>,
}

/// A view's prior at full and at network resolution.
pub struct ViewPrior {
    /// The SMPL depth at the image's resolution (0 = no body): the refinement mask.
    pub d_smpl: HostTensor,
    pub aligned: HostTensor,
    pub pts_mono: HostTensor,
    pub pts_smpl: HostTensor,
    pub pts_mono_net: HostTensor,
    pub pts_smpl_net: HostTensor,
    pub report: PriorReport,
    pub focal_defaulted: bool,
}

/// Loads a depth map and brings it to the image's `(W0, H0)`: bilinear with `resize_priors`, an
/// error naming the file and both sizes otherwise. Returns the original `(H, W)` if resized.
fn depth_at(
    path: &Path,
    (w0, h0): (usize, usize),
    opts: &PriorOptions,
) -> Result<(HostTensor, Option<(usize, usize)>)> {
    let d = load_depth(path, opts.depth_scale)?;
    let (h, w) = (d.shape[0], d.shape[1]);
    if (h, w) == (h0, w0) {
        return Ok((d, None));
    }
    if !opts.resize_priors {
        return Err(Error::Input {
            name: path.display().to_string(),
            msg: format!(
                "depth map is {w}×{h} but its image is {w0}×{h0} (W×H); pass --resize-priors to resize it bilinearly"
            ),
        });
    }
    Ok((resize_bilinear_map(&d, (h0, w0))?, Some((h, w))))
}

/// Steps 1–5 of huprior3r.md §2 for one view whose image is `original = (W0, H0)`, resized to the
/// network as `load_image(.., size)` resizes the image.
pub fn prepare_view(
    files: &ViewPriorFiles,
    original: (usize, usize),
    size: usize,
    opts: &PriorOptions,
) -> Result<ViewPrior> {
    if let Some(f) = files.focal {
        if !(f.is_finite() && f > 0.0) {
            return Err(Error::Input {
                name: "--focal".into(),
                msg: format!("focal {f} must be a positive number of pixels"),
            });
        }
    }
    let (mono, mono_resized) = depth_at(&files.mono, original, opts)?;
    let smpl = match &files.smpl {
        Some(p) => depth_at(p, original, opts)?.0,
        None => HostTensor::zeros(&mono.shape),
    };
    let focal = files.focal.unwrap_or(DEFAULT_FOCAL);
    let hp = hybrid_prior(&mono, &smpl, focal, &opts.ransac)?;
    let pts_mono_net = resize_points_to_network(&hp.pts_mono, size)?;
    let pts_smpl_net = resize_points_to_network(&hp.pts_smpl, size)?;
    Ok(ViewPrior {
        d_smpl: smpl,
        report: PriorReport {
            fit: hp.fit.clone(),
            focal,
            mono_resized_from: mono_resized,
        },
        aligned: hp.aligned,
        pts_mono: hp.pts_mono,
        pts_smpl: hp.pts_smpl,
        pts_mono_net,
        pts_smpl_net,
        focal_defaulted: files.focal.is_none(),
    })
}

/// The report of one view as JSON.
pub fn report_json(r: &PriorReport, focal_defaulted: bool) -> serde_json::Value {
    serde_json::json!({
        "S": r.fit.s,
        "B": r.fit.b,
        "inlier_ratio": r.fit.inlier_ratio,
        "fallback": r.fit.fallback.name(),
        "n_valid": r.fit.n_valid,
        "n_invalid": r.fit.n_invalid,
        "focal": r.focal,
        "focal_defaulted": focal_defaulted,
        "mono_resized_from_hw": r.mono_resized_from.map(|(h, w)| [h, w]),
    })
}

/// `huprior3r prior`: writes `aligned_depth.npy`, `pts_mono.npy`, `pts_smpl.npy` (full
/// resolution), `pts_mono_net.npy`, `pts_smpl_net.npy` (network resolution) and `prior.json`.
pub fn run_prior_job(
    image: &Path,
    files: &ViewPriorFiles,
    size: usize,
    opts: &PriorOptions,
    out: &Path,
) -> Result<String> {
    let img = crate::preprocess::load_image(image, size)?;
    let vp = prepare_view(files, img.original, size, opts)?;
    let mut rep = report_json(&vp.report, vp.focal_defaulted);
    rep["image"] = serde_json::json!(image.display().to_string());
    rep["network_hw"] = serde_json::json!([img.true_shape.0, img.true_shape.1]);
    let json = serde_json::to_string_pretty(&rep).map_err(|e| Error::Other(e.to_string()))?;
    let files: Vec<(String, FileWriter)> = vec![
        (
            "aligned_depth.npy".into(),
            Box::new(|p: &Path| write_npy(p, &vp.aligned)),
        ),
        ("pts_mono.npy".into(), Box::new(|p: &Path| write_npy(p, &vp.pts_mono))),
        ("pts_smpl.npy".into(), Box::new(|p: &Path| write_npy(p, &vp.pts_smpl))),
        (
            "pts_mono_net.npy".into(),
            Box::new(|p: &Path| write_npy(p, &vp.pts_mono_net)),
        ),
        (
            "pts_smpl_net.npy".into(),
            Box::new(|p: &Path| write_npy(p, &vp.pts_smpl_net)),
        ),
        (
            "prior.json".into(),
            Box::new(move |p: &Path| {
                std::fs::write(p, json.as_bytes()).map_err(|e| Error::Io {
                    path: p.display().to_string(),
                    source: e,
                })
            }),
        ),
    ];
    write_all_atomically(out, files)?;
    Ok(format!("{}\nwrote {}", vp.report.line(), out.display()))
}
