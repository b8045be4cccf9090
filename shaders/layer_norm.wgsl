// layer_norm.wgsl — LayerNorm with x, weight and bias in storage buffers, on top of
// layer_norm_common.wgsl (the formula, Params):
//   1 x        array<f32>  [R, C] row-major, element (r, c) at off_x + r*C + c
//   2 weight   array<u32>  [C] gamma: f32 bits, or (W_F16) two f16 per word, element 2i low
//   3 bias     array<u32>  [C] beta, same storage type as weight
//   4 out      array<f32>  [R, C] at off_o + r*C + c
// Entry points:
//   layer_norm_lavapipe  lavapipe tuning: one row per invocation, 8 invocations per workgroup, no
//                   shared memory or barriers.
//   layer_norm_gpu  one row per workgroup of 64 invocations, tree reductions in shared memory.

@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read> weight: array<u32>;
@group(0) @binding(3) var<storage, read> bias: array<u32>;
@group(0) @binding(4) var<storage, read_write> out: array<f32>;

override W_F16: bool = false;

fn load_weight(i: u32) -> f32 {
    if (W_F16) {
        let pair = unpack2x16float(weight[i >> 1u]);
        return select(pair.x, pair.y, (i & 1u) == 1u);
    }
    return bitcast<f32>(weight[i]);
}

fn load_bias(i: u32) -> f32 {
    if (W_F16) {
        let pair = unpack2x16float(bias[i >> 1u]);
        return select(pair.x, pair.y, (i & 1u) == 1u);
    }
    return bitcast<f32>(bias[i]);
}

// ---- lavapipe tuning: one row per invocation ---------------------------------------------------
const CPU_WG: u32 = 8u;

@compute @workgroup_size(8)
fn layer_norm_lavapipe(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                  @builtin(local_invocation_index) lane: u32) {
    let r = flat_workgroup(wid, nwg) * CPU_WG + lane;
    if (r >= p.rows) {
        return;
    }
    let c = p.c;
    let xb = p.off_x + r * c;
    let ob = p.off_o + r * c;
    let c4 = c & ~3u;
    // Pass 1: provisional mean, four accumulators.
    var s = vec4<f32>(0.0);
    for (var k = 0u; k < c4; k += 4u) {
        s += vec4<f32>(x[xb + k], x[xb + k + 1u], x[xb + k + 2u], x[xb + k + 3u]);
    }
    for (var k = c4; k < c; k++) {
        s.x += x[xb + k];
    }
    let inv_c = 1.0 / f32(c);
    let m0 = ((s.x + s.y) + (s.z + s.w)) * inv_c;
    // Pass 2: shifted first and second moments.
    var s1 = vec4<f32>(0.0);
    var s2 = vec4<f32>(0.0);
    for (var k = 0u; k < c4; k += 4u) {
        let d = vec4<f32>(x[xb + k], x[xb + k + 1u], x[xb + k + 2u], x[xb + k + 3u]) - m0;
        s1 += d;
        s2 = fma(d, d, s2);
    }
    for (var k = c4; k < c; k++) {
        let d = x[xb + k] - m0;
        s1.x += d;
        s2.x = fma(d, d, s2.x);
    }
    let dm = ((s1.x + s1.y) + (s1.z + s1.w)) * inv_c;
    let variance = max(((s2.x + s2.y) + (s2.z + s2.w)) * inv_c - dm * dm, 0.0);
    let rstd = 1.0 / sqrt(variance + p.eps);
    // Pass 3: normalise and apply the affine transform.
    for (var k = 0u; k < c; k++) {
        let v = ((x[xb + k] - m0) - dm) * rstd;
        out[ob + k] = fma(v, load_weight(k), load_bias(k));
    }
}

// ---- GPU tuning: one row per workgroup -----------------------------------------------------------
const GPU_WG: u32 = 64u;
var<workgroup> red1: array<f32, 64>;
var<workgroup> red2: array<vec2<f32>, 64>;

@compute @workgroup_size(64)
fn layer_norm_gpu(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                  @builtin(local_invocation_index) lane: u32) {
    let r = flat_workgroup(wid, nwg);
    // The whole workgroup returns together, so the barriers below stay uniform.
    if (r >= p.rows) {
        return;
    }
    let c = p.c;
    let xb = p.off_x + r * c;
    let ob = p.off_o + r * c;
    var s = 0.0;
    for (var k = lane; k < c; k += GPU_WG) {
        s += x[xb + k];
    }
    red1[lane] = s;
    workgroupBarrier();
    for (var h = GPU_WG / 2u; h > 0u; h >>= 1u) {
        if (lane < h) {
            red1[lane] += red1[lane + h];
        }
        workgroupBarrier();
    }
    let inv_c = 1.0 / f32(c);
    let m0 = red1[0] * inv_c;
    var m = vec2<f32>(0.0);
    for (var k = lane; k < c; k += GPU_WG) {
        let d = x[xb + k] - m0;
        m += vec2<f32>(d, d * d);
    }
    red2[lane] = m;
    workgroupBarrier();
    for (var h = GPU_WG / 2u; h > 0u; h >>= 1u) {
        if (lane < h) {
            red2[lane] += red2[lane + h];
        }
        workgroupBarrier();
    }
    let tot = red2[0];
    let dm = tot.x * inv_c;
    let variance = max(tot.y * inv_c - dm * dm, 0.0);
    let rstd = 1.0 / sqrt(variance + p.eps);
    for (var k = lane; k < c; k += GPU_WG) {
        let v = ((x[xb + k] - m0) - dm) * rstd;
        out[ob + k] = fma(v, load_weight(k), load_bias(k));
    }
}
