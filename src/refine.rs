//! The human-centric refinement of a pair (docs/model.md §13): the SMPL mask of each view → the
//! trigger → a crop box about the body → the crop of the original pixels and priors, with the
//! global pass's points as guide → the refinement pass → the crop's points pasted back into the
//! global prediction under the dilated mask. Everything it reads comes from the pair's decoded
//! frames and priors; nothing is read from disk.

use crate::error::{Error, Result};
use crate::frame::Frame;
use crate::pair_options::{PairOptions, RefineMode};
use crate::preprocess::crop_resize_normalised;
use crate::prior_job::ViewPrior;
use huprior3r_core::HostTensor;
use huprior3r_geometry::prior::crop_priors;
use huprior3r_geometry::refine_geom::{crop_box, mask_box, network_mask, paste_back, triggers, CropBox};
use huprior3r_model::{Network, PairOutput, PairPriors, RefineInputs};

/// One refined view: whether it triggered on its own, and its crop box.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RefinedView {
    /// Whether this view alone met the trigger (with [`RefineMode::On`] a pair refines anyway).
    pub triggered: bool,
    /// The crop at original and at network resolution.
    pub crop: CropBox,
}

/// Refines the pair when `opts.refine` and the triggers say so and the model can: returns the
/// pasted-back output (with the crops, pasted maps and boxes as intermediates) and the boxes, or
/// `None` when the pair should run unrefined. `net_priors` are the views' network-resolution
/// prior maps.
pub(crate) fn refine_pair(
    model: &Network,
    views: [(&Frame, &ViewPrior); 2],
    net_priors: &PairPriors,
    opts: &PairOptions,
) -> Result<Option<(PairOutput, [RefinedView; 2])>> {
    if opts.refine == RefineMode::Off {
        return Ok(None);
    }
    let params = &opts.refine_params;
    let masks: Vec<Vec<bool>> = views
        .iter()
        .map(|(_, p)| p.d_smpl.data.iter().map(|&d| d > 0.0).collect())
        .collect();
    let mut trig = [false; 2];
    for (v, (f, _)) in views.iter().enumerate() {
        let (w0, h0) = f.original();
        trig[v] = triggers(&masks[v], w0, h0, params)?;
    }
    let go = match opts.refine {
        RefineMode::On => {
            for (v, m) in masks.iter().enumerate() {
                if !m.iter().any(|&x| x) {
                    return Err(Error::input(
                        format!("view{} SMPL depth", v + 1),
                        "--refine on, but this view has no body (empty mask)",
                    ));
                }
            }
            if !model.has_refine() {
                return Err(Error::input(
                    "--refine on",
                    "this checkpoint has no refinement network (no ref.* tensors)",
                ));
            }
            true
        }
        RefineMode::Auto => trig[0] && trig[1] && model.has_refine(),
        RefineMode::Off => false,
    };
    if !go {
        return Ok(None);
    }
    let global = model.global_pass(
        views[0].0.tensor(),
        views[1].0.tensor(),
        Some(net_priors),
        opts.dump_intermediates,
    )?;
    let mut boxes = Vec::new();
    let mut imgs = Vec::new();
    let mut monos = Vec::new();
    let mut smpls = Vec::new();
    let mut guides = Vec::new();
    for (v, (frame, prior)) in views.iter().enumerate() {
        let (w0, h0) = frame.original();
        let (nh, nw) = frame.true_shape();
        let mb = mask_box(&masks[v], w0, h0)?
            .ok_or_else(|| Error::input(format!("view{} SMPL depth", v + 1), "no body pixel to refine around"))?;
        let cb = crop_box(mb, (w0, h0), frame.mapping.size, (nw, nh), params)?;
        imgs.push(crop_resize_normalised(&frame.rgb, cb.orig, (nw, nh))?);
        let (m, s) = crop_priors(&prior.aligned, &prior.d_smpl, prior.report.focal, cb.orig, (nw, nh))?;
        monos.push(m);
        smpls.push(s);
        let pts = if v == 0 {
            &global.out.pts3d
        } else {
            &global.out.pts3d_in_other_view
        };
        guides.push(model.point_guide(pts, cb.net, (nh, nw))?);
        boxes.push(cb);
    }
    let pop2 = |mut v: Vec<HostTensor>| {
        let b = v.pop().expect("two views");
        [v.pop().expect("two views"), b]
    };
    let inputs = RefineInputs {
        img: pop2(imgs),
        priors: PairPriors {
            pts_mono: pop2(monos),
            pts_smpl: pop2(smpls),
        },
        pts_point: pop2(guides),
    };
    let refined = model.refine_pair(&global, &inputs, false)?;
    let mut out = global.out;
    let crops = [
        (&refined.pts3d, &refined.conf, "view1.pts3d", "view1.conf"),
        (
            &refined.pts3d_in_other_view,
            &refined.conf2,
            "view2.pts3d_in_other_view",
            "view2.conf",
        ),
    ];
    for (v, (frame, _)) in views.iter().enumerate() {
        let (nh, nw) = frame.true_shape();
        let (mut pts, mut conf) = if v == 0 {
            (out.pts3d.clone(), out.conf.clone())
        } else {
            (out.pts3d_in_other_view.clone(), out.conf2.clone())
        };
        let mnet = network_mask(&masks[v], frame.original(), frame.mapping.size, (nw, nh), params.dilate)?;
        let (cp, cc, pn, cn) = crops[v];
        paste_back(
            &mut pts.data,
            &mut conf.data,
            (nw, nh),
            boxes[v].net,
            &cp.data,
            &cc.data,
            (nw, nh),
            &mnet,
        )?;
        let vn = v + 1;
        out.intermediates.push((format!("{pn}_pasted"), pts));
        out.intermediates.push((format!("{cn}_pasted"), conf));
        out.intermediates.push((format!("refine.{pn}_crop"), cp.clone()));
        out.intermediates.push((format!("refine.{cn}_crop"), cc.clone()));
        let as_t = |b: [usize; 4]| HostTensor::new(&[4], b.iter().map(|&x| x as f32).collect());
        out.intermediates
            .push((format!("refine.view{vn}.box_net"), as_t(boxes[v].net)?));
        out.intermediates
            .push((format!("refine.view{vn}.box_orig"), as_t(boxes[v].orig)?));
    }
    let rv = |v: usize| RefinedView {
        triggered: trig[v],
        crop: boxes[v],
    };
    Ok(Some((out, [rv(0), rv(1)])))
}
