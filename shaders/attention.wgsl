// attention.wgsl — multi-head attention with in-kernel RoPE2D and online softmax (network.md §4–6):
//   out[n, h·dh + d] = Σ_m softmax_m(scale · RoPE(q_h[n]) · RoPE(k_h[m])) · v_h[m, d]
// for every head h; no [Nq, Nk] logits are materialised. The same kernel serves separate q/k/v
// tensors and the fused qkv tensor of the self-attention, through base offsets and row strides.
//
// Bindings (group 0):
//   0 params   uniform Params
//   1 q        array<f32>  query rows: element (n, h·dh + d) at q_base + n*q_stride + h*dh + d
//   2 k        array<f32>  key rows:   element (m, h·dh + d) at k_base + m*k_stride + h*dh + d
//   3 v        array<f32>  value rows: element (m, h·dh + d) at v_base + m*v_stride + h*dh + d
//                          (separate tensors: q/k/v [N, C], strides C, bases the chunk offsets;
//                           fused qkv [N, 3C] = [q | k | v] bound three times: strides 3C, k_base
//                           C, v_base 2C)
//   4 qpos     array<f32>  [Nq, 2] (y, x) at qpos_base + n*2   (read only when p.rope != 0)
//   5 kpos     array<f32>  [Nk, 2] (y, x) at kpos_base + m*2   (read only when p.rope != 0)
//   6 out      array<f32>  [Nq, C] at o_base + n*o_stride + h*dh + d
// `nq` is the chunk's query count (queries are row-split by the planner; keys never are).
// `scale` arrives premultiplied by log2(e): scores are kept in base 2 and exponentiated with exp2.
// RoPE2D (§4): D = dh/2 dims per axis, [0, D) rotated by y and [D, 2D) by x, element j of a half
// pairs with j + D/2, θ_j = base^(−2j/D). With NQ = dh/4 = D/2, a head's dims fall in four
// quarters [0,NQ) [NQ,2NQ) [2NQ,3NQ) [3NQ,4NQ); the kernels hold a head as NQ vec4s
// (e_j, e_{NQ+j}, e_{2NQ+j}, e_{3NQ+j}) so each vec4 is the two rotated pairs of index j.
// Override: NQ = dh/4 (1…64), so every head-dim loop has a constant trip count.
// Entry points: attention_cpu (lavapipe tuning), attention_gpu (shared-memory key/value tiles).

struct Params {
    nq: u32,
    nk: u32,
    heads: u32,
    q_base: u32,
    q_stride: u32,
    k_base: u32,
    k_stride: u32,
    v_base: u32,
    v_stride: u32,
    qpos_base: u32,
    kpos_base: u32,
    o_base: u32,
    o_stride: u32,
    scale: f32,
    log2_base: f32,
    rope: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> qs: array<f32>;
@group(0) @binding(2) var<storage, read> ks: array<f32>;
@group(0) @binding(3) var<storage, read> vs: array<f32>;
@group(0) @binding(4) var<storage, read> qpos: array<f32>;
@group(0) @binding(5) var<storage, read> kpos: array<f32>;
@group(0) @binding(6) var<storage, read_write> out: array<f32>;

override NQ: u32 = 16u;
const MAXQ: u32 = 64u;
const DH_MAX: u32 = 256u;

const TWO_PI_HI: f32 = 6.28318548202514648;   // f32(2π)
const TWO_PI_LO: f32 = -1.74845553e-7;        // 2π − f32(2π)
const INV_TWO_PI: f32 = 0.159154943091895336;
const NEG_BIG: f32 = -3.0e38;

// θ_j = base^(−2j/D), D = 2·NQ.
fn rope_theta(j: u32) -> f32 {
    return exp2(-f32(j) / f32(NQ) * p.log2_base);
}

// (cos, sin) of an angle, reduced to [−π, π] first so short-range sin/cos stay accurate.
fn cos_sin(a: f32) -> vec2<f32> {
    let k = round(a * INV_TWO_PI);
    let r = fma(-k, TWO_PI_LO, fma(-k, TWO_PI_HI, a));
    return vec2<f32>(cos(r), sin(r));
}

// Rotates one quarter-vec4 (a_y, b_y, a_x, b_x) by (cos, sin) of the y angle and of the x angle.
fn rotate4(t: vec4<f32>, cy: vec2<f32>, cx: vec2<f32>) -> vec4<f32> {
    return vec4<f32>(t.x * cy.x - t.y * cy.y, t.y * cy.x + t.x * cy.y,
                     t.z * cx.x - t.w * cx.y, t.w * cx.x + t.z * cx.y);
}

fn load4(buf_sel: u32, base: u32, j: u32) -> vec4<f32> {
    // base points at element 0 of one head row; quarters are NQ apart.
    if (buf_sel == 0u) {
        return vec4<f32>(qs[base + j], qs[base + NQ + j], qs[base + 2u * NQ + j], qs[base + 3u * NQ + j]);
    } else if (buf_sel == 1u) {
        return vec4<f32>(ks[base + j], ks[base + NQ + j], ks[base + 2u * NQ + j], ks[base + 3u * NQ + j]);
    }
    return vec4<f32>(vs[base + j], vs[base + NQ + j], vs[base + 2u * NQ + j], vs[base + 3u * NQ + j]);
}

fn store4(base: u32, j: u32, t: vec4<f32>) {
    out[base + j] = t.x;
    out[base + NQ + j] = t.y;
    out[base + 2u * NQ + j] = t.z;
    out[base + 3u * NQ + j] = t.w;
}

// ---- CPU-device (lavapipe) tuning ----------------------------------------------------------------
// A workgroup is 8 lanes = 8·QL queries of one head; lane l owns queries q0 + l + 8i (i < QL),
// holding their (rotated, pre-scaled) q and the output accumulators in registers. Every lane reads
// the same key and value (broadcast loads). Keys go in blocks of KB: scores of the block, one
// running-max rescale per block, then the P·V accumulation.
const QL: u32 = 2u;
const KB: u32 = 8u;

@compute @workgroup_size(8)
fn attention_cpu(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                 @builtin(local_invocation_index) lane: u32) {
    let qblocks = (p.nq + 8u * QL - 1u) / (8u * QL);
    let flat = flat_workgroup(wid, nwg);
    if (flat >= qblocks * p.heads) {
        return;
    }
    let h = flat / qblocks;
    let q0 = (flat % qblocks) * 8u * QL;
    let hoff = h * 4u * NQ;
    let rope = p.rope != 0u;

    var theta: array<f32, MAXQ>;
    for (var j = 0u; j < NQ; j++) {
        theta[j] = rope_theta(j);
    }
    var q: array<array<vec4<f32>, MAXQ>, QL>;
    var acc: array<array<vec4<f32>, MAXQ>, QL>;
    var m: array<f32, QL>;
    var l: array<f32, QL>;
    for (var i = 0u; i < QL; i++) {
        let n = min(q0 + lane + 8u * i, p.nq - 1u);
        let base = p.q_base + n * p.q_stride + hoff;
        var py = 0.0;
        var px = 0.0;
        if (rope) {
            py = qpos[p.qpos_base + 2u * n];
            px = qpos[p.qpos_base + 2u * n + 1u];
        }
        for (var j = 0u; j < NQ; j++) {
            var t = load4(0u, base, j);
            if (rope) {
                t = rotate4(t, cos_sin(py * theta[j]), cos_sin(px * theta[j]));
            }
            q[i][j] = t * p.scale;
            acc[i][j] = vec4<f32>(0.0);
        }
        m[i] = NEG_BIG;
        l[i] = 0.0;
    }

    for (var kb = 0u; kb < p.nk; kb += KB) {
        var s: array<array<f32, KB>, QL>;
        for (var b = 0u; b < KB; b++) {
            let key = min(kb + b, p.nk - 1u);
            let base = p.k_base + key * p.k_stride + hoff;
            var ky = 0.0;
            var kx = 0.0;
            if (rope) {
                ky = kpos[p.kpos_base + 2u * key];
                kx = kpos[p.kpos_base + 2u * key + 1u];
            }
            var d: array<vec4<f32>, QL>;
            for (var i = 0u; i < QL; i++) {
                d[i] = vec4<f32>(0.0);
            }
            for (var j = 0u; j < NQ; j++) {
                var t = load4(1u, base, j);
                if (rope) {
                    t = rotate4(t, cos_sin(ky * theta[j]), cos_sin(kx * theta[j]));
                }
                for (var i = 0u; i < QL; i++) {
                    d[i] = fma(q[i][j], t, d[i]);
                }
            }
            let valid = kb + b < p.nk;
            for (var i = 0u; i < QL; i++) {
                let sc = (d[i].x + d[i].y) + (d[i].z + d[i].w);
                s[i][b] = select(NEG_BIG, sc, valid);
            }
        }
        var pb: array<array<f32, KB>, QL>;
        for (var i = 0u; i < QL; i++) {
            var mb = m[i];
            for (var b = 0u; b < KB; b++) {
                mb = max(mb, s[i][b]);
            }
            let corr = exp2(m[i] - mb);
            m[i] = mb;
            var lsum = l[i] * corr;
            for (var b = 0u; b < KB; b++) {
                let e = exp2(s[i][b] - mb);
                pb[i][b] = e;
                lsum += e;
            }
            l[i] = lsum;
            for (var j = 0u; j < NQ; j++) {
                acc[i][j] = acc[i][j] * corr;
            }
        }
        for (var b = 0u; b < KB; b++) {
            let key = min(kb + b, p.nk - 1u);
            let base = p.v_base + key * p.v_stride + hoff;
            for (var j = 0u; j < NQ; j++) {
                let t = load4(2u, base, j);
                for (var i = 0u; i < QL; i++) {
                    acc[i][j] = fma(vec4<f32>(pb[i][b]), t, acc[i][j]);
                }
            }
        }
    }

    for (var i = 0u; i < QL; i++) {
        let n = q0 + lane + 8u * i;
        if (n < p.nq) {
            let inv = 1.0 / l[i];
            let base = p.o_base + n * p.o_stride + hoff;
            for (var j = 0u; j < NQ; j++) {
                store4(base, j, acc[i][j] * inv);
            }
        }
    }
}

// ---- GPU tuning: 64 queries per workgroup, key/value tiles in shared memory ----------------------
// One query per thread (q and the accumulator in registers). The 64 threads load a tile of KT keys
// and values into shared memory, rotating the keys while loading (each key once per workgroup),
// then every thread runs the online softmax over the tile.
const GQ: u32 = 64u;
const TILE4: u32 = 512u;                 // vec4s per tile (8 KiB each for keys and values)
override KT: u32 = min(64u, TILE4 / NQ); // keys per tile
var<workgroup> ktile: array<vec4<f32>, TILE4>;
var<workgroup> vtile: array<vec4<f32>, TILE4>;

@compute @workgroup_size(64)
fn attention_gpu(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                 @builtin(local_invocation_index) tid: u32) {
    let qblocks = (p.nq + GQ - 1u) / GQ;
    let flat = flat_workgroup(wid, nwg);
    // The whole workgroup returns together, so the barriers below stay uniform.
    if (flat >= qblocks * p.heads) {
        return;
    }
    let h = flat / qblocks;
    let qn = (flat % qblocks) * GQ + tid;
    let n = min(qn, p.nq - 1u);
    let hoff = h * 4u * NQ;
    let rope = p.rope != 0u;

    var q: array<vec4<f32>, MAXQ>;
    var acc: array<vec4<f32>, MAXQ>;
    {
        let base = p.q_base + n * p.q_stride + hoff;
        var py = 0.0;
        var px = 0.0;
        if (rope) {
            py = qpos[p.qpos_base + 2u * n];
            px = qpos[p.qpos_base + 2u * n + 1u];
        }
        for (var j = 0u; j < NQ; j++) {
            var t = load4(0u, base, j);
            if (rope) {
                let th = rope_theta(j);
                t = rotate4(t, cos_sin(py * th), cos_sin(px * th));
            }
            q[j] = t * p.scale;
            acc[j] = vec4<f32>(0.0);
        }
    }
    var m = NEG_BIG;
    var l = 0.0;
    for (var k0 = 0u; k0 < p.nk; k0 += KT) {
        // Cooperative load of KT keys × NQ vec4s (keys rotated), and the matching values.
        for (var e = tid; e < KT * NQ; e += GQ) {
            let kk = e / NQ;
            let j = e % NQ;
            let key = min(k0 + kk, p.nk - 1u);
            var t = load4(1u, p.k_base + key * p.k_stride + hoff, j);
            if (rope) {
                let th = rope_theta(j);
                t = rotate4(t, cos_sin(kpos[p.kpos_base + 2u * key] * th),
                            cos_sin(kpos[p.kpos_base + 2u * key + 1u] * th));
            }
            ktile[e] = t;
            vtile[e] = load4(2u, p.v_base + key * p.v_stride + hoff, j);
        }
        workgroupBarrier();
        let kn = min(KT, p.nk - k0);
        for (var kk = 0u; kk < kn; kk++) {
            var d = vec4<f32>(0.0);
            for (var j = 0u; j < NQ; j++) {
                d = fma(q[j], ktile[kk * NQ + j], d);
            }
            let sc = (d.x + d.y) + (d.z + d.w);
            let mn = max(m, sc);
            let corr = exp2(m - mn);
            let e = exp2(sc - mn);
            l = l * corr + e;
            m = mn;
            for (var j = 0u; j < NQ; j++) {
                acc[j] = fma(vec4<f32>(e), vtile[kk * NQ + j], acc[j] * corr);
            }
        }
        workgroupBarrier();
    }
    if (qn < p.nq) {
        let inv = 1.0 / l;
        let base = p.o_base + qn * p.o_stride + hoff;
        for (var j = 0u; j < NQ; j++) {
            store4(base, j, acc[j] * inv);
        }
    }
}
