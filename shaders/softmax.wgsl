// softmax.wgsl — softmax over the last dimension, max-subtracted, in f32:
//   out[r, c] = exp(x[r, c] − max_r) / Σ_k exp(x[r, k] − max_r)
// The rows are every leading index of the tensor (attention scores [heads·Nq, Nk], …).
//
// Bindings (group 0):
//   0 params   uniform Params
//   1 x        array<f32>  [R, C] row-major, element (r, c) at off_x + r*C + c
//   2 out      array<f32>  [R, C] at off_o + r*C + c
//
// Two passes per row: an online maximum and sum (one exp per element: when x exceeds the running
// maximum m the sum is rescaled, s·exp(m − x) + 1, else s + exp(x − m)), then
// out = exp(x − max) / sum. Partial (max, sum) pairs merge as (M, s_a·e^(m_a−M) + s_b·e^(m_b−M)).
//
// Entry points:
//   softmax_lavapipe  lavapipe tuning: one row per invocation, 8 invocations per workgroup, no shared
//                memory or barriers.
//   softmax_gpu  one row per workgroup of 64 invocations, a tree merge in shared memory.

struct Params {
    rows: u32,
    c: u32,
    off_x: u32,
    off_o: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read_write> out: array<f32>;

// ---- lavapipe tuning: one row per invocation ---------------------------------------------------
const CPU_WG: u32 = 8u;

@compute @workgroup_size(8)
fn softmax_lavapipe(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
               @builtin(local_invocation_index) lane: u32) {
    let r = flat_workgroup(wid, nwg) * CPU_WG + lane;
    if (r >= p.rows) {
        return;
    }
    let c = p.c;
    let xb = p.off_x + r * c;
    let ob = p.off_o + r * c;
    let c4 = c & ~3u;
    // Four online (max, sum) accumulators; the first element seeds them with sum 0.
    var m4 = vec4<f32>(x[xb]);
    var s4 = vec4<f32>(0.0);
    for (var k = 0u; k < c4; k += 4u) {
        let v = vec4<f32>(x[xb + k], x[xb + k + 1u], x[xb + k + 2u], x[xb + k + 3u]);
        let d = v - m4;
        let e = exp(-abs(d));
        s4 = select(s4 + e, fma(s4, e, vec4<f32>(1.0)), d > vec4<f32>(0.0));
        m4 = max(m4, v);
    }
    for (var k = c4; k < c; k++) {
        let v = x[xb + k];
        let d = v - m4.x;
        let e = exp(-abs(d));
        s4.x = select(s4.x + e, fma(s4.x, e, 1.0), d > 0.0);
        m4.x = max(m4.x, v);
    }
    let m = max(max(m4.x, m4.y), max(m4.z, m4.w));
    let ss = s4 * exp(m4 - m);
    let inv = 1.0 / ((ss.x + ss.y) + (ss.z + ss.w));
    for (var k = 0u; k < c; k++) {
        out[ob + k] = exp(x[xb + k] - m) * inv;
    }
}

// ---- GPU tuning: one row per workgroup -----------------------------------------------------------
const GPU_WG: u32 = 64u;
var<workgroup> red: array<vec2<f32>, 64>;

// Merges two (max, sum) pairs.
fn merge(a: vec2<f32>, b: vec2<f32>) -> vec2<f32> {
    let m = max(a.x, b.x);
    return vec2<f32>(m, a.y * exp(a.x - m) + b.y * exp(b.x - m));
}

@compute @workgroup_size(64)
fn softmax_gpu(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
               @builtin(local_invocation_index) lane: u32) {
    let r = flat_workgroup(wid, nwg);
    // The whole workgroup returns together, so the barriers below stay uniform.
    if (r >= p.rows) {
        return;
    }
    let c = p.c;
    let xb = p.off_x + r * c;
    let ob = p.off_o + r * c;
    // Lanes past the row end keep (x[0], 0), which merges as nothing.
    var m = x[xb];
    var s = 0.0;
    for (var k = lane; k < c; k += GPU_WG) {
        let v = x[xb + k];
        let d = v - m;
        let e = exp(-abs(d));
        s = select(s + e, fma(s, e, 1.0), d > 0.0);
        m = max(m, v);
    }
    red[lane] = vec2<f32>(m, s);
    workgroupBarrier();
    for (var h = GPU_WG / 2u; h > 0u; h >>= 1u) {
        if (lane < h) {
            red[lane] = merge(red[lane], red[lane + h]);
        }
        workgroupBarrier();
    }
    let tot = red[0];
    let inv = 1.0 / tot.y;
    for (var k = lane; k < c; k += GPU_WG) {
        out[ob + k] = exp(x[xb + k] - tot.x) * inv;
    }
}
