// softmax.wgsl — softmax over the last dimension, max-subtracted, in f32:
//   out[r, c] = exp(x[r, c] − max_r) / Σ_k exp(x[r, k] − max_r)
// The rows are every leading index of the tensor (attention scores [heads·Nq, Nk], …).
//
// Bindings (group 0):
//   0 params   uniform Params
//   1 x        array<f32>  [R, C] row-major, element (r, c) at off_x + r*C + c
//   2 out      array<f32>  [R, C] at off_o + r*C + c
//
// Three passes per row: the maximum, exp(x − max) written to out while summing, then the scale
// by 1/sum (so exp runs once per element).
//
// Entry points:
//   softmax_cpu  lavapipe tuning: one row per invocation, 8 invocations per workgroup, no shared
//                memory or barriers.
//   softmax_gpu  one row per workgroup of 64 invocations, tree reductions in shared memory.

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
fn softmax_cpu(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
               @builtin(local_invocation_index) lane: u32) {
    let r = flat_workgroup(wid, nwg) * CPU_WG + lane;
    if (r >= p.rows) {
        return;
    }
    let c = p.c;
    let xb = p.off_x + r * c;
    let ob = p.off_o + r * c;
    let c4 = c & ~3u;
    var m4 = vec4<f32>(x[xb]);
    for (var k = 0u; k < c4; k += 4u) {
        m4 = max(m4, vec4<f32>(x[xb + k], x[xb + k + 1u], x[xb + k + 2u], x[xb + k + 3u]));
    }
    for (var k = c4; k < c; k++) {
        m4.x = max(m4.x, x[xb + k]);
    }
    let m = max(max(m4.x, m4.y), max(m4.z, m4.w));
    var s4 = vec4<f32>(0.0);
    for (var k = 0u; k < c4; k += 4u) {
        let e = exp(vec4<f32>(x[xb + k], x[xb + k + 1u], x[xb + k + 2u], x[xb + k + 3u]) - m);
        out[ob + k] = e.x;
        out[ob + k + 1u] = e.y;
        out[ob + k + 2u] = e.z;
        out[ob + k + 3u] = e.w;
        s4 += e;
    }
    for (var k = c4; k < c; k++) {
        let e = exp(x[xb + k] - m);
        out[ob + k] = e;
        s4.x += e;
    }
    let inv = 1.0 / ((s4.x + s4.y) + (s4.z + s4.w));
    for (var k = 0u; k < c; k++) {
        out[ob + k] *= inv;
    }
}

// ---- GPU tuning: one row per workgroup -----------------------------------------------------------
const GPU_WG: u32 = 64u;
var<workgroup> red: array<f32, 64>;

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
    var m = x[xb];
    for (var k = lane; k < c; k += GPU_WG) {
        m = max(m, x[xb + k]);
    }
    red[lane] = m;
    workgroupBarrier();
    for (var h = GPU_WG / 2u; h > 0u; h >>= 1u) {
        if (lane < h) {
            red[lane] = max(red[lane], red[lane + h]);
        }
        workgroupBarrier();
    }
    let mx = red[0];
    // Everyone has read the maximum before the sums overwrite it.
    workgroupBarrier();
    var s = 0.0;
    for (var k = lane; k < c; k += GPU_WG) {
        let e = exp(x[xb + k] - mx);
        out[ob + k] = e;
        s += e;
    }
    red[lane] = s;
    workgroupBarrier();
    for (var h = GPU_WG / 2u; h > 0u; h >>= 1u) {
        if (lane < h) {
            red[lane] += red[lane + h];
        }
        workgroupBarrier();
    }
    let inv = 1.0 / red[0];
    // Each invocation rescales the elements it wrote itself.
    for (var k = lane; k < c; k += GPU_WG) {
        out[ob + k] *= inv;
    }
}
