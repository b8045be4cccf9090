//! Refinement geometry (docs/model.md §13): trigger, crop box, network mask, paste-back, bilinear.

use huprior3r::preprocess::target_size;
use huprior3r_geometry::refine_geom::{
    bilinear_resize, crop_box, frame_box, mask_box, network_mask, paste_back, triggers, RefineParams,
};

/// A `[h, w]` mask with the rectangle `[x0, x1) × [y0, y1)` set.
fn rect_mask(w: usize, h: usize, b: [usize; 4]) -> Vec<bool> {
    let mut m = vec![false; w * h];
    for y in b[1]..b[3] {
        for x in b[0]..b[2] {
            m[y * w + x] = true;
        }
    }
    m
}

fn net_size(w0: usize, h0: usize, size: usize) -> (usize, usize) {
    let (_, (l, t, r, b)) = target_size(w0, h0, size);
    (r - l, b - t)
}

fn close(a: [f64; 4], b: [f64; 4]) -> bool {
    a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-9)
}

#[test]
fn mask_box_and_empty() {
    let mut m = vec![false; 8 * 5];
    assert_eq!(mask_box(&m, 8, 5).unwrap(), None);
    assert!(!triggers(&m, 8, 5, &RefineParams::default()).unwrap());
    m[8 + 6] = true;
    m[3 * 8 + 2] = true;
    assert_eq!(mask_box(&m, 8, 5).unwrap(), Some([2, 1, 7, 4]));
    assert!(mask_box(&m, 8, 4).is_err());
    assert!(triggers(&m, 7, 5, &RefineParams::default()).is_err());
}

#[test]
fn trigger_rules() {
    let p = RefineParams::default();
    let (w, h) = (128, 96); // 12288 px; 0.25 of it = 3072
                            // tiny box, 100 px
    assert!(triggers(&rect_mask(w, h, [10, 10, 20, 20]), w, h, &p).unwrap());
    // 64-pixel minimum: 63 px no, 64 px yes
    assert!(!triggers(&rect_mask(w, h, [10, 10, 19, 17]), w, h, &p).unwrap());
    assert!(triggers(&rect_mask(w, h, [10, 10, 18, 18]), w, h, &p).unwrap());
    // a sparse mask: box large enough but only 63 pixels set
    let mut sparse = vec![false; w * h];
    for k in 0..63 {
        sparse[(k % 40 + 5) * w + k + 3] = true;
    }
    assert!(!triggers(&sparse, w, h, &p).unwrap());
    // large box (0.39 of the frame)
    assert!(!triggers(&rect_mask(w, h, [0, 0, 80, 60]), w, h, &p).unwrap());
    // exactly at the threshold (64×48 = 3072 = 0.25): strict, so no; one column less: yes
    assert!(!triggers(&rect_mask(w, h, [30, 20, 94, 68]), w, h, &p).unwrap());
    assert!(triggers(&rect_mask(w, h, [30, 20, 93, 68]), w, h, &p).unwrap());
    // the box, not the pixel count, is what the area rule measures
    let mut corners = vec![false; w * h];
    for (x, y) in [(0, 0), (127, 95)] {
        corners[y * w + x] = true;
    }
    for k in 0..70 {
        corners[40 * w + k] = true;
    }
    assert!(!triggers(&corners, w, h, &p).unwrap());
    let loose = RefineParams { area_frac: 1.01, ..p };
    assert!(triggers(&corners, w, h, &loose).unwrap());
}

#[test]
fn crop_box_worked_example() {
    // 640×480 at 512 → 512×384, scale 0.8, no crop offset; aspect 4:3.
    let (w0, h0, size) = (640, 480, 512);
    let net = net_size(w0, h0, size);
    assert_eq!(net, (512, 384));
    let p = RefineParams::default();
    let mb = [300, 200, 340, 260]; // 40×60 → margins 48×72 → width grows to 96
    let fb = frame_box(mb, (w0, h0), net, &p).unwrap();
    assert!(close(fb, [272.0, 194.0, 368.0, 266.0]), "{fb:?}");
    let cb = crop_box(mb, (w0, h0), size, net, &p).unwrap();
    // ×0.8: [217.6, 155.2, 294.4, 212.8] → floor/ceil
    assert_eq!(cb.net, [217, 155, 295, 213]);
    // /0.8: [271.25, 193.75, 368.75, 266.25] → nearest
    assert_eq!(cb.orig, [271, 194, 369, 266]);
}

#[test]
fn margins_applied() {
    let (w0, h0) = (640, 480);
    let net = (512, 384);
    let p = RefineParams::default();
    // wide box: the margin alone sets the width, the height follows the aspect
    let fb = frame_box([100, 100, 200, 110], (w0, h0), net, &p).unwrap();
    assert!(close(fb, [90.0, 60.0, 210.0, 150.0]), "{fb:?}");
    // tall box: the margin sets the height
    let fb = frame_box([300, 100, 330, 200], (w0, h0), net, &p).unwrap();
    assert!(close(fb, [235.0, 90.0, 395.0, 210.0]), "{fb:?}");
    // zero margin, box already at the aspect: unchanged
    let p0 = RefineParams { margin: 0.0, ..p };
    let fb = frame_box([40, 30, 80, 60], (w0, h0), net, &p0).unwrap();
    assert!(close(fb, [40.0, 30.0, 80.0, 60.0]), "{fb:?}");
    // margin 0.5 doubles each dimension
    let p5 = RefineParams { margin: 0.5, ..p };
    let fb = frame_box([40, 30, 80, 60], (w0, h0), net, &p5).unwrap();
    assert!(close(fb, [20.0, 15.0, 100.0, 75.0]), "{fb:?}");
    let bad = RefineParams { margin: -0.1, ..p };
    assert!(frame_box([40, 30, 80, 60], (w0, h0), net, &bad).is_err());
}

#[test]
fn masks_touching_each_border_are_shifted_inside() {
    let (w0, h0, size) = (640, 480, 512);
    let net = net_size(w0, h0, size);
    let p = RefineParams::default();
    // 40×60 mask → a 96×72 box wherever it is
    let cases = [
        ([0, 200, 40, 260], [0.0, 194.0, 96.0, 266.0]),       // left
        ([600, 200, 640, 260], [544.0, 194.0, 640.0, 266.0]), // right
        ([300, 0, 340, 60], [272.0, 0.0, 368.0, 72.0]),       // top
        ([300, 420, 340, 480], [272.0, 408.0, 368.0, 480.0]), // bottom
        ([0, 0, 40, 60], [0.0, 0.0, 96.0, 72.0]),             // corner
        ([600, 420, 640, 480], [544.0, 408.0, 640.0, 480.0]), // opposite corner
    ];
    for (mb, want) in cases {
        let fb = frame_box(mb, (w0, h0), net, &p).unwrap();
        assert!(close(fb, want), "{mb:?}: {fb:?}");
        let cb = crop_box(mb, (w0, h0), size, net, &p).unwrap();
        let [x0, y0, x1, y1] = cb.orig;
        assert!(x0 <= mb[0] && y0 <= mb[1] && x1 >= mb[2] && y1 >= mb[3], "{cb:?}");
        assert!(x1 <= w0 && y1 <= h0);
        assert!(cb.net[2] <= net.0 && cb.net[3] <= net.1);
    }
}

#[test]
fn nearly_whole_frame_gives_the_frame() {
    let p = RefineParams::default();
    // 640×480: aspect equals the network's; box = frame at both resolutions
    let cb = crop_box([1, 1, 639, 479], (640, 480), 512, (512, 384), &p).unwrap();
    assert_eq!(cb.net, [0, 0, 512, 384]);
    assert_eq!(cb.orig, [0, 0, 640, 480]);
    // 1000×700 at 512 → resized 512×358, cropped to 512×352 at y offset 3 (anisotropic: the
    // frame's aspect 1.4286 ≠ 512:352). The box is the frame; in the network it is clamped to the
    // crop and the orig box is the visible part: (0+3)·700/358 = 5.87 → 6, 355·700/358 = 694.1.
    let (w0, h0) = (1000, 700);
    assert_eq!(target_size(w0, h0, 512), ((512, 358), (0, 3, 512, 355)));
    let fb = frame_box([2, 2, 998, 698], (w0, h0), (512, 352), &p).unwrap();
    assert!(close(fb, [0.0, 0.0, 1000.0, 700.0]), "{fb:?}");
    let cb = crop_box([2, 2, 998, 698], (w0, h0), 512, (512, 352), &p).unwrap();
    assert_eq!(cb.net, [0, 0, 512, 352]);
    assert_eq!(cb.orig, [0, 6, 1000, 694]);
}

#[test]
fn one_pixel_wide_mask() {
    let p = RefineParams::default();
    let (w0, h0, size) = (640, 480, 512);
    let net = net_size(w0, h0, size);
    let mb = [300, 100, 301, 300];
    let fb = frame_box(mb, (w0, h0), net, &p).unwrap();
    // height 200·1.2 = 240 about y = 200; width 240·4/3 = 320 about x = 300.5
    assert!(close(fb, [140.5, 80.0, 460.5, 320.0]), "{fb:?}");
    let cb = crop_box(mb, (w0, h0), size, net, &p).unwrap();
    assert_eq!(cb.net, [112, 64, 369, 256]); // 112.4 → 112, 368.4 → 369
    assert_eq!(cb.orig, [140, 80, 461, 320]); // 140, 461.25
                                              // a 1×1 mask: the box is 1.2×1.2 grown to 1.6×1.2
    let cb = crop_box([10, 10, 11, 11], (w0, h0), size, net, &p).unwrap();
    assert!(cb.net[2] > cb.net[0] && cb.net[3] > cb.net[1]);
    assert!(cb.orig[0] <= 10 && cb.orig[2] >= 11 && cb.orig[1] <= 10 && cb.orig[3] >= 11);
}

/// Deterministic pseudo-random numbers.
struct Lcg(u64);
impl Lcg {
    fn next(&mut self, n: usize) -> usize {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 33) as usize) % n
    }
}

#[test]
fn crop_box_invariants_over_many_boxes() {
    let p = RefineParams::default();
    let mut rng = Lcg(7);
    // frames: downscale, upscale with a crop offset, portrait, 224 square crop
    let frames = [
        (640, 480, 512),
        (1000, 700, 512),
        (48, 32, 64),
        (300, 533, 512),
        (320, 240, 224),
        (1920, 1080, 512),
    ];
    for (w0, h0, size) in frames {
        let ((rw, rh), (ox, oy, _, _)) = target_size(w0, h0, size);
        let net = net_size(w0, h0, size);
        let (sx, sy) = (rw as f64 / w0 as f64, rh as f64 / h0 as f64);
        for _ in 0..400 {
            let bw = 1 + rng.next(w0 / 3);
            let bh = 1 + rng.next(h0 / 3);
            let x0 = rng.next(w0 - bw + 1);
            let y0 = rng.next(h0 - bh + 1);
            let mb = [x0, y0, x0 + bw, y0 + bh];
            let fb = frame_box(mb, (w0, h0), net, &p).unwrap();
            // inside the frame, containing the mask box with its margins (where they fit)
            assert!(fb[0] >= 0.0 && fb[1] >= 0.0 && fb[2] <= w0 as f64 && fb[3] <= h0 as f64);
            assert!(fb[0] <= mb[0] as f64 && fb[2] >= mb[2] as f64);
            assert!(fb[1] <= mb[1] as f64 && fb[3] >= mb[3] as f64);
            let (fw, fh) = (fb[2] - fb[0], fb[3] - fb[1]);
            assert!(fw + 1e-9 >= (bw as f64 * 1.2).min(w0 as f64));
            assert!(fh + 1e-9 >= (bh as f64 * 1.2).min(h0 as f64));
            // aspect W:H whenever the box fits the frame on both axes
            if fw < w0 as f64 - 1e-9 && fh < h0 as f64 - 1e-9 {
                let want = net.0 as f64 / net.1 as f64;
                assert!((fw / fh - want).abs() < 1e-9 * want, "{mb:?} {fb:?}");
            }
            let Ok(cb) = crop_box(mb, (w0, h0), size, net, &p) else {
                // only possible when the whole box lies in the strip the centre crop removes
                let xn = [fb[0] * sx - ox as f64, fb[2] * sx - ox as f64];
                let yn = [fb[1] * sy - oy as f64, fb[3] * sy - oy as f64];
                assert!(xn[1] <= 0.0 || xn[0] >= net.0 as f64 || yn[1] <= 0.0 || yn[0] >= net.1 as f64);
                continue;
            };
            let [n0, m0, n1, m1] = cb.net;
            assert!(n0 < n1 && m0 < m1 && n1 <= net.0 && m1 <= net.1, "{cb:?}");
            // contains the mapped mask box (clamped to the network frame)
            let map_x = |x: usize| x as f64 * sx - ox as f64;
            let map_y = |y: usize| y as f64 * sy - oy as f64;
            let clamp = |v: f64, hi: usize| v.clamp(0.0, hi as f64);
            assert!(n0 as f64 <= clamp(map_x(mb[0]), net.0) + 1e-9);
            assert!(m0 as f64 <= clamp(map_y(mb[1]), net.1) + 1e-9);
            assert!(n1 as f64 >= clamp(map_x(mb[2]), net.0) - 1e-9);
            assert!(m1 as f64 >= clamp(map_y(mb[3]), net.1) - 1e-9);
            // and it is the tightest integer box around the mapped frame box
            let fx = |x: f64| x * sx - ox as f64;
            let fy = |y: f64| y * sy - oy as f64;
            assert!(n0 as f64 > clamp(fx(fb[0]), net.0) - 1.0 && n0 as f64 <= fx(fb[0]).max(0.0));
            assert!((n1 as f64) < clamp(fx(fb[2]), net.0) + 1.0 && n1 as f64 >= fx(fb[2]).min(net.0 as f64));
            assert!(m0 as f64 > clamp(fy(fb[1]), net.1) - 1.0 && m0 as f64 <= fy(fb[1]).max(0.0));
            assert!((m1 as f64) < clamp(fy(fb[3]), net.1) + 1.0 && m1 as f64 >= fy(fb[3]).min(net.1 as f64));
            // orig box: inside the frame, non-empty, and maps back onto the network box to
            // within half an original pixel (one pixel where rounding collapsed an axis of a
            // sub-pixel network box and the end was moved out to keep the crop non-empty)
            let [o0, p0, o1, p1] = cb.orig;
            assert!(o0 < o1 && p0 < p1 && o1 <= w0 && p1 <= h0, "{cb:?}");
            let widened = |lo: usize, hi: usize, n: usize, s: f64| hi - lo == 1 && (n as f64) < s;
            let tol_x = if widened(o0, o1, n1 - n0, sx) { sx } else { 0.5 * sx } + 1e-9;
            let tol_y = if widened(p0, p1, m1 - m0, sy) { sy } else { 0.5 * sy } + 1e-9;
            assert!((map_x(o0) - n0 as f64).abs() <= tol_x, "{cb:?}");
            assert!((map_x(o1) - n1 as f64).abs() <= tol_x, "{cb:?}");
            assert!((map_y(p0) - m0 as f64).abs() <= tol_y, "{cb:?}");
            assert!((map_y(p1) - m1 as f64).abs() <= tol_y, "{cb:?}");
        }
    }
}

#[test]
fn crop_box_bad_inputs() {
    let p = RefineParams::default();
    // network size that is not the preprocessing crop
    assert!(crop_box([1, 1, 5, 5], (640, 480), 512, (512, 288), &p).is_err());
    // empty or out-of-frame mask box
    assert!(crop_box([5, 1, 5, 5], (640, 480), 512, (512, 384), &p).is_err());
    assert!(crop_box([1, 1, 641, 5], (640, 480), 512, (512, 384), &p).is_err());
    // empty frame
    assert!(crop_box([0, 0, 1, 1], (0, 480), 512, (512, 384), &p).is_err());
}

#[test]
fn network_mask_single_pixel_and_dilation() {
    // 128×96 at 64 → 64×48, scale 0.5: pixel (10, 20) has centre (10.5, 20.5) → (5.25, 10.25)
    let (w0, h0, size, net) = (128, 96, 64, (64, 48));
    assert_eq!(net_size(w0, h0, size), net);
    let mut m = vec![false; w0 * h0];
    m[20 * w0 + 10] = true;
    let n0 = network_mask(&m, (w0, h0), size, net, 0).unwrap();
    let set: Vec<usize> = (0..n0.len()).filter(|&k| n0[k]).collect();
    assert_eq!(set, vec![10 * 64 + 5]);
    let n2 = network_mask(&m, (w0, h0), size, net, 2).unwrap();
    for j in 0..48 {
        for i in 0..64 {
            let want = (3..=7).contains(&i) && (8..=12).contains(&j);
            assert_eq!(n2[j * 64 + i], want, "({i}, {j})");
        }
    }
    // at the corner the dilation is clipped: 3×3
    let mut c = vec![false; w0 * h0];
    c[0] = true;
    let nc = network_mask(&c, (w0, h0), size, net, 2).unwrap();
    assert_eq!(nc.iter().filter(|&&x| x).count(), 9);
    assert!(nc[0] && nc[2 * 64 + 2] && !nc[3]);
    // upscale with a crop offset: 48×32 at 64 → 64×43 cropped to rows 5..37 (64×32)
    assert_eq!(target_size(48, 32, 64), ((64, 43), (0, 5, 64, 37)));
    let mut u = vec![false; 48 * 32];
    u[0] = true; // row centre 0.5·43/32 − 5 < 0: dropped
    u[10 * 48] = true; // (0.5·64/48, 10.5·43/32 − 5) = (0.67, 9.11) → (0, 9)
    let nu = network_mask(&u, (48, 32), 64, (64, 32), 0).unwrap();
    let set: Vec<usize> = (0..nu.len()).filter(|&k| nu[k]).collect();
    assert_eq!(set, vec![9 * 64]);
    // bad sizes
    assert!(network_mask(&u, (48, 31), 64, (64, 32), 0).is_err());
    assert!(network_mask(&u, (48, 32), 64, (64, 31), 0).is_err());
}

#[test]
fn bilinear_resize_hand_values() {
    // 2 → 4 (upscale): src x = (x+0.5)/2 − 0.5 = −0.25→0, 0.25, 0.75, 1.25→edge
    let r = bilinear_resize(&[0.0, 1.0], (2, 1), 1, (4, 1)).unwrap();
    assert_eq!(r, vec![0.0, 0.25, 0.75, 1.0]);
    // 4 → 2 (downscale, no antialias): src x = 0.5, 2.5
    let r = bilinear_resize(&[0.0, 1.0, 2.0, 3.0], (4, 1), 1, (2, 1)).unwrap();
    assert_eq!(r, vec![0.5, 2.5]);
    // 2×2 → 3×3 with two channels (second = 10 × first): coordinates 0, 0.5, 1 on each axis
    let src = [0.0, 0.0, 1.0, 10.0, 2.0, 20.0, 3.0, 30.0];
    let r = bilinear_resize(&src, (2, 2), 2, (3, 3)).unwrap();
    let want = [0.0, 0.5, 1.0, 1.0, 1.5, 2.0, 2.0, 2.5, 3.0];
    for k in 0..9 {
        assert!((r[2 * k] - want[k]).abs() < 1e-6, "{r:?}");
        assert!((r[2 * k + 1] - 10.0 * want[k]).abs() < 1e-5, "{r:?}");
    }
    // 3 → 2: scale 1.5, src x = 0.25, 1.75
    let r = bilinear_resize(&[1.0, 3.0, 7.0], (3, 1), 1, (2, 1)).unwrap();
    assert!((r[0] - 1.5).abs() < 1e-6 && (r[1] - 6.0).abs() < 1e-6, "{r:?}");
    // identity: bit-identical, NaN included
    let src = [1.5f32, f32::NAN, -0.0, 3.25, f32::INFINITY, 7.0];
    let r = bilinear_resize(&src, (3, 2), 1, (3, 2)).unwrap();
    assert!(src.iter().zip(&r).all(|(a, b)| a.to_bits() == b.to_bits()));
    // bad sizes
    assert!(bilinear_resize(&src, (4, 2), 1, (3, 2)).is_err());
    assert!(bilinear_resize(&src, (3, 2), 1, (0, 2)).is_err());
}

#[test]
fn paste_back_touches_only_box_and_mask() {
    let (w0, h0, size) = (128, 96, 64);
    let net = (64, 48);
    let p = RefineParams::default();
    let m = rect_mask(w0, h0, [40, 30, 56, 60]);
    let mb = mask_box(&m, w0, h0).unwrap().unwrap();
    let cb = crop_box(mb, (w0, h0), size, net, &p).unwrap();
    let mn = network_mask(&m, (w0, h0), size, net, p.dilate).unwrap();
    let n = net.0 * net.1;
    let g_pts: Vec<f32> = (0..3 * n).map(|k| (k as f32).sin()).collect();
    let g_conf: Vec<f32> = (0..n).map(|k| 1.0 + (k % 7) as f32).collect();
    let c_pts: Vec<f32> = (0..3 * n).map(|k| 100.0 + (k as f32 * 0.37).cos()).collect();
    let c_conf: Vec<f32> = (0..n).map(|k| 50.0 + (k % 11) as f32).collect();
    let (mut pts, mut conf) = (g_pts.clone(), g_conf.clone());
    paste_back(&mut pts, &mut conf, net, cb.net, &c_pts, &c_conf, net, &mn).unwrap();
    let [x0, y0, x1, y1] = cb.net;
    let (bw, bh) = (x1 - x0, y1 - y0);
    let rp = bilinear_resize(&c_pts, net, 3, (bw, bh)).unwrap();
    let rc = bilinear_resize(&c_conf, net, 1, (bw, bh)).unwrap();
    let mut written = 0;
    for j in 0..net.1 {
        for i in 0..net.0 {
            let g = j * net.0 + i;
            let inside = (x0..x1).contains(&i) && (y0..y1).contains(&j) && mn[g];
            if inside {
                written += 1;
                let s = (j - y0) * bw + (i - x0);
                assert_eq!(&pts[3 * g..3 * g + 3], &rp[3 * s..3 * s + 3]);
                assert_eq!(conf[g], rc[s]);
                assert!(conf[g] >= 50.0);
            } else {
                for k in 0..3 {
                    assert_eq!(pts[3 * g + k].to_bits(), g_pts[3 * g + k].to_bits());
                }
                assert_eq!(conf[g].to_bits(), g_conf[g].to_bits());
            }
        }
    }
    // the 8×15 network mask dilated by 2 lies inside the box: 12×19 pixels written
    assert_eq!(written, 12 * 19);
    // a mask that spills outside the box is cut to the box
    let all = vec![true; n];
    let (mut pts, mut conf) = (g_pts.clone(), g_conf.clone());
    paste_back(&mut pts, &mut conf, net, [1, 2, 5, 4], &c_pts, &c_conf, net, &all).unwrap();
    let changed = (0..n).filter(|&g| conf[g] != g_conf[g]).count();
    assert_eq!(changed, 4 * 2);
    // bad sizes and boxes: errors, nothing written
    let (mut pts, mut conf) = (g_pts.clone(), g_conf.clone());
    assert!(paste_back(&mut pts, &mut conf, net, [0, 0, 65, 4], &c_pts, &c_conf, net, &all).is_err());
    assert!(paste_back(&mut pts, &mut conf, net, [3, 0, 3, 4], &c_pts, &c_conf, net, &all).is_err());
    assert!(paste_back(&mut pts, &mut conf, net, cb.net, &c_pts[1..], &c_conf, net, &all).is_err());
    assert!(paste_back(&mut pts, &mut conf, net, cb.net, &c_pts, &c_conf, (64, 47), &all).is_err());
    assert!(paste_back(&mut pts, &mut conf, net, cb.net, &c_pts, &c_conf, net, &all[1..]).is_err());
    assert!(paste_back(&mut pts[3..], &mut conf, net, cb.net, &c_pts, &c_conf, net, &all).is_err());
    assert_eq!(pts, g_pts);
    assert_eq!(conf, g_conf);
}
