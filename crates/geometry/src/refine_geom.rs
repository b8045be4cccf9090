//! Geometry of the human-centric refinement (docs/model.md §13): the trigger, the crop box at
//! original and network resolution, the network-resolution mask and the paste-back of the refined
//! crop into the global maps. Plain f64 CPU code; nothing here touches the GPU.
//!
//! Coordinates. Original-resolution pixels are `u ∈ [0, W0)`, `v ∈ [0, H0)`; a pixel `(u, v)`
//! covers the square `[u, u+1) × [v, v+1)` and its centre is `(u + 0.5, v + 0.5)`. Network pixels
//! `(i, j) ∈ [0, W) × [0, H)` are those of the preprocessed (resized + centre-cropped) image of
//! docs/model.md §2.1. The preprocessing maps continuous coordinates by
//! `x_n = x·W_r/W0 − off_x`, `y_n = y·H_r/H0 − off_y`, with `(W_r, H_r)` the resized size and
//! `(off_x, off_y)` the crop's top-left corner, both from [`crate::frame_size::target_size`].
//! Every box is `[x0, y0, x1, y1]`, end exclusive.
//!
//! Arithmetic. Products of integers are formed before the division (`(x·W_r)/W0`), so a mapped
//! integer coordinate whose exact image is an integer comes out exact and `floor`/`ceil` never
//! pick up a spurious pixel from rounding noise there.
//!
//! Errors: every function that takes slices checks their lengths against the sizes it is given
//! (and boxes against their frames) and returns [`Error::Input`] instead of panicking.

use crate::error::{Error, Result};
use crate::frame_size::target_size;

/// The `refine.*` settings of docs/model.md §13.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RefineParams {
    /// A view triggers only when its mask box covers strictly less than this fraction of the frame.
    pub area_frac: f64,
    /// A view triggers only when its mask has at least this many pixels.
    pub min_pixels: usize,
    /// Each side of the mask box grows by `margin × box size` along its axis.
    pub margin: f64,
    /// Radius `r` of the `(2r+1)²` square dilation of the network-resolution mask.
    pub dilate: usize,
}

impl Default for RefineParams {
    fn default() -> Self {
        RefineParams {
            area_frac: 0.25,
            min_pixels: 64,
            margin: 0.1,
            dilate: 2,
        }
    }
}

/// The crop of one view, at both resolutions (`[x0, y0, x1, y1]`, end exclusive).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CropBox {
    /// At original resolution (`W0 × H0`): the network box mapped back, rounded to nearest.
    pub orig: [usize; 4],
    /// At network resolution (`W × H`): the snapped-outward, clamped box.
    pub net: [usize; 4],
}

fn err(name: &str, msg: impl Into<String>) -> Error {
    Error::Input {
        name: name.to_string(),
        msg: msg.into(),
    }
}

/// Checked `a·b·c` for buffer sizes.
fn len3(a: usize, b: usize, c: usize, name: &str) -> Result<usize> {
    a.checked_mul(b)
        .and_then(|x| x.checked_mul(c))
        .ok_or_else(|| err(name, format!("size {a}×{b}×{c} overflows")))
}

fn check_len(name: &str, got: usize, w: usize, h: usize, c: usize) -> Result<()> {
    let want = len3(w, h, c, name)?;
    if got != want {
        return Err(err(name, format!("has {got} elements, expected {h}×{w}×{c} = {want}")));
    }
    Ok(())
}

fn check_box(name: &str, b: [usize; 4], w: usize, h: usize) -> Result<()> {
    let [x0, y0, x1, y1] = b;
    if !(x0 < x1 && y0 < y1 && x1 <= w && y1 <= h) {
        return Err(err(name, format!("box {b:?} is empty or not inside the {w}×{h} frame")));
    }
    Ok(())
}

/// The original → network mapping of the preprocessing (docs/model.md §2.1) for one image.
#[derive(Clone, Copy, Debug)]
struct NetMap {
    w0: usize,
    h0: usize,
    /// Resized size `(W_r, H_r)`.
    rw: usize,
    rh: usize,
    /// Crop offset `(off_x, off_y)` in resized pixels.
    ox: usize,
    oy: usize,
    /// Network size `(W, H)` = crop size.
    nw: usize,
    nh: usize,
}

impl NetMap {
    /// Checks that `(net_w, net_h)` is the crop size `target_size` gives for this image and size.
    fn new(w0: usize, h0: usize, size: usize, net: (usize, usize)) -> Result<NetMap> {
        if w0 == 0 || h0 == 0 {
            return Err(err("refine frame", format!("frame {w0}×{h0} is empty")));
        }
        if size == 0 {
            return Err(err("refine frame", "image size 0"));
        }
        let ((rw, rh), (l, t, r, b)) = target_size(w0, h0, size);
        let (nw, nh) = net;
        if r < l || b < t || (r - l, b - t) != (nw, nh) || nw == 0 || nh == 0 {
            return Err(err(
                "refine frame",
                format!(
                    "network size {nw}×{nh} is not the crop {}×{} that size {size} gives for a \
                     {w0}×{h0} image",
                    r.saturating_sub(l),
                    b.saturating_sub(t)
                ),
            ));
        }
        Ok(NetMap {
            w0,
            h0,
            rw,
            rh,
            ox: l,
            oy: t,
            nw,
            nh,
        })
    }

    /// `x_n = x·W_r/W0 − off_x` (product first, then the division).
    fn x_to_net(&self, x: f64) -> f64 {
        x * self.rw as f64 / self.w0 as f64 - self.ox as f64
    }

    fn y_to_net(&self, y: f64) -> f64 {
        y * self.rh as f64 / self.h0 as f64 - self.oy as f64
    }

    /// `x = (x_n + off_x)·W0/W_r` for an integer network coordinate (exact integer product,
    /// one correctly rounded division).
    fn x_to_orig(&self, xn: usize) -> f64 {
        ((xn + self.ox) * self.w0) as f64 / self.rw as f64
    }

    fn y_to_orig(&self, yn: usize) -> f64 {
        ((yn + self.oy) * self.h0) as f64 / self.rh as f64
    }

    /// Network column of the original pixel column `u`'s centre, if it falls inside the crop:
    /// `floor((u + 0.5)·W_r/W0 − off_x)`, computed as `((2u+1)·W_r)/(2·W0) − off_x`.
    fn col_of_centre(&self, u: usize) -> Option<usize> {
        let x = ((2 * u + 1) * self.rw) as f64 / (2 * self.w0) as f64 - self.ox as f64;
        (x >= 0.0 && x < self.nw as f64).then(|| (x.floor() as usize).min(self.nw - 1))
    }

    fn row_of_centre(&self, v: usize) -> Option<usize> {
        let y = ((2 * v + 1) * self.rh) as f64 / (2 * self.h0) as f64 - self.oy as f64;
        (y >= 0.0 && y < self.nh as f64).then(|| (y.floor() as usize).min(self.nh - 1))
    }
}

/// The mask box `[min u, max u + 1) × [min v, max v + 1)` of a `[H0, W0]` row-major mask, or
/// `None` when the mask is empty.
pub fn mask_box(mask: &[bool], w0: usize, h0: usize) -> Result<Option<[usize; 4]>> {
    check_len("refine mask", mask.len(), w0, h0, 1)?;
    let mut b: Option<[usize; 4]> = None;
    for v in 0..h0 {
        let row = &mask[v * w0..(v + 1) * w0];
        let (Some(first), Some(last)) = (row.iter().position(|&m| m), row.iter().rposition(|&m| m)) else {
            continue;
        };
        b = Some(match b {
            None => [first, v, last + 1, v + 1],
            Some([x0, y0, x1, _]) => [x0.min(first), y0, x1.max(last + 1), v + 1],
        });
    }
    Ok(b)
}

/// Whether a view triggers refinement (docs/model.md §13.1): its mask box area divided by
/// `W0·H0` is strictly below `area_frac` (the quotient is formed in f64, as the reference does)
/// and the mask has at least `min_pixels` pixels. An empty mask never triggers.
pub fn triggers(mask: &[bool], w0: usize, h0: usize, p: &RefineParams) -> Result<bool> {
    let Some([x0, y0, x1, y1]) = mask_box(mask, w0, h0)? else {
        return Ok(false);
    };
    let area = ((x1 - x0) * (y1 - y0)) as f64;
    let frac = area / (w0 as f64 * h0 as f64);
    let count = mask.iter().filter(|&&m| m).count();
    Ok(frac < p.area_frac && count >= p.min_pixels)
}

/// The real-valued crop box at original resolution, before any mapping or rounding
/// (docs/model.md §13.2, steps 1–4), as `[x0, y0, x1, y1]` in f64:
///
/// 1. each side grows by `margin × (box size along that axis)` (so the width becomes
///    `(1 + 2·margin)·w`);
/// 2. the smaller dimension grows symmetrically about the box centre until `w : h = W : H`
///    (the network aspect; the other dimension is kept, so nothing shrinks);
/// 3. per axis, a low-side overflow `lo < 0` shifts the interval up by `−lo`, then a high-side
///    overflow `hi > W0` shifts it down by `hi − W0` (low side first, then high side);
/// 4. the interval is intersected with `[0, W0]` (only bites when the box is longer than the
///    frame; then the aspect breaks).
///
/// Reading of the spec: "the box size" in step 1 is the mask box size (end-exclusive extent), and
/// the aspect of step 2 is measured in original pixels.
pub fn frame_box(
    mask_box: [usize; 4],
    (w0, h0): (usize, usize),
    (net_w, net_h): (usize, usize),
    p: &RefineParams,
) -> Result<[f64; 4]> {
    check_box("refine mask box", mask_box, w0, h0)?;
    if net_w == 0 || net_h == 0 {
        return Err(err("refine frame", format!("network size {net_w}×{net_h} is empty")));
    }
    if !(p.margin.is_finite() && p.margin >= 0.0) {
        return Err(err("refine.margin", format!("{} is not a finite value ≥ 0", p.margin)));
    }
    let [x0, y0, x1, y1] = mask_box.map(|v| v as f64);
    let (bw, bh) = (x1 - x0, y1 - y0);
    let (mut w, mut h) = (bw * (1.0 + 2.0 * p.margin), bh * (1.0 + 2.0 * p.margin));
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let (nw, nh) = (net_w as f64, net_h as f64);
    // Compare w/h with W/H without dividing.
    if w * nh < h * nw {
        w = h * nw / nh;
    } else if w * nh > h * nw {
        h = w * nh / nw;
    }
    let fit = |c: f64, len: f64, frame: f64| -> (f64, f64) {
        let (mut lo, mut hi) = (c - len / 2.0, c + len / 2.0);
        if lo < 0.0 {
            hi -= lo;
            lo = 0.0;
        }
        if hi > frame {
            lo -= hi - frame;
            hi = frame;
        }
        (lo.max(0.0), hi.min(frame))
    };
    let (ax0, ax1) = fit(cx, w, w0 as f64);
    let (ay0, ay1) = fit(cy, h, h0 as f64);
    Ok([ax0, ay0, ax1, ay1])
}

/// The crop box of one view (docs/model.md §13.2).
///
/// `mask_box` is [`mask_box`]'s result at `W0 × H0`; `size` the preprocessing size and
/// `(net_w, net_h)` the network input size it gives (checked against
/// [`crate::frame_size::target_size`]). Steps: [`frame_box`] (all real-valued), then each corner
/// maps to network pixels with `x_n = x·W_r/W0 − off_x` (y likewise) and snaps outward —
/// `floor` for `x0, y0`, `ceil` for `x1, y1` — and the result is clamped to `[0, W] × [0, H]`.
/// The original-resolution box maps that integer network box back with
/// `x = (x_n + off_x)·W0/W_r` and rounds to the nearest pixel (ties to even, Python's `round`),
/// clamped to `[0, W0] × [0, H0]`; should a degenerate upscale round an axis to zero length, the
/// end is moved out by one pixel (the start back by one at the frame's end) so the crop is never
/// empty.
///
/// Errors: a mask box that is empty or outside the frame, a network size that is not the crop
/// size of the preprocessing, or a crop that lies entirely outside the network crop (possible only
/// for a mask in the strip the centre crop cuts away).
pub fn crop_box(
    mask_box: [usize; 4],
    (w0, h0): (usize, usize),
    size: usize,
    (net_w, net_h): (usize, usize),
    p: &RefineParams,
) -> Result<CropBox> {
    let m = NetMap::new(w0, h0, size, (net_w, net_h))?;
    let [fx0, fy0, fx1, fy1] = frame_box(mask_box, (w0, h0), (net_w, net_h), p)?;
    let snap_lo = |v: f64, hi: usize| -> usize { v.floor().clamp(0.0, hi as f64) as usize };
    let snap_hi = |v: f64, hi: usize| -> usize { v.ceil().clamp(0.0, hi as f64) as usize };
    let net = [
        snap_lo(m.x_to_net(fx0), net_w),
        snap_lo(m.y_to_net(fy0), net_h),
        snap_hi(m.x_to_net(fx1), net_w),
        snap_hi(m.y_to_net(fy1), net_h),
    ];
    if net[0] >= net[2] || net[1] >= net[3] {
        return Err(err(
            "refine crop box",
            format!(
                "crop {:?} of the {w0}×{h0} frame falls outside the {net_w}×{net_h} network crop",
                [fx0, fy0, fx1, fy1]
            ),
        ));
    }
    let round = |v: f64, hi: usize| -> usize { v.round_ties_even().clamp(0.0, hi as f64) as usize };
    let nonempty = |lo: usize, hi: usize, frame: usize| -> (usize, usize) {
        if hi > lo {
            (lo, hi)
        } else if lo < frame {
            (lo, lo + 1)
        } else {
            (frame - 1, frame)
        }
    };
    let (ox0, ox1) = nonempty(round(m.x_to_orig(net[0]), w0), round(m.x_to_orig(net[2]), w0), w0);
    let (oy0, oy1) = nonempty(round(m.y_to_orig(net[1]), h0), round(m.y_to_orig(net[3]), h0), h0);
    Ok(CropBox {
        orig: [ox0, oy0, ox1, oy1],
        net,
    })
}

/// The network-resolution mask `[H, W]` (row-major) of a `[H0, W0]` original mask (docs/model.md
/// §13.5): network pixel `(i, j)` is set when the centre `(u + 0.5, v + 0.5)` of any
/// set original pixel maps (with the preprocessing's resize + crop) into `[i, i+1) × [j, j+1)`;
/// centres that land in the cropped-away strips are dropped. The result is then dilated with a
/// `(2r+1)²` square (`r = dilate`), clipped at the frame border.
///
/// When the preprocessing upscales, network pixels between mapped centres stay unset before the
/// dilation (the spec's rule taken literally).
pub fn network_mask(
    mask: &[bool],
    (w0, h0): (usize, usize),
    size: usize,
    (net_w, net_h): (usize, usize),
    dilate: usize,
) -> Result<Vec<bool>> {
    check_len("refine mask", mask.len(), w0, h0, 1)?;
    let m = NetMap::new(w0, h0, size, (net_w, net_h))?;
    let cols: Vec<Option<usize>> = (0..w0).map(|u| m.col_of_centre(u)).collect();
    let mut base = vec![false; net_w * net_h];
    for v in 0..h0 {
        let Some(j) = m.row_of_centre(v) else {
            continue;
        };
        for (u, col) in cols.iter().enumerate() {
            if let (true, Some(i)) = (mask[v * w0 + u], col) {
                base[j * net_w + i] = true;
            }
        }
    }
    Ok(dilate_square(&base, net_w, net_h, dilate))
}

/// Square `(2r+1)²` dilation of a `[h, w]` mask (separable: rows, then columns).
fn dilate_square(m: &[bool], w: usize, h: usize, r: usize) -> Vec<bool> {
    if r == 0 {
        return m.to_vec();
    }
    let mut rows = vec![false; w * h];
    for j in 0..h {
        for i in 0..w {
            let (a, b) = (i.saturating_sub(r), (i + r).min(w - 1));
            rows[j * w + i] = m[j * w + a..=j * w + b].iter().any(|&x| x);
        }
    }
    let mut out = vec![false; w * h];
    for j in 0..h {
        let (a, b) = (j.saturating_sub(r), (j + r).min(h - 1));
        for i in 0..w {
            out[j * w + i] = (a..=b).any(|jj| rows[jj * w + i]);
        }
    }
    out
}

/// Bilinear resize of a `[h, w, c]` channels-last map to `[oh, ow, c]`, as PyTorch's
/// `F.interpolate(mode='bilinear', align_corners=False, antialias=False)`: the source coordinate
/// of output column `x` is `(x + 0.5)·w/ow − 0.5`, clamped below at 0; `x0 = floor`,
/// `x1 = min(x0 + 1, w − 1)` (edge clamp), `λ = src − x0`; rows likewise; the value is
/// `(1−λy)((1−λx)a + λx·b) + λy((1−λx)c + λx·d)` in f64, where a term with weight exactly 0 is
/// skipped (so a non-finite neighbour with zero weight does not leak in). Equal sizes return a
/// bit-identical copy.
pub fn bilinear_resize(src: &[f32], (w, h): (usize, usize), c: usize, (ow, oh): (usize, usize)) -> Result<Vec<f32>> {
    if w == 0 || h == 0 || c == 0 || ow == 0 || oh == 0 {
        return Err(err("bilinear resize", format!("empty size: {w}×{h}×{c} → {ow}×{oh}")));
    }
    check_len("bilinear resize source", src.len(), w, h, c)?;
    let out_len = len3(ow, oh, c, "bilinear resize output")?;
    if (w, h) == (ow, oh) {
        return Ok(src.to_vec());
    }
    // (index 0, index 1, weight of index 1) per output coordinate.
    let taps = |n_in: usize, n_out: usize| -> Vec<(usize, usize, f64)> {
        let scale = n_in as f64 / n_out as f64;
        (0..n_out)
            .map(|x| {
                let s = ((x as f64 + 0.5) * scale - 0.5).max(0.0);
                let i0 = (s.floor() as usize).min(n_in - 1);
                let i1 = (i0 + 1).min(n_in - 1);
                (i0, i1, s - i0 as f64)
            })
            .collect()
    };
    let (tx, ty) = (taps(w, ow), taps(h, oh));
    let mut out = Vec::with_capacity(out_len);
    for &(y0, y1, ly) in &ty {
        for &(x0, x1, lx) in &tx {
            for k in 0..c {
                let at = |y: usize, x: usize| src[(y * w + x) * c + k] as f64;
                let row = |y: usize| -> f64 {
                    if lx == 0.0 {
                        at(y, x0)
                    } else {
                        (1.0 - lx) * at(y, x0) + lx * at(y, x1)
                    }
                };
                let v = if ly == 0.0 {
                    row(y0)
                } else {
                    (1.0 - ly) * row(y0) + ly * row(y1)
                };
                out.push(v as f32);
            }
        }
    }
    Ok(out)
}

/// Paste the refined crop into the global maps of one view (docs/model.md §13.5).
///
/// `global_pts` is `[H, W, 3]`, `global_conf` `[H, W]`, `mask_net` `[H, W]` (the dilated
/// [`network_mask`]), all at network size `(net_w, net_h)`; `crop_pts` / `crop_conf` are the
/// refined `[Hc, Wc, 3]` / `[Hc, Wc]` maps with `(crop_w, crop_h) = (Wc, Hc)`. The crop maps are
/// resized to the box size `(x1−x0) × (y1−y0)` with [`bilinear_resize`] (confidence as linear
/// values) and written over the global maps at every pixel of `box_net ∩ mask_net`; every other
/// element is left untouched. All sizes are checked before anything is written.
#[allow(clippy::too_many_arguments)]
pub fn paste_back(
    global_pts: &mut [f32],
    global_conf: &mut [f32],
    (net_w, net_h): (usize, usize),
    box_net: [usize; 4],
    crop_pts: &[f32],
    crop_conf: &[f32],
    (crop_w, crop_h): (usize, usize),
    mask_net: &[bool],
) -> Result<()> {
    check_len("paste-back global points", global_pts.len(), net_w, net_h, 3)?;
    check_len("paste-back global confidence", global_conf.len(), net_w, net_h, 1)?;
    check_len("paste-back mask", mask_net.len(), net_w, net_h, 1)?;
    check_len("paste-back crop points", crop_pts.len(), crop_w, crop_h, 3)?;
    check_len("paste-back crop confidence", crop_conf.len(), crop_w, crop_h, 1)?;
    check_box("paste-back box", box_net, net_w, net_h)?;
    let [x0, y0, x1, y1] = box_net;
    let (bw, bh) = (x1 - x0, y1 - y0);
    let pts = bilinear_resize(crop_pts, (crop_w, crop_h), 3, (bw, bh))?;
    let conf = bilinear_resize(crop_conf, (crop_w, crop_h), 1, (bw, bh))?;
    for j in 0..bh {
        for i in 0..bw {
            let g = (y0 + j) * net_w + (x0 + i);
            if !mask_net[g] {
                continue;
            }
            let s = j * bw + i;
            global_pts[3 * g..3 * g + 3].copy_from_slice(&pts[3 * s..3 * s + 3]);
            global_conf[g] = conf[s];
        }
    }
    Ok(())
}
