// common.wgsl — helpers prepended to every shader module of the library (the `wgsl_source!` of
// each kernel family, crates/engine/src/ops/*.rs and crates/model/src/kernels/).

// erf(x) to ~1.2e-7 absolute: the complementary-error-function Chebyshev fit of Numerical
// Recipes (erfc), which stays accurate in the tails where the GELU of large |x| lives.
fn erf_f32(x: f32) -> f32 {
    let z = abs(x);
    let t = 1.0 / (1.0 + 0.5 * z);
    let r = t * exp(-z * z - 1.26551223 + t * (1.00002368 + t * (0.37409196 + t * (0.09678418 +
        t * (-0.18628806 + t * (0.27886807 + t * (-1.13520398 + t * (1.48851587 +
        t * (-0.82215223 + t * 0.17087277)))))))));
    return select(r - 1.0, 1.0 - r, x >= 0.0);
}

// Exact (erf) GELU, as nn.GELU() with approximate='none'.
fn gelu_f32(x: f32) -> f32 {
    return 0.5 * x * (1.0 + erf_f32(x * 0.70710678118654752));
}

fn sigmoid_f32(x: f32) -> f32 {
    return 1.0 / (1.0 + exp(-x));
}

// exp(x) - 1 without cancellation near 0 (Kahan's trick: the rounding of exp cancels).
fn expm1_f32(x: f32) -> f32 {
    if (abs(x) < 1e-5) {
        return x + 0.5 * x * x;
    }
    let u = exp(x);
    if (u == 1.0) {
        return x;
    }
    let um1 = u - 1.0;
    if (um1 == -1.0) {
        return -1.0;
    }
    if (abs(x) > 0.5) {
        return um1;
    }
    return um1 * x / log(u);
}

// Flat workgroup id of a grid spread over x and y (ops::grid_1d).
fn flat_workgroup(wid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return wid.x + wid.y * nwg.x;
}
