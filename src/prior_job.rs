//! Per-view prior preparation for the CLI: depth files → the hybrid prior (docs/model.md §11) →
//! network-resolution point maps, and the `huprior3r prior` job that writes them.

use std::path::{Path, PathBuf};

use crate::depth_io::load_depth;
use crate::error::{to_json, Error, Result};
use crate::outputs::{write_all_atomically, write_npy, FileWriter};
use huprior3r_core::HostTensor;
use huprior3r_geometry::prior::{
    hybrid_prior, resize_bilinear_map, resize_points_to_network, PriorReport, RansacParams,
};

/// Align3R's focal for Depth Anything V2 depths, used when no focal is given (docs/model.md §11).
pub const DEFAULT_FOCAL: f64 = 200.0;

/// How depth files are read and aligned. `Default`: NPY values as stored, no resizing, the
/// default RANSAC (1000 iterations, τ = 0.001, seed 0).
#[derive(Clone, Debug, Default)]
pub struct PriorOptions {
    /// Multiplier for PNG depth values (required for PNG) and NPY values (default 1).
    pub depth_scale: Option<f64>,
    /// Resize depth maps of another size than their image with bilinear interpolation instead
    /// of failing.
    pub resize_priors: bool,
    /// The RANSAC scale-and-shift fit of the mono depth to the SMPL depth.
    pub ransac: RansacParams,
}

/// The prior files of one view.
#[derive(Clone, Debug)]
pub struct ViewPriorFiles {
    /// The mono depth map (`.npy`, or a 16-bit PNG with a depth scale).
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
    /// The mono depth after the scale-and-shift fit, at the image's resolution.
    pub aligned: HostTensor,
    /// The mono prior's point map at the image's resolution, `[H0, W0, 3]`.
    pub pts_mono: HostTensor,
    /// The SMPL prior's point map at the image's resolution, `[H0, W0, 3]`.
    pub pts_smpl: HostTensor,
    /// The mono point map resized to the network, `[H, W, 3]`.
    pub pts_mono_net: HostTensor,
    /// The SMPL point map resized to the network, `[H, W, 3]`.
    pub pts_smpl_net: HostTensor,
    /// The fit, the focal and any resizing.
    pub report: PriorReport,
    /// Whether the focal was [`DEFAULT_FOCAL`] because none was given.
    pub focal_defaulted: bool,
}

/// Brings the depth map `d` (called `name` in errors) to the image's `(W0, H0)`: bilinear with
/// `resize_priors`, an error naming it and both sizes otherwise. Returns the original `(H, W)` if
/// resized.
fn depth_to_image(
    d: HostTensor,
    name: &str,
    (w0, h0): (usize, usize),
    opts: &PriorOptions,
) -> Result<(HostTensor, Option<(usize, usize)>)> {
    let &[h, w] = d.shape.as_slice() else {
        return Err(Error::input(
            name,
            format!("expected an H×W depth map, got shape {:?}", d.shape),
        ));
    };
    if (h, w) == (h0, w0) {
        return Ok((d, None));
    }
    if !opts.resize_priors {
        return Err(Error::Input {
            name: name.to_string(),
            msg: format!(
                "depth map is {w}×{h} but its image is {w0}×{h0} (W×H); pass --resize-priors to resize it bilinearly"
            ),
        });
    }
    Ok((resize_bilinear_map(&d, (h0, w0))?, Some((h, w))))
}

/// Steps 1–5 of docs/model.md §11 for one view whose image is `original = (W0, H0)`, resized to the
/// network as `load_image(.., size)` resizes the image.
pub fn prepare_view(
    files: &ViewPriorFiles,
    original: (usize, usize),
    size: usize,
    opts: &PriorOptions,
) -> Result<ViewPrior> {
    crate::validate::prior_options(opts.depth_scale, &opts.ransac)?;
    if let Some(f) = files.focal {
        crate::validate::focal("--focal", f)?;
    }
    let mono = load_depth(&files.mono, opts.depth_scale)?;
    let smpl = files
        .smpl
        .as_ref()
        .map(|p| load_depth(p, opts.depth_scale))
        .transpose()?;
    let mono_name = files.mono.display().to_string();
    let smpl_name = files.smpl.as_ref().map(|p| p.display().to_string());
    prepare_view_maps(
        (mono, &mono_name),
        smpl.zip(smpl_name.as_deref()),
        files.focal,
        original,
        size,
        opts,
    )
}

/// [`prepare_view`] on depth maps already in memory (`[H, W]`, each with the name its errors
/// use): the path of the Python package and of any embedder that has its depths as arrays.
pub fn prepare_view_maps(
    (mono, mono_name): (HostTensor, &str),
    smpl: Option<(HostTensor, &str)>,
    focal: Option<f64>,
    original: (usize, usize),
    size: usize,
    opts: &PriorOptions,
) -> Result<ViewPrior> {
    crate::validate::prior_options(opts.depth_scale, &opts.ransac)?;
    if let Some(f) = focal {
        crate::validate::focal("--focal", f)?;
    }
    let (mono, mono_resized) = depth_to_image(mono, mono_name, original, opts)?;
    if !mono.data.iter().any(|&d| d.is_finite() && d > 0.0) {
        // the fit would silently fall back to no prior at all
        return Err(Error::Input {
            name: mono_name.to_string(),
            msg: "mono depth has no finite positive value (all NaN, infinite, zero or negative): no prior can be built from it".into(),
        });
    }
    let smpl = match smpl {
        Some((d, name)) => depth_to_image(d, name, original, opts)?.0,
        None => HostTensor::zeros(&mono.shape),
    };
    let focal_defaulted = focal.is_none();
    let focal = focal.unwrap_or(DEFAULT_FOCAL);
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
        focal_defaulted,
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
    crate::validate::image_size(size)?;
    crate::validate::prior_options(opts.depth_scale, &opts.ransac)?;
    crate::validate::out_dir(out)?;
    crate::out_dir::check_not_locked(out)?;
    crate::decode::probe_image(image)?;
    let img = crate::preprocess::load_image(image, size)?;
    let vp = prepare_view(files, img.original, size, opts)?;
    let mut rep = report_json(&vp.report, vp.focal_defaulted);
    rep["image"] = serde_json::json!(image.display().to_string());
    rep["network_hw"] = serde_json::json!([img.true_shape.0, img.true_shape.1]);
    let json = to_json("prior.json", &rep)?;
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
            Box::new(move |p: &Path| std::fs::write(p, json.as_bytes()).map_err(|e| Error::io(p, e))),
        ),
    ];
    let _lock = crate::out_dir::OutputLock::acquire(out)?;
    write_all_atomically(out, files)?;
    Ok(format!("{}\nwrote {}", vp.report.line(), out.display()))
}
