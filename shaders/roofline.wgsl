// roofline.wgsl — the device's limits, measured by micro-kernels (crates/engine/src/roofline.rs):
// the peak FMA rate and the streaming read bandwidth through a storage buffer and through a
// texture. No graph op launches these; `huprior3r bench-ops` and the profiler set every kernel's
// GFLOP/s and GB/s against them.
//
// Bindings (group 0):
//   0 p      uniform RooflineParams
//   1 src    array<vec4<f32>>  the stream (stream_storage): count·iters vec4s, invocation i reads
//            i, i + count, i + 2·count, … (consecutive lanes read consecutive vec4s)
//   2 out    array<f32>        one result per invocation
//   3 tex    texture_2d<f32>   rgba32float, the stream (stream_texture): width × rows·iters texels,
//            invocation i reads column i % width of rows i / width + k·rows
//
// Entry points:
//   fma_c8, fma_c12, fma_c16  C independent scalar chains x ← fma(x, a, b), 8 steps per chain per
//            loop iteration, `iters` iterations; out = the chains' sum (so nothing is dead code).
//            On lavapipe (Zen 3, AVX2) 8 steps per iteration measured 15–30 % above 4 (the loop's
//            per-iteration mask and branch work is not free there) and 16 was slower again.
//            Chain c of invocation i starts at (i mod 1024)/1024 + c/8. With |a| < 1 the recurrence
//            is contractive, so rounding differences between devices stay at the f32 noise level.
//            Several chain counts because the best one depends on FMA latency × issue width and
//            on the register budget (16 ymm registers on AVX2 under lavapipe).
//   stream_storage  `iters` vec4 loads per invocation (a multiple of 4, four accumulators);
//            out = the sum of what it read.
//   stream_texture  the same through textureLoad.
//
// Workgroups of 64 invocations on a grid of up to 65535 × Y workgroups: the flat invocation id
// is (wid.x + wid.y · nwg.x) · 64 + lane, ids ≥ count return.

struct RooflineParams {
    count: u32,
    iters: u32,
    width: u32,
    rows: u32,
    a: f32,
    b: f32,
    pad0: u32,
    pad1: u32,
}

@group(0) @binding(0) var<uniform> p: RooflineParams;
@group(0) @binding(1) var<storage, read> src: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> out: array<f32>;
@group(0) @binding(3) var tex: texture_2d<f32>;

const WG: u32 = 64u;

fn invocation(wid: vec3<u32>, nwg: vec3<u32>, lane: u32) -> u32 {
    return (wid.x + wid.y * nwg.x) * WG + lane;
}

fn start(i: u32) -> f32 {
    return f32(i % 1024u) * (1.0 / 1024.0);
}

// ---- peak FMA rate ---------------------------------------------------------------------------

@compute @workgroup_size(64)
fn fma_c8(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
          @builtin(local_invocation_index) lane: u32) {
    let i = invocation(wid, nwg, lane);
    if (i >= p.count) {
        return;
    }
    let a = p.a;
    let b = p.b;
    let s = start(i);
    var x0 = s;
    var x1 = s + 0.125;
    var x2 = s + 0.25;
    var x3 = s + 0.375;
    var x4 = s + 0.5;
    var x5 = s + 0.625;
    var x6 = s + 0.75;
    var x7 = s + 0.875;
    for (var k = 0u; k < p.iters; k++) {
        x0 = fma(fma(fma(fma(fma(fma(fma(fma(x0, a, b), a, b), a, b), a, b), a, b), a, b), a, b), a, b);
        x1 = fma(fma(fma(fma(fma(fma(fma(fma(x1, a, b), a, b), a, b), a, b), a, b), a, b), a, b), a, b);
        x2 = fma(fma(fma(fma(fma(fma(fma(fma(x2, a, b), a, b), a, b), a, b), a, b), a, b), a, b), a, b);
        x3 = fma(fma(fma(fma(fma(fma(fma(fma(x3, a, b), a, b), a, b), a, b), a, b), a, b), a, b), a, b);
        x4 = fma(fma(fma(fma(fma(fma(fma(fma(x4, a, b), a, b), a, b), a, b), a, b), a, b), a, b), a, b);
        x5 = fma(fma(fma(fma(fma(fma(fma(fma(x5, a, b), a, b), a, b), a, b), a, b), a, b), a, b), a, b);
        x6 = fma(fma(fma(fma(fma(fma(fma(fma(x6, a, b), a, b), a, b), a, b), a, b), a, b), a, b), a, b);
        x7 = fma(fma(fma(fma(fma(fma(fma(fma(x7, a, b), a, b), a, b), a, b), a, b), a, b), a, b), a, b);
    }
    out[i] = x0 + x1 + x2 + x3 + x4 + x5 + x6 + x7;
}

@compute @workgroup_size(64)
fn fma_c12(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
           @builtin(local_invocation_index) lane: u32) {
    let i = invocation(wid, nwg, lane);
    if (i >= p.count) {
        return;
    }
    let a = p.a;
    let b = p.b;
    let s = start(i);
    var x0 = s;
    var x1 = s + 0.125;
    var x2 = s + 0.25;
    var x3 = s + 0.375;
    var x4 = s + 0.5;
    var x5 = s + 0.625;
    var x6 = s + 0.75;
    var x7 = s + 0.875;
    var x8 = s + 1.0;
    var x9 = s + 1.125;
    var x10 = s + 1.25;
    var x11 = s + 1.375;
    for (var k = 0u; k < p.iters; k++) {
        x0 = fma(fma(fma(fma(fma(fma(fma(fma(x0, a, b), a, b), a, b), a, b), a, b), a, b), a, b), a, b);
        x1 = fma(fma(fma(fma(fma(fma(fma(fma(x1, a, b), a, b), a, b), a, b), a, b), a, b), a, b), a, b);
        x2 = fma(fma(fma(fma(fma(fma(fma(fma(x2, a, b), a, b), a, b), a, b), a, b), a, b), a, b), a, b);
        x3 = fma(fma(fma(fma(fma(fma(fma(fma(x3, a, b), a, b), a, b), a, b), a, b), a, b), a, b), a, b);
        x4 = fma(fma(fma(fma(fma(fma(fma(fma(x4, a, b), a, b), a, b), a, b), a, b), a, b), a, b), a, b);
        x5 = fma(fma(fma(fma(fma(fma(fma(fma(x5, a, b), a, b), a, b), a, b), a, b), a, b), a, b), a, b);
        x6 = fma(fma(fma(fma(fma(fma(fma(fma(x6, a, b), a, b), a, b), a, b), a, b), a, b), a, b), a, b);
        x7 = fma(fma(fma(fma(fma(fma(fma(fma(x7, a, b), a, b), a, b), a, b), a, b), a, b), a, b), a, b);
        x8 = fma(fma(fma(fma(fma(fma(fma(fma(x8, a, b), a, b), a, b), a, b), a, b), a, b), a, b), a, b);
        x9 = fma(fma(fma(fma(fma(fma(fma(fma(x9, a, b), a, b), a, b), a, b), a, b), a, b), a, b), a, b);
        x10 = fma(fma(fma(fma(fma(fma(fma(fma(x10, a, b), a, b), a, b), a, b), a, b), a, b), a, b), a, b);
        x11 = fma(fma(fma(fma(fma(fma(fma(fma(x11, a, b), a, b), a, b), a, b), a, b), a, b), a, b), a, b);
    }
    out[i] = x0 + x1 + x2 + x3 + x4 + x5 + x6 + x7 + x8 + x9 + x10 + x11;
}

@compute @workgroup_size(64)
fn fma_c16(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
           @builtin(local_invocation_index) lane: u32) {
    let i = invocation(wid, nwg, lane);
    if (i >= p.count) {
        return;
    }
    let a = p.a;
    let b = p.b;
    let s = start(i);
    var x0 = s;
    var x1 = s + 0.125;
    var x2 = s + 0.25;
    var x3 = s + 0.375;
    var x4 = s + 0.5;
    var x5 = s + 0.625;
    var x6 = s + 0.75;
    var x7 = s + 0.875;
    var x8 = s + 1.0;
    var x9 = s + 1.125;
    var x10 = s + 1.25;
    var x11 = s + 1.375;
    var x12 = s + 1.5;
    var x13 = s + 1.625;
    var x14 = s + 1.75;
    var x15 = s + 1.875;
    for (var k = 0u; k < p.iters; k++) {
        x0 = fma(fma(fma(fma(fma(fma(fma(fma(x0, a, b), a, b), a, b), a, b), a, b), a, b), a, b), a, b);
        x1 = fma(fma(fma(fma(fma(fma(fma(fma(x1, a, b), a, b), a, b), a, b), a, b), a, b), a, b), a, b);
        x2 = fma(fma(fma(fma(fma(fma(fma(fma(x2, a, b), a, b), a, b), a, b), a, b), a, b), a, b), a, b);
        x3 = fma(fma(fma(fma(fma(fma(fma(fma(x3, a, b), a, b), a, b), a, b), a, b), a, b), a, b), a, b);
        x4 = fma(fma(fma(fma(fma(fma(fma(fma(x4, a, b), a, b), a, b), a, b), a, b), a, b), a, b), a, b);
        x5 = fma(fma(fma(fma(fma(fma(fma(fma(x5, a, b), a, b), a, b), a, b), a, b), a, b), a, b), a, b);
        x6 = fma(fma(fma(fma(fma(fma(fma(fma(x6, a, b), a, b), a, b), a, b), a, b), a, b), a, b), a, b);
        x7 = fma(fma(fma(fma(fma(fma(fma(fma(x7, a, b), a, b), a, b), a, b), a, b), a, b), a, b), a, b);
        x8 = fma(fma(fma(fma(fma(fma(fma(fma(x8, a, b), a, b), a, b), a, b), a, b), a, b), a, b), a, b);
        x9 = fma(fma(fma(fma(fma(fma(fma(fma(x9, a, b), a, b), a, b), a, b), a, b), a, b), a, b), a, b);
        x10 = fma(fma(fma(fma(fma(fma(fma(fma(x10, a, b), a, b), a, b), a, b), a, b), a, b), a, b), a, b);
        x11 = fma(fma(fma(fma(fma(fma(fma(fma(x11, a, b), a, b), a, b), a, b), a, b), a, b), a, b), a, b);
        x12 = fma(fma(fma(fma(fma(fma(fma(fma(x12, a, b), a, b), a, b), a, b), a, b), a, b), a, b), a, b);
        x13 = fma(fma(fma(fma(fma(fma(fma(fma(x13, a, b), a, b), a, b), a, b), a, b), a, b), a, b), a, b);
        x14 = fma(fma(fma(fma(fma(fma(fma(fma(x14, a, b), a, b), a, b), a, b), a, b), a, b), a, b), a, b);
        x15 = fma(fma(fma(fma(fma(fma(fma(fma(x15, a, b), a, b), a, b), a, b), a, b), a, b), a, b), a, b);
    }
    out[i] = x0 + x1 + x2 + x3 + x4 + x5 + x6 + x7 + x8 + x9 + x10 + x11 + x12 + x13 + x14 + x15;
}

// ---- streaming read bandwidth ----------------------------------------------------------------

@compute @workgroup_size(64)
fn stream_storage(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                  @builtin(local_invocation_index) lane: u32) {
    let i = invocation(wid, nwg, lane);
    if (i >= p.count) {
        return;
    }
    let stride = p.count;
    var a0 = vec4<f32>(0.0);
    var a1 = vec4<f32>(0.0);
    var a2 = vec4<f32>(0.0);
    var a3 = vec4<f32>(0.0);
    var j = i;
    for (var k = 0u; k < p.iters; k += 4u) {
        a0 += src[j];
        a1 += src[j + stride];
        a2 += src[j + 2u * stride];
        a3 += src[j + 3u * stride];
        j += 4u * stride;
    }
    let s = (a0 + a1) + (a2 + a3);
    out[i] = (s.x + s.y) + (s.z + s.w);
}

@compute @workgroup_size(64)
fn stream_texture(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                  @builtin(local_invocation_index) lane: u32) {
    let i = invocation(wid, nwg, lane);
    if (i >= p.count) {
        return;
    }
    let x = i % p.width;
    let rows = p.rows;
    var y = i / p.width;
    var a0 = vec4<f32>(0.0);
    var a1 = vec4<f32>(0.0);
    var a2 = vec4<f32>(0.0);
    var a3 = vec4<f32>(0.0);
    for (var k = 0u; k < p.iters; k += 4u) {
        a0 += textureLoad(tex, vec2<u32>(x, y), 0);
        a1 += textureLoad(tex, vec2<u32>(x, y + rows), 0);
        a2 += textureLoad(tex, vec2<u32>(x, y + 2u * rows), 0);
        a3 += textureLoad(tex, vec2<u32>(x, y + 3u * rows), 0);
        y += 4u * rows;
    }
    let s = (a0 + a1) + (a2 + a3);
    out[i] = (s.x + s.y) + (s.z + s.w);
}
