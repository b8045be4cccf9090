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
//   7 ks4      array<vec4<f32>>  the k binding again, as vec4 (attention_cpu; every base, stride
//   8 vs4      array<vec4<f32>>  and head offset is a multiple of 4 since dh % 4 == 0)
// `nq` is the chunk's query count (queries are row-split by the planner; keys never are).
// `scale` arrives premultiplied by log2(e): scores are kept in base 2 and exponentiated with exp2.
// RoPE2D (§4): D = dh/2 dims per axis, [0, D) rotated by y and [D, 2D) by x, element j of a half
// pairs with j + D/2, θ_j = base^(−2j/D). With NQ = dh/4 = D/2, a head's dims fall in four
// quarters [0,NQ) [NQ,2NQ) [2NQ,3NQ) [3NQ,4NQ); the kernels hold a head as NQ vec4s
// (e_j, e_{NQ+j}, e_{2NQ+j}, e_{3NQ+j}) so each vec4 is the two rotated pairs of index j.
// Override: NQ = dh/4 (1…64), so every head-dim loop has a constant trip count.
// Entry points: attention_cpu (lavapipe tuning, dh ≤ 64), attention_cpu_loop (lavapipe tuning, any
// dh), attention_gpu (shared-memory key/value tiles).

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
@group(0) @binding(7) var<storage, read> ks4: array<vec4<f32>>;
@group(0) @binding(8) var<storage, read> vs4: array<vec4<f32>>;

override NQ: u32 = 16u;
override ROPE: bool = false;
const MAXQ: u32 = 64u;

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

// ---- CPU-device (lavapipe) tuning, dh ≤ 64 (NQ ≤ 16): attention_cpu -------------------------------
// A workgroup is 8 lanes = 96 queries of one head; lane l owns queries q0 + l + 8i (i < 12), holding
// their rotated, pre-scaled q (qv) and output accumulators (av) in registers. Every lane reads the
// same key and value, so each loaded element feeds 12 queries per lane. Keys go in blocks of 8: the
// block's scores, one running-max rescale, then the P·V accumulation.
// Three llvmpipe facts shape this kernel: (1) a private array stays in registers only when every
// index is a constant, and naga's loop bounding keeps the driver from unrolling loops, so the
// head-dim and query loops are spelled out as calls with literal arguments (constant after
// inlining; the NQ guards fold away); (2) a storage load runs a per-lane loop unless its address is
// a compile-time constant, so loads, not FMAs, set the speed: keys and values are read as vec4
// (bindings 7, 8) and each loaded element feeds 12 queries; (3) its sin/cos cost ~40 instructions
// each, so RoPE angles use sincos4 below.
// Register layout: "contiguous", vec4 u holds dims 4u..4u+3. With RoPE and NQ % 4 == 0 the pairs
// (j, j + NQ) are vec4 u and u + G (G = NQ/4), so rotation stays vec4-wide. With RoPE and
// NQ % 4 != 0, q and k use the quarter layout of the header (vec4 j = dims j, NQ+j, 2NQ+j, 3NQ+j)
// and scalar loads; values and accumulators are always contiguous.
const CQ: u32 = 96u;                      // queries per workgroup (8 lanes × 12)
override G: u32 = NQ / 4u;
override QUARTER: bool = ROPE && (NQ % 4u != 0u);
var<private> qv: array<vec4<f32>, 192>;    // [i*16 + u]: query i, vec4 u (rotated, scaled)
var<private> av: array<vec4<f32>, 192>;    // [i*16 + u]: accumulators, contiguous layout
var<private> th4: array<vec4<f32>, 4>;     // θ_{4g+e}
var<private> dp: array<vec4<f32>, 12>;      // partial dot products of the 12 queries
var<private> sc: array<array<vec4<f32>, 8>, 3>;  // block scores [query group][key], a vec4 = 4 queries
var<private> hoff: u32;                    // element offset of the head in a row

struct SinCos {
    s: vec4<f32>,
    c: vec4<f32>,
}

const TWO_OVER_PI: f32 = 0.636619772367581343;
const PIO2_HI: f32 = 1.57079637050628662;      // f32(π/2)
const PIO2_LO: f32 = -4.37113900018624283e-8;  // π/2 − f32(π/2)

// sin and cos of four angles: a = k·π/2 + t with |t| ≤ π/4, minimax polynomials in t (≈1e-7
// absolute), then the quadrant k mod 4 swaps and negates.
fn sincos4(a: vec4<f32>) -> SinCos {
    let k = round(a * TWO_OVER_PI);
    let t = fma(-k, vec4<f32>(PIO2_LO), fma(-k, vec4<f32>(PIO2_HI), a));
    let t2 = t * t;
    let sp = fma(fma(fma(vec4<f32>(-1.9515295891e-4), t2, vec4<f32>(8.3321608736e-3)), t2,
                     vec4<f32>(-1.6666654611e-1)), t2 * t, t);
    let cp = fma(fma(fma(fma(vec4<f32>(2.443315711809948e-5), t2,
                             vec4<f32>(-1.388731625493765e-3)), t2,
                         vec4<f32>(4.166664568298827e-2)), t2, vec4<f32>(-0.5)), t2, vec4<f32>(1.0));
    let q = bitcast<vec4<u32>>(vec4<i32>(k)) & vec4<u32>(3u);
    let swap = (q & vec4<u32>(1u)) == vec4<u32>(1u);
    let s0 = select(sp, cp, swap);
    let c0 = select(cp, sp, swap);
    var r: SinCos;
    r.s = select(s0, -s0, (q & vec4<u32>(2u)) == vec4<u32>(2u));
    r.c = select(c0, -c0, ((q + vec4<u32>(1u)) & vec4<u32>(2u)) == vec4<u32>(2u));
    return r;
}

fn th_g(g: u32) {
    let j = vec4<f32>(f32(4u * g), f32(4u * g + 1u), f32(4u * g + 2u), f32(4u * g + 3u));
    th4[g] = exp2(-j / f32(NQ) * p.log2_base);
}

fn theta(j: u32) -> f32 {
    return th4[j / 4u][j % 4u];
}

fn ld4(e: u32) -> vec4<f32> {
    return vec4<f32>(qs[e], qs[e + 1u], qs[e + 2u], qs[e + 3u]);
}

// Query loads: query i at head-row element `base`, position (py, px).
fn q_u(i: u32, u: u32, base: u32) {
    if (u < NQ) {
        qv[i * 16u + u] = ld4(base + 4u * u) * p.scale;
    }
}

fn q_g(i: u32, g: u32, base: u32, py: f32, px: f32) {
    if (g >= G) {
        return;
    }
    let y0 = ld4(base + 4u * g);
    let y1 = ld4(base + 4u * (G + g));
    let x0 = ld4(base + 4u * (2u * G + g));
    let x1 = ld4(base + 4u * (3u * G + g));
    let cy = sincos4(py * th4[g]);
    let cx = sincos4(px * th4[g]);
    qv[i * 16u + g] = (y0 * cy.c - y1 * cy.s) * p.scale;
    qv[i * 16u + G + g] = (y1 * cy.c + y0 * cy.s) * p.scale;
    qv[i * 16u + 2u * G + g] = (x0 * cx.c - x1 * cx.s) * p.scale;
    qv[i * 16u + 3u * G + g] = (x1 * cx.c + x0 * cx.s) * p.scale;
}

fn q_j(i: u32, j: u32, base: u32, py: f32, px: f32) {
    if (j >= NQ) {
        return;
    }
    let a = theta(j);
    let cs = sincos4(vec4<f32>(py * a, px * a, 0.0, 0.0));
    let t = load4(0u, base, j);
    qv[i * 16u + j] = rotate4(t, vec2<f32>(cs.c.x, cs.s.x), vec2<f32>(cs.c.y, cs.s.y)) * p.scale;
}

fn zero_u(i: u32, u: u32) {
    if (u < NQ) {
        av[i * 16u + u] = vec4<f32>(0.0);
    }
}

fn load_query(i: u32, n: u32) {
    let nc = min(n, p.nq - 1u);
    let base = p.q_base + nc * p.q_stride + hoff;
    var py = 0.0;
    var px = 0.0;
    if (ROPE) {
        py = qpos[p.qpos_base + 2u * nc];
        px = qpos[p.qpos_base + 2u * nc + 1u];
    }
    if (!ROPE) {
        q_u(i, 0u, base);
        q_u(i, 1u, base);
        q_u(i, 2u, base);
        q_u(i, 3u, base);
        q_u(i, 4u, base);
        q_u(i, 5u, base);
        q_u(i, 6u, base);
        q_u(i, 7u, base);
        q_u(i, 8u, base);
        q_u(i, 9u, base);
        q_u(i, 10u, base);
        q_u(i, 11u, base);
        q_u(i, 12u, base);
        q_u(i, 13u, base);
        q_u(i, 14u, base);
        q_u(i, 15u, base);
    } else if (!QUARTER) {
        q_g(i, 0u, base, py, px);
        q_g(i, 1u, base, py, px);
        q_g(i, 2u, base, py, px);
        q_g(i, 3u, base, py, px);
    } else {
        q_j(i, 0u, base, py, px);
        q_j(i, 1u, base, py, px);
        q_j(i, 2u, base, py, px);
        q_j(i, 3u, base, py, px);
        q_j(i, 4u, base, py, px);
        q_j(i, 5u, base, py, px);
        q_j(i, 6u, base, py, px);
        q_j(i, 7u, base, py, px);
        q_j(i, 8u, base, py, px);
        q_j(i, 9u, base, py, px);
        q_j(i, 10u, base, py, px);
        q_j(i, 11u, base, py, px);
        q_j(i, 12u, base, py, px);
        q_j(i, 13u, base, py, px);
        q_j(i, 14u, base, py, px);
        q_j(i, 15u, base, py, px);
    }
    zero_u(i, 0u);
    zero_u(i, 1u);
    zero_u(i, 2u);
    zero_u(i, 3u);
    zero_u(i, 4u);
    zero_u(i, 5u);
    zero_u(i, 6u);
    zero_u(i, 7u);
    zero_u(i, 8u);
    zero_u(i, 9u);
    zero_u(i, 10u);
    zero_u(i, 11u);
    zero_u(i, 12u);
    zero_u(i, 13u);
    zero_u(i, 14u);
    zero_u(i, 15u);
}

// Key side: one vec4 (or the four vec4 of a RoPE group) of the key, into the 12 dot products.
fn qk_i(i: u32, u: u32, t: vec4<f32>) {
    dp[i] = fma(qv[i * 16u + u], t, dp[i]);
}

fn qk_u(u: u32, b4: u32) {
    if (u >= NQ) {
        return;
    }
    let t = ks4[b4 + u];
    qk_i(0u, u, t);
    qk_i(1u, u, t);
    qk_i(2u, u, t);
    qk_i(3u, u, t);
    qk_i(4u, u, t);
    qk_i(5u, u, t);
    qk_i(6u, u, t);
    qk_i(7u, u, t);
    qk_i(8u, u, t);
    qk_i(9u, u, t);
    qk_i(10u, u, t);
    qk_i(11u, u, t);
}

fn qk_gi(i: u32, g: u32, y0: vec4<f32>, y1: vec4<f32>, x0: vec4<f32>, x1: vec4<f32>) {
    var d = fma(qv[i * 16u + g], y0, dp[i]);
    d = fma(qv[i * 16u + G + g], y1, d);
    d = fma(qv[i * 16u + 2u * G + g], x0, d);
    dp[i] = fma(qv[i * 16u + 3u * G + g], x1, d);
}

fn qk_g(g: u32, b4: u32, ky: f32, kx: f32) {
    if (g >= G) {
        return;
    }
    let y0 = ks4[b4 + g];
    let y1 = ks4[b4 + G + g];
    let x0 = ks4[b4 + 2u * G + g];
    let x1 = ks4[b4 + 3u * G + g];
    let cy = sincos4(ky * th4[g]);
    let cx = sincos4(kx * th4[g]);
    let ry0 = y0 * cy.c - y1 * cy.s;
    let ry1 = y1 * cy.c + y0 * cy.s;
    let rx0 = x0 * cx.c - x1 * cx.s;
    let rx1 = x1 * cx.c + x0 * cx.s;
    qk_gi(0u, g, ry0, ry1, rx0, rx1);
    qk_gi(1u, g, ry0, ry1, rx0, rx1);
    qk_gi(2u, g, ry0, ry1, rx0, rx1);
    qk_gi(3u, g, ry0, ry1, rx0, rx1);
    qk_gi(4u, g, ry0, ry1, rx0, rx1);
    qk_gi(5u, g, ry0, ry1, rx0, rx1);
    qk_gi(6u, g, ry0, ry1, rx0, rx1);
    qk_gi(7u, g, ry0, ry1, rx0, rx1);
    qk_gi(8u, g, ry0, ry1, rx0, rx1);
    qk_gi(9u, g, ry0, ry1, rx0, rx1);
    qk_gi(10u, g, ry0, ry1, rx0, rx1);
    qk_gi(11u, g, ry0, ry1, rx0, rx1);
}

fn qk_j(j: u32, base: u32, ky: f32, kx: f32) {
    if (j >= NQ) {
        return;
    }
    let a = theta(j);
    let cs = sincos4(vec4<f32>(ky * a, kx * a, 0.0, 0.0));
    let t = rotate4(load4(1u, base, j), vec2<f32>(cs.c.x, cs.s.x), vec2<f32>(cs.c.y, cs.s.y));
    qk_i(0u, j, t);
    qk_i(1u, j, t);
    qk_i(2u, j, t);
    qk_i(3u, j, t);
    qk_i(4u, j, t);
    qk_i(5u, j, t);
    qk_i(6u, j, t);
    qk_i(7u, j, t);
    qk_i(8u, j, t);
    qk_i(9u, j, t);
    qk_i(10u, j, t);
    qk_i(11u, j, t);
}

fn hsum(v: vec4<f32>) -> f32 {
    return (v.x + v.y) + (v.z + v.w);
}

// Scores of key kb + b against the 12 queries into sc[..][b] (NEG_BIG past the last key).
fn score(b: u32, kb: u32) {
    let key = min(kb + b, p.nk - 1u);
    let base = p.k_base + key * p.k_stride + hoff;
    let b4 = base / 4u;
    var ky = 0.0;
    var kx = 0.0;
    if (ROPE) {
        ky = kpos[p.kpos_base + 2u * key];
        kx = kpos[p.kpos_base + 2u * key + 1u];
    }
    dp[0] = vec4<f32>(0.0);
    dp[1] = vec4<f32>(0.0);
    dp[2] = vec4<f32>(0.0);
    dp[3] = vec4<f32>(0.0);
    dp[4] = vec4<f32>(0.0);
    dp[5] = vec4<f32>(0.0);
    dp[6] = vec4<f32>(0.0);
    dp[7] = vec4<f32>(0.0);
    dp[8] = vec4<f32>(0.0);
    dp[9] = vec4<f32>(0.0);
    dp[10] = vec4<f32>(0.0);
    dp[11] = vec4<f32>(0.0);
    if (!ROPE) {
        qk_u(0u, b4);
        qk_u(1u, b4);
        qk_u(2u, b4);
        qk_u(3u, b4);
        qk_u(4u, b4);
        qk_u(5u, b4);
        qk_u(6u, b4);
        qk_u(7u, b4);
        qk_u(8u, b4);
        qk_u(9u, b4);
        qk_u(10u, b4);
        qk_u(11u, b4);
        qk_u(12u, b4);
        qk_u(13u, b4);
        qk_u(14u, b4);
        qk_u(15u, b4);
    } else if (!QUARTER) {
        qk_g(0u, b4, ky, kx);
        qk_g(1u, b4, ky, kx);
        qk_g(2u, b4, ky, kx);
        qk_g(3u, b4, ky, kx);
    } else {
        qk_j(0u, base, ky, kx);
        qk_j(1u, base, ky, kx);
        qk_j(2u, base, ky, kx);
        qk_j(3u, base, ky, kx);
        qk_j(4u, base, ky, kx);
        qk_j(5u, base, ky, kx);
        qk_j(6u, base, ky, kx);
        qk_j(7u, base, ky, kx);
        qk_j(8u, base, ky, kx);
        qk_j(9u, base, ky, kx);
        qk_j(10u, base, ky, kx);
        qk_j(11u, base, ky, kx);
        qk_j(12u, base, ky, kx);
        qk_j(13u, base, ky, kx);
        qk_j(14u, base, ky, kx);
        qk_j(15u, base, ky, kx);
    }
    let valid = kb + b < p.nk;
    sc[0][b] = select(vec4<f32>(NEG_BIG), vec4<f32>(hsum(dp[0]), hsum(dp[1]), hsum(dp[2]),
                                                  hsum(dp[3])), valid);
    sc[1][b] = select(vec4<f32>(NEG_BIG), vec4<f32>(hsum(dp[4]), hsum(dp[5]), hsum(dp[6]),
                                                  hsum(dp[7])), valid);
    sc[2][b] = select(vec4<f32>(NEG_BIG), vec4<f32>(hsum(dp[8]), hsum(dp[9]), hsum(dp[10]),
                                                  hsum(dp[11])), valid);
}

fn rescale_u(u: u32, c: array<vec4<f32>, 3>) {
    if (u >= NQ) {
        return;
    }
    av[0u + u] = av[0u + u] * c[0].x;
    av[16u + u] = av[16u + u] * c[0].y;
    av[32u + u] = av[32u + u] * c[0].z;
    av[48u + u] = av[48u + u] * c[0].w;
    av[64u + u] = av[64u + u] * c[1].x;
    av[80u + u] = av[80u + u] * c[1].y;
    av[96u + u] = av[96u + u] * c[1].z;
    av[112u + u] = av[112u + u] * c[1].w;
    av[128u + u] = av[128u + u] * c[2].x;
    av[144u + u] = av[144u + u] * c[2].y;
    av[160u + u] = av[160u + u] * c[2].z;
    av[176u + u] = av[176u + u] * c[2].w;
}

fn pv_u(u: u32, b4: u32, e: array<vec4<f32>, 3>) {
    if (u >= NQ) {
        return;
    }
    let t = vs4[b4 + u];
    av[0u + u] = fma(vec4<f32>(e[0].x), t, av[0u + u]);
    av[16u + u] = fma(vec4<f32>(e[0].y), t, av[16u + u]);
    av[32u + u] = fma(vec4<f32>(e[0].z), t, av[32u + u]);
    av[48u + u] = fma(vec4<f32>(e[0].w), t, av[48u + u]);
    av[64u + u] = fma(vec4<f32>(e[1].x), t, av[64u + u]);
    av[80u + u] = fma(vec4<f32>(e[1].y), t, av[80u + u]);
    av[96u + u] = fma(vec4<f32>(e[1].z), t, av[96u + u]);
    av[112u + u] = fma(vec4<f32>(e[1].w), t, av[112u + u]);
    av[128u + u] = fma(vec4<f32>(e[2].x), t, av[128u + u]);
    av[144u + u] = fma(vec4<f32>(e[2].y), t, av[144u + u]);
    av[160u + u] = fma(vec4<f32>(e[2].z), t, av[160u + u]);
    av[176u + u] = fma(vec4<f32>(e[2].w), t, av[176u + u]);
}

// Accumulates value row kb + b with weights e (one per query).
fn accum(b: u32, kb: u32, e: array<vec4<f32>, 3>) {
    let key = min(kb + b, p.nk - 1u);
    let b4 = (p.v_base + key * p.v_stride + hoff) / 4u;
    pv_u(0u, b4, e);
    pv_u(1u, b4, e);
    pv_u(2u, b4, e);
    pv_u(3u, b4, e);
    pv_u(4u, b4, e);
    pv_u(5u, b4, e);
    pv_u(6u, b4, e);
    pv_u(7u, b4, e);
    pv_u(8u, b4, e);
    pv_u(9u, b4, e);
    pv_u(10u, b4, e);
    pv_u(11u, b4, e);
    pv_u(12u, b4, e);
    pv_u(13u, b4, e);
    pv_u(14u, b4, e);
    pv_u(15u, b4, e);
}

fn out_u(u: u32, i: u32, base: u32, inv: f32) {
    if (u < NQ) {
        let t = av[i * 16u + u] * inv;
        let e = base + 4u * u;
        out[e] = t.x;
        out[e + 1u] = t.y;
        out[e + 2u] = t.z;
        out[e + 3u] = t.w;
    }
}

fn store_query(i: u32, n: u32, inv: f32) {
    if (n >= p.nq) {
        return;
    }
    let base = p.o_base + n * p.o_stride + hoff;
    out_u(0u, i, base, inv);
    out_u(1u, i, base, inv);
    out_u(2u, i, base, inv);
    out_u(3u, i, base, inv);
    out_u(4u, i, base, inv);
    out_u(5u, i, base, inv);
    out_u(6u, i, base, inv);
    out_u(7u, i, base, inv);
    out_u(8u, i, base, inv);
    out_u(9u, i, base, inv);
    out_u(10u, i, base, inv);
    out_u(11u, i, base, inv);
    out_u(12u, i, base, inv);
    out_u(13u, i, base, inv);
    out_u(14u, i, base, inv);
    out_u(15u, i, base, inv);
}

@compute @workgroup_size(8)
fn attention_cpu(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                 @builtin(local_invocation_index) lane: u32) {
    let qblocks = (p.nq + CQ - 1u) / CQ;
    let flat = flat_workgroup(wid, nwg);
    if (flat >= qblocks * p.heads) {
        return;
    }
    let h = flat / qblocks;
    let q0 = (flat % qblocks) * CQ + lane;
    hoff = h * 4u * NQ;
    if (ROPE) {
        th_g(0u);
        th_g(1u);
        th_g(2u);
        th_g(3u);
    }
    load_query(0u, q0);
    load_query(1u, q0 + 8u);
    load_query(2u, q0 + 16u);
    load_query(3u, q0 + 24u);
    load_query(4u, q0 + 32u);
    load_query(5u, q0 + 40u);
    load_query(6u, q0 + 48u);
    load_query(7u, q0 + 56u);
    load_query(8u, q0 + 64u);
    load_query(9u, q0 + 72u);
    load_query(10u, q0 + 80u);
    load_query(11u, q0 + 88u);
    var m: array<vec4<f32>, 3>;
    var l: array<vec4<f32>, 3>;
    m[0] = vec4<f32>(NEG_BIG);
    l[0] = vec4<f32>(0.0);
    m[1] = vec4<f32>(NEG_BIG);
    l[1] = vec4<f32>(0.0);
    m[2] = vec4<f32>(NEG_BIG);
    l[2] = vec4<f32>(0.0);
    for (var kb = 0u; kb < p.nk; kb += 8u) {
        score(0u, kb);
        score(1u, kb);
        score(2u, kb);
        score(3u, kb);
        score(4u, kb);
        score(5u, kb);
        score(6u, kb);
        score(7u, kb);
        var c: array<vec4<f32>, 3>;
        var e0: array<vec4<f32>, 3>;
        var e1: array<vec4<f32>, 3>;
        var e2: array<vec4<f32>, 3>;
        var e3: array<vec4<f32>, 3>;
        var e4: array<vec4<f32>, 3>;
        var e5: array<vec4<f32>, 3>;
        var e6: array<vec4<f32>, 3>;
        var e7: array<vec4<f32>, 3>;
        let n0 = max(m[0], max(max(max(sc[0][0], sc[0][1]), max(sc[0][2], sc[0][3])),
                                max(max(sc[0][4], sc[0][5]), max(sc[0][6], sc[0][7]))));
        c[0] = exp2(m[0] - n0);
        m[0] = n0;
        e0[0] = exp2(sc[0][0] - n0);
        e1[0] = exp2(sc[0][1] - n0);
        e2[0] = exp2(sc[0][2] - n0);
        e3[0] = exp2(sc[0][3] - n0);
        e4[0] = exp2(sc[0][4] - n0);
        e5[0] = exp2(sc[0][5] - n0);
        e6[0] = exp2(sc[0][6] - n0);
        e7[0] = exp2(sc[0][7] - n0);
        l[0] = l[0] * c[0] + (((e0[0] + e1[0]) + (e2[0] + e3[0])) + ((e4[0] + e5[0]) + (e6[0] + e7[0])));
        let n1 = max(m[1], max(max(max(sc[1][0], sc[1][1]), max(sc[1][2], sc[1][3])),
                                max(max(sc[1][4], sc[1][5]), max(sc[1][6], sc[1][7]))));
        c[1] = exp2(m[1] - n1);
        m[1] = n1;
        e0[1] = exp2(sc[1][0] - n1);
        e1[1] = exp2(sc[1][1] - n1);
        e2[1] = exp2(sc[1][2] - n1);
        e3[1] = exp2(sc[1][3] - n1);
        e4[1] = exp2(sc[1][4] - n1);
        e5[1] = exp2(sc[1][5] - n1);
        e6[1] = exp2(sc[1][6] - n1);
        e7[1] = exp2(sc[1][7] - n1);
        l[1] = l[1] * c[1] + (((e0[1] + e1[1]) + (e2[1] + e3[1])) + ((e4[1] + e5[1]) + (e6[1] + e7[1])));
        let n2 = max(m[2], max(max(max(sc[2][0], sc[2][1]), max(sc[2][2], sc[2][3])),
                                max(max(sc[2][4], sc[2][5]), max(sc[2][6], sc[2][7]))));
        c[2] = exp2(m[2] - n2);
        m[2] = n2;
        e0[2] = exp2(sc[2][0] - n2);
        e1[2] = exp2(sc[2][1] - n2);
        e2[2] = exp2(sc[2][2] - n2);
        e3[2] = exp2(sc[2][3] - n2);
        e4[2] = exp2(sc[2][4] - n2);
        e5[2] = exp2(sc[2][5] - n2);
        e6[2] = exp2(sc[2][6] - n2);
        e7[2] = exp2(sc[2][7] - n2);
        l[2] = l[2] * c[2] + (((e0[2] + e1[2]) + (e2[2] + e3[2])) + ((e4[2] + e5[2]) + (e6[2] + e7[2])));
        rescale_u(0u, c);
        rescale_u(1u, c);
        rescale_u(2u, c);
        rescale_u(3u, c);
        rescale_u(4u, c);
        rescale_u(5u, c);
        rescale_u(6u, c);
        rescale_u(7u, c);
        rescale_u(8u, c);
        rescale_u(9u, c);
        rescale_u(10u, c);
        rescale_u(11u, c);
        rescale_u(12u, c);
        rescale_u(13u, c);
        rescale_u(14u, c);
        rescale_u(15u, c);
        accum(0u, kb, e0);
        accum(1u, kb, e1);
        accum(2u, kb, e2);
        accum(3u, kb, e3);
        accum(4u, kb, e4);
        accum(5u, kb, e5);
        accum(6u, kb, e6);
        accum(7u, kb, e7);
    }
    let inv0 = 1.0 / l[0];
    let inv1 = 1.0 / l[1];
    let inv2 = 1.0 / l[2];
    store_query(0u, q0, inv0.x);
    store_query(1u, q0 + 8u, inv0.y);
    store_query(2u, q0 + 16u, inv0.z);
    store_query(3u, q0 + 24u, inv0.w);
    store_query(4u, q0 + 32u, inv1.x);
    store_query(5u, q0 + 40u, inv1.y);
    store_query(6u, q0 + 48u, inv1.z);
    store_query(7u, q0 + 56u, inv1.w);
    store_query(8u, q0 + 64u, inv2.x);
    store_query(9u, q0 + 72u, inv2.y);
    store_query(10u, q0 + 80u, inv2.z);
    store_query(11u, q0 + 88u, inv2.w);
}

// ---- CPU-device tuning, dh > 64: attention_cpu_loop ------------------------------------------------
// The same scheme with loops (2 queries per lane, 16 per workgroup): correct for every head dim,
// fast only where the driver unrolls the head-dim loops.
const QL: u32 = 2u;
const KB: u32 = 8u;

@compute @workgroup_size(8)
fn attention_cpu_loop(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                      @builtin(local_invocation_index) lane: u32) {

    let qblocks = (p.nq + 8u * QL - 1u) / (8u * QL);
    let flat = flat_workgroup(wid, nwg);
    if (flat >= qblocks * p.heads) {
        return;
    }
    let h = flat / qblocks;
    let q0 = (flat % qblocks) * 8u * QL;
    let hoff = h * 4u * NQ;
    let rope = ROPE;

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
    let rope = ROPE;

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
                let tj = rope_theta(j);
                t = rotate4(t, cos_sin(py * tj), cos_sin(px * tj));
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
                let tj = rope_theta(j);
                t = rotate4(t, cos_sin(kpos[p.kpos_base + 2u * key] * tj),
                            cos_sin(kpos[p.kpos_base + 2u * key + 1u] * tj));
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
