//! The official network input size rule (DUSt3R's `load_images`): the resized size and the crop
//! box of an image for a network size. Shared by preprocessing (which resizes the pixels), the
//! prior (which resizes the prior maps the same way) and the refinement geometry (which maps
//! crops between the original and the network frame).

/// Python's `round(x)` for the non-negative values used here (ties to even).
fn py_round(x: f64) -> usize {
    x.round_ties_even().max(0.0) as usize
}

/// The long edge `_resize_pil_image` is asked for.
fn long_edge(w: usize, h: usize, size: usize) -> usize {
    if size == 224 {
        let (w, h) = (w as f64, h as f64);
        py_round(224.0 * (w / h).max(h / w))
    } else {
        size
    }
}

/// Resized `(W, H)` and crop box `(left, top, right, bottom)` (in resized pixels) for an image of
/// `w × h` pixels and target `size`. Pure arithmetic; it does not check that
/// the result is usable (the image preprocessing of the `huprior3r` crate does). `w`, `h` must be non-zero.
pub fn target_size(w: usize, h: usize, size: usize) -> ((usize, usize), (usize, usize, usize, usize)) {
    let l = long_edge(w, h, size);
    let s = w.max(h).max(1);
    // Python: int(round(x * long_edge_size / S)) — exact integer product, correctly rounded division.
    let rw = py_round((w * l) as f64 / s as f64);
    let rh = py_round((h * l) as f64 / s as f64);
    let (cx, cy) = (rw / 2, rh / 2);
    let crop = if size == 224 {
        let half = cx.min(cy);
        (cx - half, cy - half, cx + half, cy + half)
    } else {
        let halfw = ((2 * cx) / 16) * 8;
        let mut halfh = ((2 * cy) / 16) * 8;
        if rw == rh {
            // 3·halfw/4 with halfw a multiple of 8: always an integer, so PIL's box rounding is moot.
            halfh = 3 * halfw / 4;
        }
        (cx - halfw, cy - halfh, cx + halfw, cy + halfh)
    };
    ((rw, rh), crop)
}
