//! `init_from_pts3d` and the Adam global alignment (docs/pipeline.md §2.1, §2.2, §2.5), see the module
//! doc of `align` for the loss, parametrisation and determinism.

use super::geometry::{mat_mul, mat_vec, quat_grad, quat_to_rot, rot_to_quat, transpose, Mat3, Sim3};
use super::init::{register, Init};
use super::{signed_expm1, signed_log1p, AlignOptions, Alignment, Lanes, Store, View, ViewData};
use crate::error::{Error, Result};

const BETA1: f64 = 0.9;
const BETA2: f64 = 0.9;
const EPS: f64 = 1e-8;

/// Per-pixel variables of one frame: log-depth and its Adam moments.
pub(crate) struct FrameVars {
    pub logd: Vec<f32>,
    m: Vec<f32>,
    v: Vec<f32>,
}

/// All optimisation variables.
pub(crate) struct Params {
    /// Per frame [qx, qy, qz, qw, τx, τy, τz], then per edge [q(4), τ(3), λ], then the focal
    /// parameter(s) 20·ln f (one if shared).
    pub small: Vec<f64>,
    pub frames: Vec<FrameVars>,
    pub n: usize,
    pub e: usize,
    pub shared_focal: bool,
}

impl Params {
    fn fo(&self) -> usize {
        7 * self.n + 8 * self.e
    }
    fn focal_idx(&self, n: usize) -> usize {
        self.fo() + if self.shared_focal { 0 } else { n }
    }
    pub fn focal(&self, n: usize) -> f64 {
        (self.small[self.focal_idx(n)] / 20.0).exp()
    }
    pub fn frame_pose(&self, n: usize) -> (Mat3, [f64; 3]) {
        let p = &self.small[7 * n..7 * n + 7];
        let r = quat_to_rot([p[0], p[1], p[2], p[3]]);
        (r, [signed_expm1(p[4]), signed_expm1(p[5]), signed_expm1(p[6])])
    }
    fn mean_lambda(&self) -> f64 {
        (0..self.e).map(|k| self.small[7 * self.n + 8 * k + 7]).sum::<f64>() / self.e as f64
    }
    /// (σ_e, R_e, T_e).
    pub fn edge_pose(&self, k: usize, base_scale: f64) -> (f64, Mat3, [f64; 3]) {
        let o = 7 * self.n + 8 * k;
        let p = &self.small[o..o + 8];
        let sigma = (p[7] - self.mean_lambda() + base_scale.ln()).exp();
        let r = quat_to_rot([p[0], p[1], p[2], p[3]]);
        (sigma, r, [signed_expm1(p[4]), signed_expm1(p[5]), signed_expm1(p[6])])
    }
    fn c2w(&self, n: usize) -> [[f64; 4]; 4] {
        let (r, t) = self.frame_pose(n);
        [
            [r[0][0], r[0][1], r[0][2], t[0]],
            [r[1][0], r[1][1], r[1][2], t[1]],
            [r[2][0], r[2][1], r[2][2], t[2]],
            [0.0, 0.0, 0.0, 1.0],
        ]
    }
}

/// DUSt3R `init_from_pts3d` (+ MonST3R's shared focal = mean of the per-frame focals).
pub(crate) fn init_params(store: &Store, opts: &AlignOptions, init: &Init) -> Result<Params> {
    let (n, e) = (store.n_frames, store.edges.len());
    let mut small = vec![0.0; 7 * n + 8 * e + if opts.shared_focal { 1 } else { n }];
    let mut lam = Vec::with_capacity(e);
    for (k, &(i, j)) in store.edges.iter().enumerate() {
        let sim = register(store, 2 * k, &init.pts3d[i])
            .ok_or_else(|| Error::input("pairs", format!("degenerate prediction for pair ({i}, {j})")))?;
        // A registration that is not a proper similarity (a degenerate, e.g. untrained, prediction)
        // starts from the identity instead of poisoning the parameters with NaN.
        let proper = sim.s.is_finite()
            && sim.s > 0.0
            && sim.t.iter().all(|x| x.is_finite())
            && sim.r.iter().flatten().all(|x| x.is_finite());
        let sim = if proper { sim } else { super::geometry::Sim3::identity() };
        let o = 7 * n + 8 * k;
        small[o..o + 4].copy_from_slice(&rot_to_quat(&sim.r));
        for d in 0..3 {
            small[o + 4 + d] = signed_log1p(sim.t[d] / sim.s);
        }
        small[o + 7] = sim.s.ln();
        lam.push(sim.s.ln());
    }
    let s_factor = (opts.base_scale.ln() - lam.iter().sum::<f64>() / e as f64).exp();
    let mut frames = Vec::with_capacity(n);
    for f in 0..n {
        let c = &init.c2w[f];
        let r: Mat3 = [
            [c[0][0], c[0][1], c[0][2]],
            [c[1][0], c[1][1], c[1][2]],
            [c[2][0], c[2][1], c[2][2]],
        ];
        let t = [c[0][3] * s_factor, c[1][3] * s_factor, c[2][3] * s_factor];
        small[7 * f..7 * f + 4].copy_from_slice(&rot_to_quat(&r));
        for d in 0..3 {
            small[7 * f + 4 + d] = signed_log1p(t[d]);
        }
        // depth = z of c2w⁻¹ · (s_factor · pts3d); log with nan/−inf → 0 (DUSt3R nan_to_num)
        let rt = transpose(&r);
        let logd: Vec<f32> = init.pts3d[f]
            .iter()
            .map(|p| {
                let q = [
                    p[0] as f64 * s_factor - t[0],
                    p[1] as f64 * s_factor - t[1],
                    p[2] as f64 * s_factor - t[2],
                ];
                let z = rt[2][0] * q[0] + rt[2][1] * q[1] + rt[2][2] * q[2];
                let l = z.ln();
                if l.is_finite() {
                    l as f32
                } else {
                    0.0
                }
            })
            .collect();
        let hw = logd.len();
        frames.push(FrameVars {
            logd,
            m: vec![0.0; hw],
            v: vec![0.0; hw],
        });
    }
    let fo = 7 * n + 8 * e;
    if opts.shared_focal {
        let mean = init.focals.iter().sum::<f64>() / n as f64;
        small[fo] = 20.0 * mean.ln();
    } else {
        for f in 0..n {
            small[fo + f] = 20.0 * init.focals[f].ln();
        }
    }
    Ok(Params {
        small,
        frames,
        n,
        e,
        shared_focal: opts.shared_focal,
    })
}

/// One observation's reduction: Σ w‖r‖, Σ g xᵀ (row-major 3×3), Σ g.
#[derive(Clone, Copy, Default)]
struct ObsOut {
    loss: f64,
    ga: [f64; 9],
    gb: [f64; 3],
}

struct FrameOut {
    obs: Vec<ObsOut>,
    /// Σ (g_x P_x + g_y P_y) over the frame.
    focal_sum: f64,
}

/// What a frame pass needs of one observation: its view index and affine (A, b) mapping the
/// prediction into camera n's frame at the current parameters.
#[derive(Clone, Copy)]
struct ObsJob {
    view: usize,
    a: [f32; 9],
    b: [f32; 3],
}

/// Rows per tile. The frame pass walks a frame in tiles and runs every observation over a tile
/// before moving on, so the tile's camera points and gradients (6 f32 per pixel: 48 KB at
/// W = 512) stay in cache while each observation's view streams from memory once.
const TILE_ROWS: usize = 4;

/// A residual component bounded by this has an f32 square sum far from overflow: below it the
/// norm is taken in f32 (vectorised); above it (degenerate initialisations reach 1e27) in f64.
const F32_NORM_SAFE: f64 = 1e18;

/// `exp(x)` for f32 in plain arithmetic, so that loops over it vectorise (libm's `expf` is a
/// call per element): Cody–Waite reduction by ln 2, a degree-6 Taylor polynomial on
/// |r| ≤ ln2/2 (truncation < 2e-8 relative), scaling by 2ⁿ through the exponent bits. Accurate
/// to a few ulp in the normal range (gradual underflow below); NaN stays NaN, overflow gives +inf.
#[inline(always)]
fn exp_f32(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const LN2_HI: f32 = 0.693_145_75;
    const LN2_LO: f32 = 1.428_606_8e-6;
    // round to nearest through the 1.5·2²³ shifter (no SSE4.1 roundps needed)
    const SHIFT: f32 = 12_582_912.0;
    // clamping keeps 2ⁿ's two factors normal; beyond it the true result is inf / below f32's range
    let xc = x.clamp(-104.0, 89.0);
    let t = xc * LOG2E + SHIFT;
    // n sits in the shifter's low mantissa bits: no float → int conversion (which would not vectorise)
    let n = t.to_bits() as i32 - SHIFT.to_bits() as i32;
    let nf = t - SHIFT;
    let r = (xc - nf * LN2_HI) - nf * LN2_LO;
    let p = 1.0 + r * (1.0 + r * (0.5 + r * (1.0 / 6.0 + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (1.0 / 720.0))))));
    // 2ⁿ for n in [−150, 129] as 2^(n>>1) · 2^(n−(n>>1)), both factors normal
    let (n1, n2) = (n >> 1, n - (n >> 1));
    let e = |k: i32| f32::from_bits(((k + 127) as u32) << 23);
    // NaN: clamp keeps it, and it propagates through p
    p * e(n1) * e(n2)
}

/// Per-thread scratch of one tile: camera points and their gradients.
#[derive(Clone)]
struct Scratch {
    px: Vec<f32>,
    py: Vec<f32>,
    pz: Vec<f32>,
    gx: Vec<f32>,
    gy: Vec<f32>,
    gz: Vec<f32>,
    /// One row's log-depth gradient.
    grow: Vec<f32>,
}

impl Scratch {
    fn new(n: usize) -> Self {
        let z = || vec![0f32; n];
        Scratch {
            px: z(),
            py: z(),
            pz: z(),
            gx: z(),
            gy: z(),
            gz: z(),
            grow: z(),
        }
    }
}

/// Adam step info for the per-pixel variables (None = gradient only).
#[derive(Clone, Copy)]
struct AdamStep {
    lr: f64,
    bc1: f64,
    bc2: f64,
}

const LANES: usize = 8;

/// A stored coordinate: f32, or f16 bits (u16). The loads are called only from the SIMD kernels,
/// whose target features (AVX2 + F16C, AVX-512F) they need.
pub(crate) trait Elem: Copy + Send + Sync + 'static {
    fn to_f32(self) -> f32;
    /// # Safety
    /// 8 readable elements at `p`; the caller has AVX2 and F16C.
    #[cfg(target_arch = "x86_64")]
    unsafe fn load8(p: *const Self) -> std::arch::x86_64::__m256;
    /// # Safety
    /// 16 readable elements at `p`; the caller has AVX-512F.
    #[cfg(target_arch = "x86_64")]
    unsafe fn load16(p: *const Self) -> std::arch::x86_64::__m512;
}

impl Elem for f32 {
    #[inline(always)]
    fn to_f32(self) -> f32 {
        self
    }
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    unsafe fn load8(p: *const f32) -> std::arch::x86_64::__m256 {
        unsafe { std::arch::x86_64::_mm256_loadu_ps(p) }
    }
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    unsafe fn load16(p: *const f32) -> std::arch::x86_64::__m512 {
        unsafe { std::arch::x86_64::_mm512_loadu_ps(p) }
    }
}

impl Elem for u16 {
    #[inline(always)]
    fn to_f32(self) -> f32 {
        half::f16::from_bits(self).to_f32()
    }
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    unsafe fn load8(p: *const u16) -> std::arch::x86_64::__m256 {
        use std::arch::x86_64::*;
        unsafe { _mm256_cvtph_ps(_mm_loadu_si128(p as *const __m128i)) }
    }
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    unsafe fn load16(p: *const u16) -> std::arch::x86_64::__m512 {
        use std::arch::x86_64::*;
        unsafe { _mm512_cvtph_ps(_mm256_loadu_si256(p as *const __m256i)) }
    }
}

/// f32 lane partials of one observation over one image row:
/// `[w‖r‖, (g xᵀ) row-major (9), g (3)]`.
type RowSums = [[f32; LANES]; 13];

/// `‖(dx, dy, dz)‖` squared in f64, for residuals whose f32 squares could overflow.
#[inline(always)]
fn norm3_f64(dx: f32, dy: f32, dz: f32) -> f32 {
    let (x, y, z) = (dx as f64, dy as f64, dz as f64);
    (x * x + y * y + z * z).sqrt() as f32
}

/// One row-kernel call: an observation's view pixels `q0..q0 + n` against tile pixels
/// `t0..t0 + n`, the affine (A, b) on stored coordinates and the loss scale.
#[derive(Clone, Copy)]
struct RowCall {
    q0: usize,
    t0: usize,
    n: usize,
    a: [f32; 9],
    b: [f32; 3],
    scale: f32,
}

impl RowCall {
    /// The view's x, y, z, w over this call's pixels.
    #[inline(always)]
    fn view<'v, T>(&self, v: &'v Lanes<T>) -> [&'v [T]; 4] {
        let r = self.q0..self.q0 + self.n;
        [&v.xs[r.clone()], &v.ys[r.clone()], &v.zs[r.clone()], &v.wt[r]]
    }
}

/// One observation over `n` pixels: view pixels `q0..q0 + n`, tile pixels `t0..t0 + n`. Adds the
/// residual gradient into the tile's g and returns the row's lane partials. `F32_NORM` picks the
/// f32 norm (callers check [`F32_NORM_SAFE`]); both forms give ‖r‖ to f32 rounding.
#[inline(always)]
fn obs_row_body<T: Elem, const F32_NORM: bool>(v: &Lanes<T>, c: RowCall, s: &mut Scratch) -> RowSums {
    let mut acc: RowSums = [[0f32; LANES]; 13];
    obs_row_from::<T, F32_NORM>(v, c, s, 0, &mut acc);
    acc
}

/// [`obs_row_body`] from pixel `from` on (a multiple of LANES, or the tail), into `acc`.
#[inline(always)]
fn obs_row_from<T: Elem, const F32_NORM: bool>(
    v: &Lanes<T>,
    c: RowCall,
    s: &mut Scratch,
    from: usize,
    acc: &mut RowSums,
) {
    let RowCall { t0, n, a, b, scale, .. } = c;
    let [xs, ys, zs, wt] = c.view(v);
    let (px, py, pz) = (&s.px[t0..t0 + n], &s.py[t0..t0 + n], &s.pz[t0..t0 + n]);
    let (gxs, gys, gzs) = (&mut s.gx[t0..t0 + n], &mut s.gy[t0..t0 + n], &mut s.gz[t0..t0 + n]);
    // a macro, not a closure: the lane body must inline into the vectorised loop
    macro_rules! lane {
        ($k:expr, $l:expr) => {{
            let (k, l) = ($k, $l);
            let (x, y, z, wk) = (xs[k].to_f32(), ys[k].to_f32(), zs[k].to_f32(), wt[k].to_f32());
            let dx = px[k] - (a[0] * x + a[1] * y + a[2] * z + b[0]);
            let dy = py[k] - (a[3] * x + a[4] * y + a[5] * z + b[1]);
            let dz = pz[k] - (a[6] * x + a[7] * y + a[8] * z + b[2]);
            let nrm = if F32_NORM {
                (dx * dx + dy * dy + dz * dz).sqrt()
            } else {
                norm3_f64(dx, dy, dz)
            };
            let c = scale * wk / nrm.max(1e-30);
            let (gx, gy, gz) = (c * dx, c * dy, c * dz);
            gxs[k] += gx;
            gys[k] += gy;
            gzs[k] += gz;
            acc[0][l] += wk * nrm;
            acc[1][l] += gx * x;
            acc[2][l] += gx * y;
            acc[3][l] += gx * z;
            acc[4][l] += gy * x;
            acc[5][l] += gy * y;
            acc[6][l] += gy * z;
            acc[7][l] += gz * x;
            acc[8][l] += gz * y;
            acc[9][l] += gz * z;
            acc[10][l] += gx;
            acc[11][l] += gy;
            acc[12][l] += gz;
        }};
    }
    let body = n / LANES * LANES;
    let mut k = from;
    while k < body {
        for l in 0..LANES {
            lane!(k + l, l);
        }
        k += LANES;
    }
    while k < n {
        lane!(k, 0);
        k += 1;
    }
}

/// The row kernel in AVX-512 (16 pixels per vector, FMA, `rsqrt14` + one Newton step in place of
/// sqrt and divide: ‖r‖ and 1/‖r‖ to ~1 ulp of f32). Not bit-equal to [`obs_row_body`] (a test
/// bounds the difference); the same bits on every AVX-512 CPU, as rsqrt14 is exactly specified.
/// Lanes l and l + 8 are summed into partial l; the tail (< 16 pixels) is the generic code.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,f16c,fma,avx512f")]
fn obs_row_avx512<T: Elem, const F32_NORM: bool>(v: &Lanes<T>, c: RowCall, s: &mut Scratch) -> RowSums {
    use std::arch::x86_64::*;
    if !F32_NORM {
        return obs_row_body::<T, false>(v, c, s);
    }
    const W: usize = 16;
    let RowCall { t0, n, a, b, scale, .. } = c;
    let [xs, ys, zs, wt] = c.view(v);
    let (px, py, pz) = (&s.px[t0..t0 + n], &s.py[t0..t0 + n], &s.pz[t0..t0 + n]);
    let body = n / W * W;
    let mut acc = [_mm512_setzero_ps(); 13];
    {
        let (gxs, gys, gzs) = (&mut s.gx[t0..t0 + n], &mut s.gy[t0..t0 + n], &mut s.gz[t0..t0 + n]);
        let av = a.map(|x| _mm512_set1_ps(x));
        let bv = b.map(|x| _mm512_set1_ps(x));
        let sc = _mm512_set1_ps(scale);
        // 1/‖r‖ is capped at 1e19 (scalar code: 1e30); either way |g| ≤ scale·w near r = 0
        let floor = _mm512_set1_ps(1e-38);
        let (half, three_halves) = (_mm512_set1_ps(0.5), _mm512_set1_ps(1.5));
        let mut k = 0;
        while k < body {
            // SAFETY: k + 16 ≤ body ≤ n = every slice's length.
            unsafe {
                let ld = |p: &[f32]| _mm512_loadu_ps(p.as_ptr().add(k));
                let lv = |p: &[T]| T::load16(p.as_ptr().add(k));
                let (x, y, z, wk) = (lv(xs), lv(ys), lv(zs), lv(wt));
                let lin = |r: usize| {
                    _mm512_fmadd_ps(
                        av[3 * r + 2],
                        z,
                        _mm512_fmadd_ps(av[3 * r + 1], y, _mm512_fmadd_ps(av[3 * r], x, bv[r])),
                    )
                };
                let dx = _mm512_sub_ps(ld(px), lin(0));
                let dy = _mm512_sub_ps(ld(py), lin(1));
                let dz = _mm512_sub_ps(ld(pz), lin(2));
                let n2 = _mm512_fmadd_ps(dz, dz, _mm512_fmadd_ps(dy, dy, _mm512_mul_ps(dx, dx)));
                let n2c = _mm512_max_ps(n2, floor);
                let r0 = _mm512_rsqrt14_ps(n2c);
                let rinv = _mm512_mul_ps(
                    r0,
                    _mm512_fnmadd_ps(_mm512_mul_ps(_mm512_mul_ps(half, n2c), r0), r0, three_halves),
                );
                let nrm = _mm512_mul_ps(n2, rinv);
                let c = _mm512_mul_ps(_mm512_mul_ps(sc, wk), rinv);
                let (gx, gy, gz) = (_mm512_mul_ps(c, dx), _mm512_mul_ps(c, dy), _mm512_mul_ps(c, dz));
                for (g, d) in [(&mut *gxs, gx), (&mut *gys, gy), (&mut *gzs, gz)] {
                    let p = g.as_mut_ptr().add(k);
                    _mm512_storeu_ps(p, _mm512_add_ps(_mm512_loadu_ps(p), d));
                }
                acc[0] = _mm512_fmadd_ps(wk, nrm, acc[0]);
                for (q, gq) in [gx, gy, gz].into_iter().enumerate() {
                    acc[1 + 3 * q] = _mm512_fmadd_ps(gq, x, acc[1 + 3 * q]);
                    acc[2 + 3 * q] = _mm512_fmadd_ps(gq, y, acc[2 + 3 * q]);
                    acc[3 + 3 * q] = _mm512_fmadd_ps(gq, z, acc[3 + 3 * q]);
                    acc[10 + q] = _mm512_add_ps(acc[10 + q], gq);
                }
            }
            k += W;
        }
    }
    let mut out: RowSums = [[0f32; LANES]; 13];
    for (o, r) in out.iter_mut().zip(acc) {
        let mut t = [0f32; W];
        // SAFETY: t is 16 f32.
        unsafe { _mm512_storeu_ps(t.as_mut_ptr(), r) };
        for l in 0..LANES {
            o[l] = t[l] + t[l + LANES];
        }
    }
    obs_row_from::<T, true>(v, c, s, body, &mut out);
    out
}

/// The row kernel in AVX2 intrinsics (selected at run time). Lane l of each vector is lane l of
/// [`obs_row_body`]'s partials and every operation is the same IEEE op in the same order (no FMA),
/// so both give the same bits. The rare f64-norm case stays scalar.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,f16c")]
fn obs_row_avx2<T: Elem, const F32_NORM: bool>(v: &Lanes<T>, c: RowCall, s: &mut Scratch) -> RowSums {
    use std::arch::x86_64::*;
    const { assert!(LANES == 8) };
    if !F32_NORM {
        return obs_row_body::<T, false>(v, c, s);
    }
    let RowCall { t0, n, a, b, scale, .. } = c;
    let [xs, ys, zs, wt] = c.view(v);
    let (px, py, pz) = (&s.px[t0..t0 + n], &s.py[t0..t0 + n], &s.pz[t0..t0 + n]);
    let body = n / LANES * LANES;
    let mut acc = [_mm256_setzero_ps(); 13];
    {
        let (gxs, gys, gzs) = (&mut s.gx[t0..t0 + n], &mut s.gy[t0..t0 + n], &mut s.gz[t0..t0 + n]);
        let av = a.map(|x| _mm256_set1_ps(x));
        let bv = b.map(|x| _mm256_set1_ps(x));
        let (sc, tiny) = (_mm256_set1_ps(scale), _mm256_set1_ps(1e-30));
        let mut k = 0;
        while k < body {
            // SAFETY: k + 8 ≤ body ≤ n = every slice's length.
            unsafe {
                let ld = |p: &[f32]| _mm256_loadu_ps(p.as_ptr().add(k));
                let lv = |p: &[T]| T::load8(p.as_ptr().add(k));
                let (x, y, z, wk) = (lv(xs), lv(ys), lv(zs), lv(wt));
                let lin = |r: usize, bb: __m256| {
                    _mm256_add_ps(
                        _mm256_add_ps(
                            _mm256_add_ps(_mm256_mul_ps(av[3 * r], x), _mm256_mul_ps(av[3 * r + 1], y)),
                            _mm256_mul_ps(av[3 * r + 2], z),
                        ),
                        bb,
                    )
                };
                let dx = _mm256_sub_ps(ld(px), lin(0, bv[0]));
                let dy = _mm256_sub_ps(ld(py), lin(1, bv[1]));
                let dz = _mm256_sub_ps(ld(pz), lin(2, bv[2]));
                let n2 = _mm256_add_ps(
                    _mm256_add_ps(_mm256_mul_ps(dx, dx), _mm256_mul_ps(dy, dy)),
                    _mm256_mul_ps(dz, dz),
                );
                let nrm = _mm256_sqrt_ps(n2);
                // max_ps returns its second operand for NaN, as f32::max(NaN, 1e-30) = 1e-30
                let c = _mm256_div_ps(_mm256_mul_ps(sc, wk), _mm256_max_ps(nrm, tiny));
                let (gx, gy, gz) = (_mm256_mul_ps(c, dx), _mm256_mul_ps(c, dy), _mm256_mul_ps(c, dz));
                for (g, d) in [(&mut *gxs, gx), (&mut *gys, gy), (&mut *gzs, gz)] {
                    let p = g.as_mut_ptr().add(k);
                    _mm256_storeu_ps(p, _mm256_add_ps(_mm256_loadu_ps(p), d));
                }
                let terms = [
                    _mm256_mul_ps(wk, nrm),
                    _mm256_mul_ps(gx, x),
                    _mm256_mul_ps(gx, y),
                    _mm256_mul_ps(gx, z),
                    _mm256_mul_ps(gy, x),
                    _mm256_mul_ps(gy, y),
                    _mm256_mul_ps(gy, z),
                    _mm256_mul_ps(gz, x),
                    _mm256_mul_ps(gz, y),
                    _mm256_mul_ps(gz, z),
                    gx,
                    gy,
                    gz,
                ];
                for (r, t) in acc.iter_mut().zip(terms) {
                    *r = _mm256_add_ps(*r, t);
                }
            }
            k += LANES;
        }
    }
    let mut out: RowSums = [[0f32; LANES]; 13];
    for (o, r) in out.iter_mut().zip(acc) {
        // SAFETY: o is 8 f32.
        unsafe { _mm256_storeu_ps(o.as_mut_ptr(), r) };
    }
    obs_row_from::<T, true>(v, c, s, body, &mut out);
    out
}

/// The row kernel in AVX2 + FMA (selected at run time on CPUs without AVX-512): the AVX2 kernel
/// with the affine map, the squared norm and the 10 product sums fused, which takes a third of
/// its multiply and add instructions away. Not bit-equal to [`obs_row_body`] (one rounding less
/// per fused pair; a test bounds the difference); the same bits on every CPU with FMA, as fused
/// multiply-add, sqrt and divide are exactly rounded (no vendor-specific rsqrt approximation).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,f16c,fma")]
fn obs_row_fma<T: Elem, const F32_NORM: bool>(v: &Lanes<T>, c: RowCall, s: &mut Scratch) -> RowSums {
    use std::arch::x86_64::*;
    const { assert!(LANES == 8) };
    if !F32_NORM {
        return obs_row_body::<T, false>(v, c, s);
    }
    let RowCall { t0, n, a, b, scale, .. } = c;
    let [xs, ys, zs, wt] = c.view(v);
    let (px, py, pz) = (&s.px[t0..t0 + n], &s.py[t0..t0 + n], &s.pz[t0..t0 + n]);
    let body = n / LANES * LANES;
    let mut acc = [_mm256_setzero_ps(); 13];
    {
        let (gxs, gys, gzs) = (&mut s.gx[t0..t0 + n], &mut s.gy[t0..t0 + n], &mut s.gz[t0..t0 + n]);
        let av = a.map(|x| _mm256_set1_ps(x));
        let bv = b.map(|x| _mm256_set1_ps(x));
        let sc = _mm256_set1_ps(scale);
        // a normal number: rsqrtps takes denormals as 0 (→ inf)
        let floor = _mm256_set1_ps(1e-30);
        let (half, three_halves) = (_mm256_set1_ps(0.5), _mm256_set1_ps(1.5));
        let mut k = 0;
        while k < body {
            // SAFETY: k + 8 ≤ body ≤ n = every slice's length.
            unsafe {
                let ld = |p: &[f32]| _mm256_loadu_ps(p.as_ptr().add(k));
                let lv = |p: &[T]| T::load8(p.as_ptr().add(k));
                let (x, y, z, wk) = (lv(xs), lv(ys), lv(zs), lv(wt));
                // p − (A x + b) as two half-chains joined by one subtraction, and ‖r‖² likewise:
                // the loop is bound by its dependency chain's latency (the out-of-order window
                // holds about two blocks of it), not by the FMA ports, so shorter chains pay
                let d = |r: usize, p: __m256| {
                    let u = _mm256_fnmadd_ps(av[3 * r], x, _mm256_sub_ps(p, bv[r]));
                    let v = _mm256_fmadd_ps(av[3 * r + 2], z, _mm256_mul_ps(av[3 * r + 1], y));
                    _mm256_sub_ps(u, v)
                };
                let (dx, dy, dz) = (d(0, ld(px)), d(1, ld(py)), d(2, ld(pz)));
                let n2 = _mm256_add_ps(_mm256_fmadd_ps(dz, dz, _mm256_mul_ps(dx, dx)), _mm256_mul_ps(dy, dy));
                // 1/‖r‖ from rsqrt and one Newton step (the divider's sqrt + div chain cost a
                // quarter of the loop); the floor keeps r = 0 finite: ‖r‖ = 0·1e15, g = c·0 = 0,
                // and max_ps passes its second operand for NaN, which n2 then carries on
                let n2c = _mm256_max_ps(n2, floor);
                let r0 = _mm256_rsqrt_ps(n2c);
                let hn = _mm256_mul_ps(half, n2c);
                let rinv = _mm256_mul_ps(r0, _mm256_fnmadd_ps(_mm256_mul_ps(hn, r0), r0, three_halves));
                let nrm = _mm256_mul_ps(n2, rinv);
                let c = _mm256_mul_ps(_mm256_mul_ps(sc, wk), rinv);
                let (gx, gy, gz) = (_mm256_mul_ps(c, dx), _mm256_mul_ps(c, dy), _mm256_mul_ps(c, dz));
                for (g, d) in [(&mut *gxs, gx), (&mut *gys, gy), (&mut *gzs, gz)] {
                    let p = g.as_mut_ptr().add(k);
                    _mm256_storeu_ps(p, _mm256_add_ps(_mm256_loadu_ps(p), d));
                }
                acc[0] = _mm256_fmadd_ps(wk, nrm, acc[0]);
                for (q, gq) in [gx, gy, gz].into_iter().enumerate() {
                    acc[1 + 3 * q] = _mm256_fmadd_ps(gq, x, acc[1 + 3 * q]);
                    acc[2 + 3 * q] = _mm256_fmadd_ps(gq, y, acc[2 + 3 * q]);
                    acc[3 + 3 * q] = _mm256_fmadd_ps(gq, z, acc[3 + 3 * q]);
                    acc[10 + q] = _mm256_add_ps(acc[10 + q], gq);
                }
            }
            k += LANES;
        }
    }
    let mut out: RowSums = [[0f32; LANES]; 13];
    for (o, r) in out.iter_mut().zip(acc) {
        // SAFETY: o is 8 f32.
        unsafe { _mm256_storeu_ps(o.as_mut_ptr(), r) };
    }
    obs_row_from::<T, true>(v, c, s, body, &mut out);
    out
}

/// Which compilation of the row kernel this CPU runs.
#[derive(Clone, Copy)]
enum RowKernel {
    Generic,
    #[cfg(target_arch = "x86_64")]
    Avx2,
    #[cfg(target_arch = "x86_64")]
    Avx2Fma,
    #[cfg(target_arch = "x86_64")]
    Avx512,
}

impl RowKernel {
    fn detect() -> RowKernel {
        #[cfg(target_arch = "x86_64")]
        {
            let f = huprior3r_core::cpu::features();
            if f.avx2 && f.f16c && f.fma && f.avx512f {
                return RowKernel::Avx512;
            }
            if f.avx2 && f.f16c && f.fma {
                return RowKernel::Avx2Fma;
            }
            if f.avx2 && f.f16c {
                return RowKernel::Avx2;
            }
        }
        RowKernel::Generic
    }

    #[inline]
    fn run(self, f32_norm: bool, v: &View, c: RowCall, s: &mut Scratch) -> RowSums {
        match &v.data {
            ViewData::F32(l) => self.run_on(f32_norm, l, c, s),
            ViewData::F16(l) => self.run_on(f32_norm, l, c, s),
        }
    }

    #[inline]
    fn run_on<T: Elem>(self, f32_norm: bool, v: &Lanes<T>, c: RowCall, s: &mut Scratch) -> RowSums {
        match (self, f32_norm) {
            (RowKernel::Generic, true) => obs_row_body::<T, true>(v, c, s),
            (RowKernel::Generic, false) => obs_row_body::<T, false>(v, c, s),
            // SAFETY: `detect` chose a SIMD kernel only after checking the CPU has its features.
            #[cfg(target_arch = "x86_64")]
            (RowKernel::Avx2, true) => unsafe { obs_row_avx2::<T, true>(v, c, s) },
            #[cfg(target_arch = "x86_64")]
            (RowKernel::Avx2, false) => unsafe { obs_row_avx2::<T, false>(v, c, s) },
            #[cfg(target_arch = "x86_64")]
            (RowKernel::Avx2Fma, true) => unsafe { obs_row_fma::<T, true>(v, c, s) },
            #[cfg(target_arch = "x86_64")]
            (RowKernel::Avx2Fma, false) => unsafe { obs_row_fma::<T, false>(v, c, s) },
            #[cfg(target_arch = "x86_64")]
            (RowKernel::Avx512, true) => unsafe { obs_row_avx512::<T, true>(v, c, s) },
            #[cfg(target_arch = "x86_64")]
            (RowKernel::Avx512, false) => unsafe { obs_row_avx512::<T, false>(v, c, s) },
        }
    }
}

/// One row of a frame's camera points `D·(ray_x, ray_y, 1)` with `D = exp(log-depth)`.
#[inline(always)]
fn camera_row_body(logd: &[f32], rays_x: &[f32], ry: f32, p: [&mut [f32]; 3]) {
    let [px, py, pz] = p;
    for c in 0..logd.len() {
        let d = exp_f32(logd[c]);
        px[c] = d * rays_x[c];
        py[c] = d * ry;
        pz[c] = d;
    }
}

/// One row's log-depth gradient `g·P` into `grow`; returns the focal-gradient lane partials
/// `Σ gx·px + gy·py` (summed in 8 lanes so the loop vectorises; the caller flushes them in f64).
#[inline(always)]
fn gradient_row_body(g: [&[f32]; 3], p: [&[f32]; 3], grow: &mut [f32]) -> [f32; LANES] {
    let ([gx, gy, gz], [px, py, pz]) = (g, p);
    for c in 0..grow.len() {
        grow[c] = gx[c] * px[c] + gy[c] * py[c];
    }
    let mut fs = [0f32; LANES];
    for ch in grow.chunks(LANES) {
        for (f, &g) in fs.iter_mut().zip(ch) {
            *f += g;
        }
    }
    for c in 0..grow.len() {
        grow[c] += gz[c] * pz[c];
    }
    fs
}

/// One row's Adam step on log-depth (torch.optim.Adam's update, in f32).
#[inline(always)]
fn adam_row_body(st: AdamStep, grow: &[f32], m: &mut [f32], v: &mut [f32], logd: &mut [f32]) {
    let (b1, b2) = (BETA1 as f32, BETA2 as f32);
    let (sbc2, lr) = (st.bc2.sqrt() as f32, (st.lr / st.bc1) as f32);
    for c in 0..grow.len() {
        let g = grow[c];
        let mc = b1 * m[c] + (1.0 - b1) * g;
        let vc = b2 * v[c] + (1.0 - b2) * g * g;
        m[c] = mc;
        v[c] = vc;
        logd[c] -= lr * mc / ((vc.sqrt() / sbc2) + EPS as f32);
    }
}

// The same loops compiled for AVX2: 8 lanes instead of SSE2's 4, and the same IEEE operations in
// the same order (no FMA contraction), so the same bits as the baseline compilation. They were a
// sixth of the optimiser's time at SSE2 width.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn camera_row_avx2(logd: &[f32], rays_x: &[f32], ry: f32, p: [&mut [f32]; 3]) {
    camera_row_body(logd, rays_x, ry, p)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn gradient_row_avx2(g: [&[f32]; 3], p: [&[f32]; 3], grow: &mut [f32]) -> [f32; LANES] {
    gradient_row_body(g, p, grow)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn adam_row_avx2(st: AdamStep, grow: &[f32], m: &mut [f32], v: &mut [f32], logd: &mut [f32]) {
    adam_row_body(st, grow, m, v, logd)
}

impl RowKernel {
    // used by the dispatchers on x86_64 (and by a test everywhere)
    #[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
    fn has_avx2(self) -> bool {
        #[cfg(target_arch = "x86_64")]
        {
            !matches!(self, RowKernel::Generic)
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            false
        }
    }

    fn camera_row(self, logd: &[f32], rays_x: &[f32], ry: f32, p: [&mut [f32]; 3]) {
        #[cfg(target_arch = "x86_64")]
        if self.has_avx2() {
            // SAFETY: every non-generic kernel was chosen after checking the CPU has AVX2.
            return unsafe { camera_row_avx2(logd, rays_x, ry, p) };
        }
        camera_row_body(logd, rays_x, ry, p)
    }

    fn gradient_row(self, g: [&[f32]; 3], p: [&[f32]; 3], grow: &mut [f32]) -> [f32; LANES] {
        #[cfg(target_arch = "x86_64")]
        if self.has_avx2() {
            // SAFETY: as in camera_row.
            return unsafe { gradient_row_avx2(g, p, grow) };
        }
        gradient_row_body(g, p, grow)
    }

    fn adam_row(self, st: AdamStep, grow: &[f32], m: &mut [f32], v: &mut [f32], logd: &mut [f32]) {
        #[cfg(target_arch = "x86_64")]
        if self.has_avx2() {
            // SAFETY: as in camera_row.
            return unsafe { adam_row_avx2(st, grow, m, v, logd) };
        }
        adam_row_body(st, grow, m, v, logd)
    }
}

/// One frame: camera points from log-depth, every observation, the log-depth gradient (and Adam
/// step when `step` is given; otherwise the gradient is written into `grad_out`).
#[allow(clippy::too_many_arguments)]
fn frame_pass(
    store: &Store,
    fv: &mut FrameVars,
    focal: f64,
    jobs: &[ObsJob],
    s: &mut Scratch,
    scale: f32,
    step: Option<AdamStep>,
    mut grad_out: Option<&mut Vec<f32>>,
    kernel: RowKernel,
) -> FrameOut {
    let (h, w) = (store.h, store.w);
    let (cx, cy) = (w as f64 / 2.0, h as f64 / 2.0);
    let inv_f = (1.0 / focal) as f32;
    // |A x + b| ≤ max row-sum |A| · max|x| + max|b| per observation
    let reach: Vec<f64> = jobs
        .iter()
        .map(|j| {
            let a = j.a.map(|x| x.abs() as f64);
            let am = (0..3)
                .map(|r| a[3 * r] + a[3 * r + 1] + a[3 * r + 2])
                .fold(0.0, f64::max);
            let bm = j.b.iter().map(|x| x.abs() as f64).fold(0.0, f64::max);
            am * store.views[j.view].max_abs as f64 + bm
        })
        .collect();
    let rays_x: Vec<f32> = (0..w).map(|c| ((c as f64 - cx) as f32) * inv_f).collect();
    // the affine acts on stored coordinates (× the view's power-of-two scale: exact)
    let a_stored: Vec<[f32; 9]> = jobs
        .iter()
        .map(|j| j.a.map(|x| x * store.views[j.view].scale))
        .collect();
    let mut obs = vec![ObsOut::default(); jobs.len()];
    let mut focal_sum = 0f64;
    let sum = |r: &[f32; LANES]| r.iter().map(|&x| x as f64).sum::<f64>();
    for r0 in (0..h).step_by(TILE_ROWS) {
        let r1 = (r0 + TILE_ROWS).min(h);
        let (k0, n) = (r0 * w, (r1 - r0) * w);
        // camera points; |P| ≤ max D · max(1, max|ray|) bounds the residual check below
        let mut lmax = [f32::NEG_INFINITY; LANES];
        for r in r0..r1 {
            let ry = ((r as f64 - cy) as f32) * inv_f;
            let t = (r - r0) * w;
            let logd = &fv.logd[r * w..r * w + w];
            for ch in logd.chunks(LANES) {
                for (m, &l) in lmax.iter_mut().zip(ch) {
                    *m = if l > *m { l } else { *m };
                }
            }
            let (px, py, pz) = (&mut s.px[t..t + w], &mut s.py[t..t + w], &mut s.pz[t..t + w]);
            kernel.camera_row(logd, &rays_x, ry, [px, py, pz]);
        }
        let lmax = lmax.iter().fold(f32::NEG_INFINITY, |a, &b| if b > a { b } else { a });
        let ray_max = (cx.max(w as f64 - cx).max(cy).max(h as f64 - cy) / focal).max(1.0);
        let pmax = (lmax as f64).exp() * ray_max * (1.0 + 1e-6);
        s.gx[..n].fill(0.0);
        s.gy[..n].fill(0.0);
        s.gz[..n].fill(0.0);
        for (ji, job) in jobs.iter().enumerate() {
            // NaN or inf anywhere fails the test and takes the f64 path (which propagates it)
            let f32_norm = pmax + reach[ji] < F32_NORM_SAFE;
            let v = &store.views[job.view];
            let o = &mut obs[ji];
            for r in r0..r1 {
                let call = RowCall {
                    q0: r * w,
                    t0: (r - r0) * w,
                    n: w,
                    a: a_stored[ji],
                    b: job.b,
                    scale,
                };
                let acc = kernel.run(f32_norm, v, call, s);
                o.loss += sum(&acc[0]);
                for d in 0..9 {
                    o.ga[d] += sum(&acc[1 + d]);
                }
                for d in 0..3 {
                    o.gb[d] += sum(&acc[10 + d]);
                }
            }
        }
        for r in r0..r1 {
            let t = (r - r0) * w;
            let (gx, gy, gz) = (&s.gx[t..t + w], &s.gy[t..t + w], &s.gz[t..t + w]);
            let (px, py, pz) = (&s.px[t..t + w], &s.py[t..t + w], &s.pz[t..t + w]);
            let grow = &mut s.grow[..w];
            let fs = kernel.gradient_row([gx, gy, gz], [px, py, pz], grow);
            focal_sum += fs.iter().map(|&x| x as f64).sum::<f64>();
            let k = r * w;
            if let Some(st) = step {
                let (m, v, logd) = (&mut fv.m[k..k + w], &mut fv.v[k..k + w], &mut fv.logd[k..k + w]);
                kernel.adam_row(st, grow, m, v, logd);
            }
            if let Some(go) = grad_out.as_deref_mut() {
                go[k..k + w].copy_from_slice(grow);
            }
        }
        debug_assert!(k0 + n <= h * w);
    }
    for (o, j) in obs.iter_mut().zip(jobs) {
        o.loss *= scale as f64;
        // Σ g xᵀ was summed over stored coordinates
        let vs = store.views[j.view].scale as f64;
        for g in o.ga.iter_mut() {
            *g *= vs;
        }
    }
    FrameOut { obs, focal_sum }
}
/// Loss and gradient of the small parameters; runs the frame passes (with Adam steps on log-depth
/// when `step` is Some). `depth_grads`, when given, receives the log-depth gradients.
pub(crate) fn evaluate(
    store: &Store,
    opts: &AlignOptions,
    p: &mut Params,
    step: Option<(f64, usize)>,
    mut depth_grads: Option<&mut Vec<Vec<f32>>>,
) -> (f64, Vec<f64>) {
    let (n, ne) = (p.n, p.e);
    let hw = store.h * store.w;
    let frames: Vec<(Mat3, [f64; 3])> = (0..n).map(|f| p.frame_pose(f)).collect();
    let edges: Vec<(f64, Mat3, [f64; 3])> = (0..ne).map(|k| p.edge_pose(k, opts.base_scale)).collect();
    // observations per frame, in edge order (view i before view j)
    let mut jobs: Vec<Vec<ObsJob>> = vec![Vec::new(); n];
    for (k, &(i, j)) in store.edges.iter().enumerate() {
        let (sig, re, te) = edges[k];
        for (view, f) in [(2 * k, i), (2 * k + 1, j)] {
            let (rn, tn) = frames[f];
            let rnt = transpose(&rn);
            let am = mat_mul(&rnt, &re);
            let c = [sig * te[0] - tn[0], sig * te[1] - tn[1], sig * te[2] - tn[2]];
            let bv = mat_vec(&rnt, c);
            let mut a = [0f32; 9];
            for r in 0..3 {
                for q in 0..3 {
                    a[3 * r + q] = (sig * am[r][q]) as f32;
                }
            }
            jobs[f].push(ObsJob {
                view,
                a,
                b: [bv[0] as f32, bv[1] as f32, bv[2] as f32],
            });
        }
    }
    let scale = (1.0 / (ne as f64 * hw as f64)) as f32;
    let adam = step.map(|(lr, t)| AdamStep {
        lr,
        bc1: 1.0 - BETA1.powi(t as i32),
        bc2: 1.0 - BETA2.powi(t as i32),
    });
    let focals: Vec<f64> = (0..n).map(|f| p.focal(f)).collect();
    let kernel = RowKernel::detect();

    // Frames are handed out one at a time from a queue, most observations first (each frame's
    // results depend on that frame alone, so the assignment to threads does not change any bit).
    let threads = if opts.threads == 0 {
        std::thread::available_parallelism().map(|v| v.get()).unwrap_or(1)
    } else {
        opts.threads
    }
    .clamp(1, n);
    let mut outs: Vec<Option<FrameOut>> = (0..n).map(|_| None).collect();
    {
        type Item<'a> = (
            usize,
            &'a mut FrameVars,
            &'a mut Option<FrameOut>,
            Option<&'a mut Vec<f32>>,
        );
        let mut grads: Vec<Option<&mut Vec<f32>>> = match depth_grads.as_mut() {
            Some(g) => g.iter_mut().map(Some).collect(),
            None => (0..n).map(|_| None).collect(),
        };
        let mut items: Vec<Item> = p
            .frames
            .iter_mut()
            .zip(outs.iter_mut())
            .zip(grads.iter_mut())
            .enumerate()
            .map(|(f, ((fv, o), g))| (f, fv, o, g.take()))
            .collect();
        items.sort_by_key(|it| std::cmp::Reverse(jobs[it.0].len()));
        let queue = std::sync::Mutex::new(items.into_iter());
        let (jobs, focals, queue) = (&jobs, &focals, &queue);
        let work = move || {
            let mut s = Scratch::new(TILE_ROWS * store.w);
            loop {
                let next = queue.lock().unwrap_or_else(|e| e.into_inner()).next();
                let Some((f, fv, out, go)) = next else { break };
                *out = Some(frame_pass(
                    store, fv, focals[f], &jobs[f], &mut s, scale, adam, go, kernel,
                ));
            }
        };
        std::thread::scope(|sc| {
            for _ in 1..threads {
                sc.spawn(work);
            }
            work();
        });
    }
    let outs: Vec<FrameOut> = outs.into_iter().map(|o| o.expect("every frame ran")).collect();

    // assemble the small-parameter gradient (serial, fixed order)
    let mut grad = vec![0.0; p.small.len()];
    let mut g_rn = vec![[[0.0; 3]; 3]; n];
    let mut g_tn = vec![[0.0; 3]; n];
    let mut g_re = vec![[[0.0; 3]; 3]; ne];
    let mut g_te = vec![[0.0; 3]; ne];
    let mut g_sig = vec![0.0; ne];
    let mut loss = 0.0;
    let mut cursor = vec![0usize; n];
    for (k, &(i, j)) in store.edges.iter().enumerate() {
        let (sig, re, te) = edges[k];
        for f in [i, j] {
            let o = outs[f].obs[cursor[f]];
            cursor[f] += 1;
            loss += o.loss;
            let (rn, tn) = frames[f];
            // M = dL/dA = −Σ g xᵀ, m = dL/db = −Σ g
            let mut mm = [[0.0; 3]; 3];
            for r in 0..3 {
                for q in 0..3 {
                    mm[r][q] = -o.ga[3 * r + q];
                }
            }
            let mv = [-o.gb[0], -o.gb[1], -o.gb[2]];
            let c = [sig * te[0] - tn[0], sig * te[1] - tn[1], sig * te[2] - tn[2]];
            let rn_m = mat_mul(&rn, &mm);
            let re_mt = mat_mul(&re, &transpose(&mm));
            let rnt_re = mat_mul(&transpose(&rn), &re);
            let rn_mv = mat_vec(&rn, mv);
            let rnt_te = mat_vec(&transpose(&rn), te);
            for r in 0..3 {
                for q in 0..3 {
                    g_re[k][r][q] += sig * rn_m[r][q];
                    g_rn[f][r][q] += sig * re_mt[r][q] + c[r] * mv[q];
                    g_sig[k] += mm[r][q] * rnt_re[r][q];
                }
                g_sig[k] += mv[r] * rnt_te[r];
                g_te[k][r] += sig * rn_mv[r];
                g_tn[f][r] -= rn_mv[r];
            }
        }
    }
    // temporal smoothness: Σ_n ‖R_rel − I‖_F + λ_t ‖t_rel‖, (R_rel, t_rel) = c2w_n⁻¹ c2w_{n+1}
    if opts.temporal_smoothing != 0.0 {
        let ws = opts.temporal_smoothing;
        for f in 0..n - 1 {
            let (ra, ta) = frames[f];
            let (rb, tb) = frames[f + 1];
            let rel = mat_mul(&transpose(&ra), &rb);
            let d = [tb[0] - ta[0], tb[1] - ta[1], tb[2] - ta[2]];
            let trel = mat_vec(&transpose(&ra), d);
            let mut diff = rel;
            for (q, row) in diff.iter_mut().enumerate() {
                row[q] -= 1.0;
            }
            let fro = diff.iter().flatten().map(|v| v * v).sum::<f64>().sqrt();
            let tn = (trel[0] * trel[0] + trel[1] * trel[1] + trel[2] * trel[2]).sqrt();
            loss += ws * (fro + opts.translation_weight * tn);
            let mut gr = [[0.0; 3]; 3];
            if fro > 0.0 {
                for r in 0..3 {
                    for q in 0..3 {
                        gr[r][q] = ws * diff[r][q] / fro;
                    }
                }
            }
            let gt = if tn > 0.0 {
                let c = ws * opts.translation_weight / tn;
                [c * trel[0], c * trel[1], c * trel[2]]
            } else {
                [0.0; 3]
            };
            let ra_g = mat_mul(&ra, &gr);
            let rb_gt = mat_mul(&rb, &transpose(&gr));
            let ra_gt = mat_vec(&ra, gt);
            for r in 0..3 {
                for q in 0..3 {
                    g_rn[f + 1][r][q] += ra_g[r][q];
                    g_rn[f][r][q] += rb_gt[r][q] + d[r] * gt[q];
                }
                g_tn[f + 1][r] += ra_gt[r];
                g_tn[f][r] -= ra_gt[r];
            }
        }
    }
    for f in 0..n {
        let o = 7 * f;
        let q = [p.small[o], p.small[o + 1], p.small[o + 2], p.small[o + 3]];
        grad[o..o + 4].copy_from_slice(&quat_grad(q, &g_rn[f]));
        for d in 0..3 {
            grad[o + 4 + d] = g_tn[f][d] * p.small[o + 4 + d].abs().exp();
        }
    }
    let mean_gs: f64 = (0..ne).map(|k| g_sig[k] * edges[k].0).sum::<f64>() / ne as f64;
    for k in 0..ne {
        let o = 7 * n + 8 * k;
        let q = [p.small[o], p.small[o + 1], p.small[o + 2], p.small[o + 3]];
        grad[o..o + 4].copy_from_slice(&quat_grad(q, &g_re[k]));
        for d in 0..3 {
            grad[o + 4 + d] = g_te[k][d] * p.small[o + 4 + d].abs().exp();
        }
        grad[o + 7] = g_sig[k] * edges[k].0 - mean_gs;
    }
    for (f, out) in outs.iter().enumerate() {
        grad[p.focal_idx(f)] += -out.focal_sum / 20.0;
    }
    (loss, grad)
}

/// Runs init_from_pts3d and (unless fast mode) the Adam loop; reads out the result.
/// `progress(iteration, loss)` is called after each Adam step.
pub(crate) fn optimize(
    store: &Store,
    opts: &AlignOptions,
    init: Init,
    progress: &mut dyn FnMut(usize, f64),
) -> Result<Alignment> {
    let mut p = init_params(store, opts, &init)?;
    let iters = if opts.fast_init_only { 0 } else { opts.iters };
    let mut m = vec![0.0; p.small.len()];
    let mut v = vec![0.0; p.small.len()];
    let mut history = Vec::with_capacity(iters);
    let mut init_loss = f64::NAN;
    if iters == 0 {
        init_loss = evaluate(store, opts, &mut p, None, None).0;
    }
    for it in 0..iters {
        let t = it as f64 / iters as f64;
        let lr = opts.schedule.lr(t, opts.lr, opts.lr_min);
        let step = it + 1;
        let (loss, grad) = evaluate(store, opts, &mut p, Some((lr, step)), None);
        if it == 0 {
            init_loss = loss;
        }
        if !loss.is_finite() {
            return Err(Error::input(
                "alignment",
                format!("the loss became non-finite at iteration {it}"),
            ));
        }
        history.push(loss);
        progress(it + 1, loss);
        let bc1 = 1.0 - BETA1.powi(step as i32);
        let bc2 = 1.0 - BETA2.powi(step as i32);
        for k in 0..p.small.len() {
            let g = grad[k];
            m[k] = BETA1 * m[k] + (1.0 - BETA1) * g;
            v[k] = BETA2 * v[k] + (1.0 - BETA2) * g * g;
            let denom = v[k].sqrt() / bc2.sqrt() + EPS;
            p.small[k] -= lr / bc1 * m[k] / denom;
        }
    }
    let n = p.n;
    let (h, w) = (store.h, store.w);
    Ok(Alignment {
        h,
        w,
        poses_c2w: (0..n).map(|f| p.c2w(f)).collect(),
        focals: (0..n).map(|f| p.focal(f)).collect(),
        principal_points: vec![(w as f64 / 2.0, h as f64 / 2.0); n],
        depths: p
            .frames
            .iter()
            .map(|fv| fv.logd.iter().map(|l| l.exp()).collect())
            .collect(),
        conf: store.im_conf.clone(),
        edges: store.edges.clone(),
        pair_poses: (0..p.e)
            .map(|k| {
                let (s, r, t) = p.edge_pose(k, opts.base_scale);
                Sim3 {
                    s,
                    r,
                    t: [s * t[0], s * t[1], s * t[2]],
                }
            })
            .collect(),
        loss_history: history,
        init_loss,
        mst_edges: init.mst_edges,
        pnp_frames: init.pnp_frames,
        pnp_failed: init.pnp_failed,
        min_conf_thr: opts.min_conf_thr,
        init_s: 0.0,
        optimize_s: 0.0,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Analytic gradient of the small parameters and of log-depth against central differences.
    #[test]
    fn gradients_match_finite_differences() {
        let (h, w, n) = (4usize, 5usize, 3usize);
        let mut rng = huprior3r_core::Rng::new(7);
        let mut u = || rng.uniform_f64();
        let mut store = Store {
            n_frames: n,
            h,
            w,
            edges: vec![(0, 1), (1, 0), (1, 2), (2, 1), (0, 2)],
            views: Vec::new(),
            score: vec![1.0; 5],
            im_conf: vec![vec![2.0; h * w]; n],
        };
        for _ in 0..2 * store.edges.len() {
            let mut pts = vec![];
            let mut conf = vec![];
            for _ in 0..h * w {
                pts.push([(u() - 0.5) as f32, (u() - 0.5) as f32, (1.0 + u()) as f32]);
                conf.push(((0.5 + u()) as f32).exp());
            }
            store.views.push(View::from(&pts, &conf, super::super::PointStore::F32));
        }
        for shared in [false, true] {
            let opts = AlignOptions {
                shared_focal: shared,
                temporal_smoothing: 0.3,
                translation_weight: 0.7,
                threads: 2,
                ..Default::default()
            };
            let ne = store.edges.len();
            let mut small = vec![0.0; 7 * n + 8 * ne + if shared { 1 } else { n }];
            for x in small.iter_mut() {
                *x = u() - 0.5;
            }
            let fo = 7 * n + 8 * ne;
            for x in small[fo..].iter_mut() {
                *x = 20.0 * (5.0 + u()).ln();
            }
            let frames = (0..n)
                .map(|_| FrameVars {
                    logd: (0..h * w).map(|_| (u() - 0.5) as f32).collect(),
                    m: vec![0.0; h * w],
                    v: vec![0.0; h * w],
                })
                .collect();
            let mut p = Params {
                small,
                frames,
                n,
                e: ne,
                shared_focal: shared,
            };
            let mut dg = vec![vec![0f32; h * w]; n];
            let (_, g) = evaluate(&store, &opts, &mut p, None, Some(&mut dg));
            let eps = 3e-3;
            let mut worst = 0f64;
            for k in 0..p.small.len() {
                let x0 = p.small[k];
                p.small[k] = x0 + eps;
                let lp = evaluate(&store, &opts, &mut p, None, None).0;
                p.small[k] = x0 - eps;
                let lm = evaluate(&store, &opts, &mut p, None, None).0;
                p.small[k] = x0;
                let fd = (lp - lm) / (2.0 * eps);
                let err = (fd - g[k]).abs() / (1e-3 + fd.abs().max(g[k].abs()));
                worst = worst.max(err);
                assert!(err < 2e-2, "param {k}: analytic {} vs fd {fd}", g[k]);
            }
            for f in 0..n {
                for k in [0usize, 7, h * w - 1] {
                    let x0 = p.frames[f].logd[k];
                    let e32 = 1e-2f32;
                    p.frames[f].logd[k] = x0 + e32;
                    let lp = evaluate(&store, &opts, &mut p, None, None).0;
                    p.frames[f].logd[k] = x0 - e32;
                    let lm = evaluate(&store, &opts, &mut p, None, None).0;
                    p.frames[f].logd[k] = x0;
                    let fd = (lp - lm) / (2.0 * e32 as f64);
                    let an = dg[f][k] as f64;
                    assert!(
                        (fd - an).abs() < 2e-2 * fd.abs().max(an.abs()) + 1e-5,
                        "logd {f},{k}: {an} vs {fd}"
                    );
                }
            }
            eprintln!("shared={shared}: worst relative gradient error {worst:.2e}");
        }
    }
}

#[cfg(test)]
mod kernel_tests {
    use super::*;

    fn row_case(n: usize, seed: u64) -> (Lanes<f32>, Scratch) {
        let mut rng = huprior3r_core::Rng::new(seed);
        let mut u = || rng.uniform();
        let mut v = Lanes {
            xs: vec![],
            ys: vec![],
            zs: vec![],
            wt: vec![],
        };
        let mut s = Scratch::new(n);
        for k in 0..n {
            v.xs.push(u() - 0.5);
            v.ys.push(u() - 0.5);
            v.zs.push(1.0 + u());
            v.wt.push(0.1 + u());
            s.px[k] = u() - 0.5;
            s.py[k] = u() - 0.5;
            s.pz[k] = 1.0 + u();
            s.gx[k] = u();
        }
        // exact zero residuals on some pixels (the ‖r‖ = 0 case; exact in f16 too)
        for k in (3..n).step_by(7) {
            let h = |x: f32| half::f16::from_f32(x).to_f32();
            (v.xs[k], v.ys[k], v.zs[k]) = (h(v.xs[k]), h(v.ys[k]), h(v.zs[k]));
            (s.px[k], s.py[k], s.pz[k]) = (v.xs[k], v.ys[k], v.zs[k]);
        }
        (v, s)
    }

    fn to_f16(l: &Lanes<f32>) -> Lanes<u16> {
        let h = |v: &[f32]| v.iter().map(|&x| half::f16::from_f32(x).to_bits()).collect();
        Lanes {
            xs: h(&l.xs),
            ys: h(&l.ys),
            zs: h(&l.zs),
            wt: h(&l.wt),
        }
    }

    fn sums(acc: &RowSums) -> Vec<f64> {
        acc.iter().map(|r| r.iter().map(|&x| x as f64).sum()).collect()
    }

    /// The frame loops compiled for AVX2 give the generic compilation's bits (odd lengths, a
    /// log-depth range that reaches exp's clamps, zero gradients).
    #[test]
    fn frame_loops_match_the_generic_compilation() {
        let k = RowKernel::detect();
        if !k.has_avx2() {
            eprintln!("no AVX2: only the generic compilation exists here");
            return;
        }
        let mut rng = huprior3r_core::Rng::new(11);
        for n in [1usize, 7, 8, 9, 31, 515] {
            let mut u = || rng.uniform();
            let logd: Vec<f32> = (0..n)
                .map(|i| if i % 5 == 4 { 120.0 * (u() - 0.5) } else { u() - 0.5 })
                .collect();
            let rays: Vec<f32> = (0..n).map(|_| u() - 0.5).collect();
            let gs: Vec<Vec<f32>> = (0..3)
                .map(|_| (0..n).map(|i| if i % 3 == 0 { 0.0 } else { u() - 0.5 }).collect())
                .collect();
            let st = AdamStep {
                lr: 0.01,
                bc1: 0.3,
                bc2: 0.2,
            };
            let mut outs = vec![];
            for generic in [true, false] {
                let kern = if generic { RowKernel::Generic } else { k };
                let (mut px, mut py, mut pz) = (vec![0f32; n], vec![0f32; n], vec![0f32; n]);
                kern.camera_row(&logd, &rays, 0.3, [&mut px, &mut py, &mut pz]);
                let mut grow = vec![0f32; n];
                let fs = kern.gradient_row([&gs[0], &gs[1], &gs[2]], [&px, &py, &pz], &mut grow);
                let (mut m, mut v, mut l) = (vec![0.1f32; n], vec![0.2f32; n], logd.clone());
                kern.adam_row(st, &grow, &mut m, &mut v, &mut l);
                let bits = |x: &[f32]| x.iter().map(|f| f.to_bits()).collect::<Vec<_>>();
                outs.push([px, py, pz, grow, fs.to_vec(), m, v, l].map(|x| bits(&x)));
            }
            assert_eq!(outs[0], outs[1], "n {n}");
        }
    }

    /// Every compiled row kernel against the generic one on odd lengths (tails of every size),
    /// f32 and f16 stores, with zero residuals; AVX2 must match bit for bit, AVX-512 (rsqrt +
    /// Newton, FMA) to 1e-5; the f32 norm matches the f64 one.
    #[test]
    fn row_kernels_agree_with_the_generic_code() {
        let (a, b) = ([1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0], [0.0; 3]);
        let a2 = [0.93, 0.1, -0.02, -0.1, 0.95, 0.05, 0.01, -0.03, 1.02];
        let b2 = [0.01, -0.02, 0.05];
        #[allow(unused_mut)]
        let mut kernels = vec![];
        #[cfg(target_arch = "x86_64")]
        {
            if huprior3r_core::cpu::features().avx2 {
                kernels.push((RowKernel::Avx2, 0.0));
            }
            if huprior3r_core::cpu::features().avx2 && huprior3r_core::cpu::features().fma {
                kernels.push((RowKernel::Avx2Fma, 1e-5));
            }
            if matches!(RowKernel::detect(), RowKernel::Avx512) {
                kernels.push((RowKernel::Avx512, 1e-5));
            }
        }
        eprintln!("kernels under test besides the generic one: {}", kernels.len());
        for n in [1usize, 7, 8, 15, 16, 17, 33, 100, 515] {
            for (aa, bb, f16) in [(&a, &b, false), (&a2, &b2, false), (&a, &b, true), (&a2, &b2, true)] {
                let (v32, s0) = row_case(n, n as u64);
                let v16 = to_f16(&v32);
                let call = RowCall {
                    q0: 0,
                    t0: 0,
                    n,
                    a: *aa,
                    b: *bb,
                    scale: 0.37,
                };
                let run = |k: RowKernel, f32_norm: bool, s: &mut Scratch| {
                    if f16 {
                        k.run_on(f32_norm, &v16, call, s)
                    } else {
                        k.run_on(f32_norm, &v32, call, s)
                    }
                };
                let mut sg = s0.clone();
                let want = run(RowKernel::Generic, true, &mut sg);
                let want64 = run(RowKernel::Generic, false, &mut s0.clone());
                for (x, y) in sums(&want).iter().zip(sums(&want64)) {
                    assert!((x - y).abs() <= 1e-5 * (1.0 + y.abs()), "f32 vs f64 norm: {x} vs {y}");
                }
                for &(kern, tol) in &kernels {
                    let mut sk = s0.clone();
                    let got = run(kern, true, &mut sk);
                    let (gs, ws) = (sums(&got), sums(&want));
                    for (q, (x, y)) in gs.iter().zip(&ws).enumerate() {
                        assert!(x.is_finite(), "n {n} sum {q} not finite");
                        if tol == 0.0 {
                            assert_eq!(x.to_bits(), y.to_bits(), "n {n} sum {q}: {x} vs {y}");
                        } else {
                            assert!((x - y).abs() <= tol * (1.0 + y.abs()), "n {n} sum {q}: {x} vs {y}");
                        }
                    }
                    for (g, h) in [(&sk.gx, &sg.gx), (&sk.gy, &sg.gy), (&sk.gz, &sg.gz)] {
                        for k in 0..n {
                            if tol == 0.0 {
                                assert_eq!(g[k].to_bits(), h[k].to_bits(), "n {n} g[{k}]");
                            } else {
                                assert!((g[k] - h[k]).abs() <= tol as f32 * (1.0 + h[k].abs()), "n {n} g[{k}]");
                            }
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn exp_f32_matches_std_to_a_few_ulp() {
        let mut worst = 0f64;
        let mut x = -87.0f32;
        while x < 88.0 {
            let (got, want) = (exp_f32(x) as f64, (x as f64).exp());
            worst = worst.max((got - want).abs() / want);
            x += 0.0137;
        }
        eprintln!("exp_f32 worst relative error {worst:.2e}");
        assert!(worst < 5e-7, "{worst}");
        assert_eq!(exp_f32(0.0), 1.0);
        assert!(exp_f32(f32::NAN).is_nan());
        assert_eq!(exp_f32(100.0), f32::INFINITY);
        assert_eq!(exp_f32(f32::INFINITY), f32::INFINITY);
        assert!(
            (exp_f32(-100.0) as f64 - (-100f64).exp()).abs() < 3e-45,
            "gradual underflow"
        );
        assert_eq!(exp_f32(f32::NEG_INFINITY), 0.0);
    }
}

#[cfg(test)]
mod row_timing {
    use super::*;
    /// `cargo test --release -p huprior3r-geometry row_timing -- --ignored --nocapture`: ns per
    /// pixel of each row kernel on one in-cache 512-pixel row (f16 store).
    #[test]
    #[ignore]
    fn row_kernel_ns_per_pixel() {
        let n = 512;
        let mut rng = huprior3r_core::Rng::new(5);
        let mut u = || rng.uniform();
        let mut s = Scratch::new(n);
        let mut v = Lanes {
            xs: vec![],
            ys: vec![],
            zs: vec![],
            wt: vec![],
        };
        for k in 0..n {
            let h = |x: f32| half::f16::from_f32(x).to_bits();
            v.xs.push(h(u() - 0.5));
            v.ys.push(h(u() - 0.5));
            v.zs.push(h(1.0 + u()));
            v.wt.push(h(0.1 + u()));
            (s.px[k], s.py[k], s.pz[k]) = (u() - 0.5, u() - 0.5, 1.0 + u());
        }
        let call = RowCall {
            q0: 0,
            t0: 0,
            n,
            a: [0.93, 0.1, -0.02, -0.1, 0.95, 0.05, 0.01, -0.03, 1.02],
            b: [0.01, -0.02, 0.05],
            scale: 0.37,
        };
        let k = RowKernel::detect();
        let reps = 200_000;
        // this thread's time on a CPU (the box is shared: wall time would count the others)
        let cpu_ns = || -> f64 {
            let s = std::fs::read_to_string("/proc/thread-self/schedstat").unwrap_or_default();
            s.split_whitespace().next().and_then(|x| x.parse().ok()).unwrap_or(0.0)
        };
        let t = cpu_ns();
        let mut tot = 0f32;
        for _ in 0..reps {
            let acc = k.run_on(true, &v, call, &mut s);
            tot += acc[0][0];
        }
        let ns = (cpu_ns() - t) / (reps * n) as f64;
        eprintln!("row kernel: {ns:.3} ns per pixel ({tot})");
    }
}
