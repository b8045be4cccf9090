//! The synthetic generator's prior corruptions: a "monocular depth" that errs as a real relative
//! depth estimator does, and an "SMPL depth" as a fitted body model gives it.
//!
//! Mono depth of frame k, from the ground truth D:
//!   1. blur: a separable Gaussian (σ = `blur` px) over D, so depth edges smear across objects;
//!   2. a mild power law D^γ (γ per scene, a far-range compression) times a smooth low-frequency
//!      field 1 + a·Σ cos(…) (three random plane waves per scene, drifting per frame);
//!   3. an unknown affine map s_k·(…) + t_k: a per-scene scale and shift, jittered per frame;
//!   4. multiplicative Gaussian noise (σ = `noise`).
//!
//! SMPL depth: the fitted bodies (scene.rs `Person::perturbed`: size, width, position and gait a
//! little off, so the silhouette is slightly wrong) rendered alone, metric, plus a per-frame offset
//! and per-pixel Gaussian noise; 0 where no fitted body is.

use huprior3r_core::Rng;

use super::scene::{gauss, unif, Scene};

/// The size of the mono corruption (the defaults are what `huprior3r synth` writes).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MonoParams {
    /// Edge blur σ, pixels.
    pub blur: f64,
    /// Amplitude of the low-frequency multiplicative field (summed over its waves).
    pub warp: f64,
    /// Multiplicative per-pixel noise σ.
    pub noise: f64,
    /// Per-frame relative jitter of the scale.
    pub scale_jitter: f64,
}

impl Default for MonoParams {
    fn default() -> Self {
        MonoParams {
            blur: 1.0,
            warp: 0.08,
            noise: 0.01,
            scale_jitter: 0.08,
        }
    }
}

/// The per-scene part of the mono corruption (fixed across frames except where noted).
#[derive(Debug, Clone, PartialEq)]
pub struct MonoModel {
    /// The corruption's size.
    pub params: MonoParams,
    /// Base scale s (the per-frame s_k jitters around it).
    pub scale: f64,
    /// Base shift, in units of the scaled depth.
    pub shift: f64,
    /// The power-law exponent γ.
    pub gamma: f64,
    /// Plane waves: (kx, ky, phase, drift rad/frame, weight).
    pub waves: [(f64, f64, f64, f64, f64); 3],
}

/// Per-frame values of the mono corruption, written to scene.json.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MonoFrame {
    /// The frame's scale s_k.
    pub scale: f64,
    /// The frame's shift t_k.
    pub shift: f64,
}

impl MonoModel {
    /// The model of one scene, drawn from `rng`.
    pub fn random(rng: &mut Rng, params: MonoParams) -> MonoModel {
        let scale = (unif(rng, (0.3f64).ln(), (3.0f64).ln())).exp();
        MonoModel {
            params,
            scale,
            shift: unif(rng, 0.0, 0.6) * scale,
            gamma: unif(rng, 0.85, 1.0),
            waves: std::array::from_fn(|_| {
                let ang = unif(rng, 0.0, std::f64::consts::PI);
                let freq = unif(rng, 0.5, 2.0);
                (
                    freq * ang.cos(),
                    freq * ang.sin(),
                    unif(rng, 0.0, 6.283),
                    unif(rng, -0.08, 0.08),
                    unif(rng, 0.5, 1.0),
                )
            }),
        }
    }

    /// The mono depth of frame `k` (`w × h`, ground truth `gt`), drawing the noise from `rng`.
    pub fn apply(&self, gt: &[f32], w: usize, h: usize, k: usize, rng: &mut Rng) -> (Vec<f32>, MonoFrame) {
        let p = &self.params;
        let blurred = gaussian_blur(gt, w, h, p.blur);
        let s = self.scale * (1.0 + p.scale_jitter * gauss(rng)).max(0.5);
        let t = self.shift * (1.0 + 0.2 * gauss(rng)).max(0.0);
        let wsum: f64 = self.waves.iter().map(|w| w.4).sum();
        let mut out = Vec::with_capacity(gt.len());
        for v in 0..h {
            for u in 0..w {
                let (x, y) = (u as f64 / w as f64, v as f64 / h as f64);
                let field: f64 = self
                    .waves
                    .iter()
                    .map(|&(kx, ky, ph, dr, wt)| {
                        wt * (std::f64::consts::TAU * (kx * x + ky * y) + ph + dr * k as f64).cos()
                    })
                    .sum::<f64>()
                    / wsum;
                let d = blurred[v * w + u] as f64;
                let z = d.max(1e-3).powf(self.gamma) * (1.0 + p.warp * field);
                let z = (s * z + t) * (1.0 + p.noise * gauss(rng));
                out.push(z.max(1e-4) as f32);
            }
        }
        (out, MonoFrame { scale: s, shift: t })
    }
}

/// A separable Gaussian blur (σ pixels, radius 3σ), edges clamped.
pub fn gaussian_blur(src: &[f32], w: usize, h: usize, sigma: f64) -> Vec<f32> {
    if sigma <= 0.0 {
        return src.to_vec();
    }
    let r = (3.0 * sigma).ceil() as i64;
    let mut k: Vec<f64> = (-r..=r)
        .map(|i| (-(i * i) as f64 / (2.0 * sigma * sigma)).exp())
        .collect();
    let sum: f64 = k.iter().sum();
    k.iter_mut().for_each(|x| *x /= sum);
    let pass = |src: &[f32], horizontal: bool| -> Vec<f32> {
        let mut out = vec![0f32; src.len()];
        for y in 0..h as i64 {
            for x in 0..w as i64 {
                let mut acc = 0.0;
                for (j, kj) in k.iter().enumerate() {
                    let o = j as i64 - r;
                    let (xx, yy) = if horizontal {
                        ((x + o).clamp(0, w as i64 - 1), y)
                    } else {
                        (x, (y + o).clamp(0, h as i64 - 1))
                    };
                    acc += kj * src[(yy * w as i64 + xx) as usize] as f64;
                }
                out[(y * w as i64 + x) as usize] = acc as f32;
            }
        }
        out
    };
    pass(&pass(src, true), false)
}

/// The SMPL depth of a frame from the fitted bodies' depth (0 = none): a per-frame offset
/// (σ 1 cm) and per-pixel noise (σ 4 mm), metric.
pub fn smpl_depth(fitted: &[f32], rng: &mut Rng) -> Vec<f32> {
    let offset = 0.01 * gauss(rng);
    fitted
        .iter()
        .map(|&z| {
            if z > 0.0 {
                ((z as f64 + offset + 0.004 * gauss(rng)).max(0.05)) as f32
            } else {
                0.0
            }
        })
        .collect()
}

/// The mono model of a scene (its own stream, so adding a field to the scene keeps it).
pub fn mono_model(scene: &Scene, params: MonoParams) -> MonoModel {
    MonoModel::random(&mut Rng::new(scene.noise_seed ^ 0x6D6F_6E6F), params)
}
