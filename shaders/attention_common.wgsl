// attention_common.wgsl — multi-head attention with in-kernel RoPE2D and online softmax (docs/model.md §4–§6):
//   out[n, h·dh + d] = Σ_m softmax_m(scale · RoPE(q_h[n]) · RoPE(k_h[m])) · v_h[m, d]
// for every head h; no [Nq, Nk] logits are materialised. The same kernels serve separate q/k/v
// tensors and the fused qkv tensor of the self-attention, through base offsets and row strides.
// This part is shared by two modules that differ only in how q, k and v (bindings 1–3) are read:
// attention.wgsl (storage buffers; every entry point) and attention_texture.wgsl (textures of
// vec4 texels, the lavapipe kernel only: a texel fetch costs lavapipe about a tenth of a storage
// load, docs/engine.md §10). Each defines q_at/k_at/v_at(row, texel column) and elem_rc(sel, row,
// element column); the kernels here address q, k, v only through them.
//
// Bindings (group 0). Offsets and strides are in f32 elements; q/k/v/out are read as vec4s and
// positions as vec2s, which is exact because every base, stride and head offset is a multiple of 4
// (dh % 4 == 0, and window offsets are multiples of 16 bytes) and position offsets are even:
//   0 params   uniform Params
//   1 q        query rows: element (n, h·dh + d) at q_base + n*q_stride + h*dh + d
//   2 k        key rows:   element (m, h·dh + d) at k_base + m*k_stride + h*dh + d
//   3 v        value rows: element (m, h·dh + d) at v_base + m*v_stride + h*dh + d
//                                (separate tensors: q/k/v [N, C], strides C, q_base the chunk's
//                                offset; fused qkv [N, 3C] = [q | k | v] bound three times: strides
//                                3C, k_base C, v_base 2C; the texture module's textures are one
//                                row per token, so there q_base is the column part alone)
//   4 qpos     array<vec2<f32>>  [Nq, 2] (y, x) of query n at element qpos_base + 2n (with ROPE)
//   5 kpos     array<vec2<f32>>  [Nk, 2] (y, x) of key m at element kpos_base + 2m (with ROPE)
//   6 out      array<vec4<f32>>  [Nq, C]: element (n, h·dh + d) at o_base + n*o_stride + h*dh + d
// `nq` is the chunk's query count (queries are row-split by the planner; keys never are).
// `scale` arrives premultiplied by log2(e): scores are kept in base 2 and exponentiated with exp2.
// RoPE2D (docs/model.md §4): D = dh/2 dims per axis, [0, D) rotated by y and [D, 2D) by x, element j of a half
// pairs with j + D/2, θ_j = base^(−2j/D) (f32). With NQ = dh/4 = D/2 a head's dims fall in four
// quarters [0,NQ) [NQ,2NQ) [2NQ,3NQ) [3NQ,4NQ), pairs (j, NQ + j) and (2NQ + j, 3NQ + j). The
// "quarter layout" holds a head as NQ vec4s (e_j, e_{NQ+j}, e_{2NQ+j}, e_{3NQ+j}), each the two
// rotated pairs of index j (attention_lavapipe_loop, attention_gpu, and the lavapipe kernel when NQ % 4 != 0);
// the lavapipe kernel otherwise uses the contiguous layout described at its section.
// Overrides: NQ = dh/4 (1…64), so every head-dim loop has a constant trip count; ROPE.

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
    _pad: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(4) var<storage, read> qpos: array<vec2<f32>>;
@group(0) @binding(5) var<storage, read> kpos: array<vec2<f32>>;
@group(0) @binding(6) var<storage, read_write> out: array<vec4<f32>>;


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

// Rotates one quarter-vec4 (a_y, b_y, a_x, b_x) by the y angle and the x angle, given as
// c = (cos y, cos x) and s = (sin y, sin x).
fn rotate4(t: vec4<f32>, c: vec2<f32>, s: vec2<f32>) -> vec4<f32> {
    return vec4<f32>(t.x * c.x - t.y * s.x, t.y * c.x + t.x * s.x,
                     t.z * c.y - t.w * s.y, t.w * c.y + t.z * s.y);
}


// Stores quarter-layout vec4 j of the output head row starting at element `base`. Each vec4 of
// `out` lies inside one row, which one invocation owns, so component writes do not race.
fn store4(base: u32, j: u32, t: vec4<f32>) {
    let e0 = base + j;
    let e1 = base + NQ + j;
    let e2 = base + 2u * NQ + j;
    let e3 = base + 3u * NQ + j;
    out[e0 / 4u][e0 % 4u] = t.x;
    out[e1 / 4u][e1 % 4u] = t.y;
    out[e2 / 4u][e2 % 4u] = t.z;
    out[e3 / 4u][e3 % 4u] = t.w;
}

// Quarter-layout vec4 j of the head row `row` whose dim 0 is element column `ecol`.
fn load4_rc(sel: u32, row: u32, ecol: u32, j: u32) -> vec4<f32> {
    return vec4<f32>(elem_rc(sel, row, ecol + j), elem_rc(sel, row, ecol + NQ + j),
                     elem_rc(sel, row, ecol + 2u * NQ + j), elem_rc(sel, row, ecol + 3u * NQ + j));
}

// ---- CPU-device (lavapipe) tuning, dh ≤ 96 (NQ ≤ 24): attention_lavapipe_body -------------------------------
// A workgroup is 8 lanes = 96 queries of one head; lane l owns queries q0 + l + 8i (i < 12), holding
// their rotated, pre-scaled q (qv) and output accumulators (av) in registers. Every lane reads the
// same key and value, so each loaded element feeds 12 queries per lane. Keys go in blocks of 8: the
// block's scores, one running-max rescale, then the P·V accumulation.
// llvmpipe (Mesa 22.3) facts that shape this kernel:
// (1) a private array stays in registers only when every index is a constant, and naga's loop
//     bounding keeps the driver from unrolling loops: the head-dim and query loops are spelled out
//     as calls with literal arguments (constant after inlining; the NQ guards fold away), and
//     the rolled loops over queries and keys place their values with literal-index `switch`es;
// (2) a storage load or store runs a per-lane loop unless its address is a compile-time constant,
//     so loads, not FMAs, set the speed (each loaded key element feeds 12 queries; a texel fetch is
//     ~10× cheaper, hence attention_texture.wgsl), and each load
//     or store *in the code* costs compile time (LLVM's coroutine pass grows with the blocks), so
//     the code holds one copy of the query load, key block, value block and output store;
// (3) its sin/cos cost ~40 instructions each: RoPE angles use sincos4 below.
// Register layout: "contiguous", vec4 u holds dims 4u..4u+3. With RoPE and NQ % 4 == 0 the pairs
// (j, j + NQ) are vec4 u and u + G (G = NQ/4), so rotation stays vec4-wide. With RoPE and
// NQ % 4 != 0, q and k use the quarter layout of the header (vec4 j = dims j, NQ+j, 2NQ+j, 3NQ+j)
// and element loads; values and accumulators are always contiguous.
const CQ: u32 = 96u;                       // queries per workgroup (8 lanes × 12)
override G: u32 = NQ / 4u;
override QUARTER: bool = ROPE && (NQ % 4u != 0u);
const QS: u32 = 24u;                       // vec4 slots per query: NQ ≤ 24 (dh ≤ 96, the FFM's heads)
var<private> qv: array<vec4<f32>, 288>;    // [i*QS + u]: query i, vec4 u (rotated, scaled)
var<private> av: array<vec4<f32>, 288>;    // [i*QS + u]: accumulators, contiguous layout
var<private> tq: array<vec4<f32>, 24>;     // one query row on its way in or out
var<private> th4: array<vec4<f32>, 6>;     // θ_{4g+e}
var<private> dp: array<vec4<f32>, 12>;     // partial dot products of the 12 queries
var<private> sk: array<vec4<f32>, 3>;      // one key's scores, a vec4 = 4 queries
var<private> sc: array<array<vec4<f32>, 8>, 3>;  // block scores [query group][key]
var<private> ew: array<array<vec4<f32>, 3>, 8>;  // block softmax weights [key][query group]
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

// RoPE pair rotation of (a, b) by the angles p·θ (four pairs at once).
fn rot_a(a: vec4<f32>, b: vec4<f32>, cs: SinCos) -> vec4<f32> {
    return a * cs.c - b * cs.s;
}

fn rot_b(a: vec4<f32>, b: vec4<f32>, cs: SinCos) -> vec4<f32> {
    return b * cs.c + a * cs.s;
}

// -- query staging: tq = one query's head row (rotated, scaled); b4 = vec4 index of dim 0 --------
fn tq_u(u: u32, row: u32, c4: u32) {
    if (u < NQ) {
        tq[u] = q_at(row, c4 + u) * p.scale;
    }
}

fn tq_g(g: u32, row: u32, c4: u32, pq: vec2<f32>) {
    if (g >= G) {
        return;
    }
    let y0 = q_at(row, c4 + g);
    let y1 = q_at(row, c4 + G + g);
    let x0 = q_at(row, c4 + 2u * G + g);
    let x1 = q_at(row, c4 + 3u * G + g);
    let cy = sincos4(pq.x * th4[g]);
    let cx = sincos4(pq.y * th4[g]);
    tq[g] = rot_a(y0, y1, cy) * p.scale;
    tq[G + g] = rot_b(y0, y1, cy) * p.scale;
    tq[2u * G + g] = rot_a(x0, x1, cx) * p.scale;
    tq[3u * G + g] = rot_b(x0, x1, cx) * p.scale;
}

fn tq_j(j: u32, row: u32, ecol: u32, pq: vec2<f32>) {
    if (j >= NQ) {
        return;
    }
    let a = th4[j / 4u][j % 4u];
    let cs = sincos4(vec4<f32>(pq.x * a, pq.y * a, 0.0, 0.0));
    tq[j] = rotate4(load4_rc(0u, row, ecol, j), cs.c.xy, cs.s.xy) * p.scale;
}

fn stage_query(n: u32) {
    let nc = min(n, p.nq - 1u);
    let ecol = p.q_base + hoff;
    var pq = vec2<f32>(0.0);
    if (ROPE) {
        pq = qpos[p.qpos_base / 2u + nc];
    }
    if (!ROPE) {
        tq_u(0u, nc, ecol / 4u);
        tq_u(1u, nc, ecol / 4u);
        tq_u(2u, nc, ecol / 4u);
        tq_u(3u, nc, ecol / 4u);
        tq_u(4u, nc, ecol / 4u);
        tq_u(5u, nc, ecol / 4u);
        tq_u(6u, nc, ecol / 4u);
        tq_u(7u, nc, ecol / 4u);
        tq_u(8u, nc, ecol / 4u);
        tq_u(9u, nc, ecol / 4u);
        tq_u(10u, nc, ecol / 4u);
        tq_u(11u, nc, ecol / 4u);
        tq_u(12u, nc, ecol / 4u);
        tq_u(13u, nc, ecol / 4u);
        tq_u(14u, nc, ecol / 4u);
        tq_u(15u, nc, ecol / 4u);
        tq_u(16u, nc, ecol / 4u);
        tq_u(17u, nc, ecol / 4u);
        tq_u(18u, nc, ecol / 4u);
        tq_u(19u, nc, ecol / 4u);
        tq_u(20u, nc, ecol / 4u);
        tq_u(21u, nc, ecol / 4u);
        tq_u(22u, nc, ecol / 4u);
        tq_u(23u, nc, ecol / 4u);
    } else if (!QUARTER) {
        tq_g(0u, nc, ecol / 4u, pq);
        tq_g(1u, nc, ecol / 4u, pq);
        tq_g(2u, nc, ecol / 4u, pq);
        tq_g(3u, nc, ecol / 4u, pq);
        tq_g(4u, nc, ecol / 4u, pq);
        tq_g(5u, nc, ecol / 4u, pq);
    } else {
        tq_j(0u, nc, ecol, pq);
        tq_j(1u, nc, ecol, pq);
        tq_j(2u, nc, ecol, pq);
        tq_j(3u, nc, ecol, pq);
        tq_j(4u, nc, ecol, pq);
        tq_j(5u, nc, ecol, pq);
        tq_j(6u, nc, ecol, pq);
        tq_j(7u, nc, ecol, pq);
        tq_j(8u, nc, ecol, pq);
        tq_j(9u, nc, ecol, pq);
        tq_j(10u, nc, ecol, pq);
        tq_j(11u, nc, ecol, pq);
        tq_j(12u, nc, ecol, pq);
        tq_j(13u, nc, ecol, pq);
        tq_j(14u, nc, ecol, pq);
        tq_j(15u, nc, ecol, pq);
        tq_j(16u, nc, ecol, pq);
        tq_j(17u, nc, ecol, pq);
        tq_j(18u, nc, ecol, pq);
        tq_j(19u, nc, ecol, pq);
        tq_j(20u, nc, ecol, pq);
        tq_j(21u, nc, ecol, pq);
        tq_j(22u, nc, ecol, pq);
        tq_j(23u, nc, ecol, pq);
    }
}

fn put_q(i: u32) {
    if (0u < NQ) { qv[i * QS + 0u] = tq[0u]; av[i * QS + 0u] = vec4<f32>(0.0); }
    if (1u < NQ) { qv[i * QS + 1u] = tq[1u]; av[i * QS + 1u] = vec4<f32>(0.0); }
    if (2u < NQ) { qv[i * QS + 2u] = tq[2u]; av[i * QS + 2u] = vec4<f32>(0.0); }
    if (3u < NQ) { qv[i * QS + 3u] = tq[3u]; av[i * QS + 3u] = vec4<f32>(0.0); }
    if (4u < NQ) { qv[i * QS + 4u] = tq[4u]; av[i * QS + 4u] = vec4<f32>(0.0); }
    if (5u < NQ) { qv[i * QS + 5u] = tq[5u]; av[i * QS + 5u] = vec4<f32>(0.0); }
    if (6u < NQ) { qv[i * QS + 6u] = tq[6u]; av[i * QS + 6u] = vec4<f32>(0.0); }
    if (7u < NQ) { qv[i * QS + 7u] = tq[7u]; av[i * QS + 7u] = vec4<f32>(0.0); }
    if (8u < NQ) { qv[i * QS + 8u] = tq[8u]; av[i * QS + 8u] = vec4<f32>(0.0); }
    if (9u < NQ) { qv[i * QS + 9u] = tq[9u]; av[i * QS + 9u] = vec4<f32>(0.0); }
    if (10u < NQ) { qv[i * QS + 10u] = tq[10u]; av[i * QS + 10u] = vec4<f32>(0.0); }
    if (11u < NQ) { qv[i * QS + 11u] = tq[11u]; av[i * QS + 11u] = vec4<f32>(0.0); }
    if (12u < NQ) { qv[i * QS + 12u] = tq[12u]; av[i * QS + 12u] = vec4<f32>(0.0); }
    if (13u < NQ) { qv[i * QS + 13u] = tq[13u]; av[i * QS + 13u] = vec4<f32>(0.0); }
    if (14u < NQ) { qv[i * QS + 14u] = tq[14u]; av[i * QS + 14u] = vec4<f32>(0.0); }
    if (15u < NQ) { qv[i * QS + 15u] = tq[15u]; av[i * QS + 15u] = vec4<f32>(0.0); }
    if (16u < NQ) { qv[i * QS + 16u] = tq[16u]; av[i * QS + 16u] = vec4<f32>(0.0); }
    if (17u < NQ) { qv[i * QS + 17u] = tq[17u]; av[i * QS + 17u] = vec4<f32>(0.0); }
    if (18u < NQ) { qv[i * QS + 18u] = tq[18u]; av[i * QS + 18u] = vec4<f32>(0.0); }
    if (19u < NQ) { qv[i * QS + 19u] = tq[19u]; av[i * QS + 19u] = vec4<f32>(0.0); }
    if (20u < NQ) { qv[i * QS + 20u] = tq[20u]; av[i * QS + 20u] = vec4<f32>(0.0); }
    if (21u < NQ) { qv[i * QS + 21u] = tq[21u]; av[i * QS + 21u] = vec4<f32>(0.0); }
    if (22u < NQ) { qv[i * QS + 22u] = tq[22u]; av[i * QS + 22u] = vec4<f32>(0.0); }
    if (23u < NQ) { qv[i * QS + 23u] = tq[23u]; av[i * QS + 23u] = vec4<f32>(0.0); }
}

fn get_a(i: u32) {
    if (0u < NQ) { tq[0u] = av[i * QS + 0u]; }
    if (1u < NQ) { tq[1u] = av[i * QS + 1u]; }
    if (2u < NQ) { tq[2u] = av[i * QS + 2u]; }
    if (3u < NQ) { tq[3u] = av[i * QS + 3u]; }
    if (4u < NQ) { tq[4u] = av[i * QS + 4u]; }
    if (5u < NQ) { tq[5u] = av[i * QS + 5u]; }
    if (6u < NQ) { tq[6u] = av[i * QS + 6u]; }
    if (7u < NQ) { tq[7u] = av[i * QS + 7u]; }
    if (8u < NQ) { tq[8u] = av[i * QS + 8u]; }
    if (9u < NQ) { tq[9u] = av[i * QS + 9u]; }
    if (10u < NQ) { tq[10u] = av[i * QS + 10u]; }
    if (11u < NQ) { tq[11u] = av[i * QS + 11u]; }
    if (12u < NQ) { tq[12u] = av[i * QS + 12u]; }
    if (13u < NQ) { tq[13u] = av[i * QS + 13u]; }
    if (14u < NQ) { tq[14u] = av[i * QS + 14u]; }
    if (15u < NQ) { tq[15u] = av[i * QS + 15u]; }
    if (16u < NQ) { tq[16u] = av[i * QS + 16u]; }
    if (17u < NQ) { tq[17u] = av[i * QS + 17u]; }
    if (18u < NQ) { tq[18u] = av[i * QS + 18u]; }
    if (19u < NQ) { tq[19u] = av[i * QS + 19u]; }
    if (20u < NQ) { tq[20u] = av[i * QS + 20u]; }
    if (21u < NQ) { tq[21u] = av[i * QS + 21u]; }
    if (22u < NQ) { tq[22u] = av[i * QS + 22u]; }
    if (23u < NQ) { tq[23u] = av[i * QS + 23u]; }
}

// -- key side: one key's scores against the 12 queries, into sk --------------------------------
fn qk_i(i: u32, u: u32, t: vec4<f32>) {
    dp[i] = fma(qv[i * QS + u], t, dp[i]);
}

fn qk_u(u: u32, row: u32, c4: u32) {
    if (u >= NQ) {
        return;
    }
    let t = k_at(row, c4 + u);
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
    var d = fma(qv[i * QS + g], y0, dp[i]);
    d = fma(qv[i * QS + G + g], y1, d);
    d = fma(qv[i * QS + 2u * G + g], x0, d);
    dp[i] = fma(qv[i * QS + 3u * G + g], x1, d);
}

fn qk_g(g: u32, row: u32, c4: u32, pk: vec2<f32>) {
    if (g >= G) {
        return;
    }
    let y0 = k_at(row, c4 + g);
    let y1 = k_at(row, c4 + G + g);
    let x0 = k_at(row, c4 + 2u * G + g);
    let x1 = k_at(row, c4 + 3u * G + g);
    let cy = sincos4(pk.x * th4[g]);
    let cx = sincos4(pk.y * th4[g]);
    let ry0 = rot_a(y0, y1, cy);
    let ry1 = rot_b(y0, y1, cy);
    let rx0 = rot_a(x0, x1, cx);
    let rx1 = rot_b(x0, x1, cx);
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

fn qk_j(j: u32, row: u32, ecol: u32, pk: vec2<f32>) {
    if (j >= NQ) {
        return;
    }
    let a = th4[j / 4u][j % 4u];
    let cs = sincos4(vec4<f32>(pk.x * a, pk.y * a, 0.0, 0.0));
    let t = rotate4(load4_rc(1u, row, ecol, j), cs.c.xy, cs.s.xy);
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

fn score(key: u32) {
    let kc = min(key, p.nk - 1u);
    let ecol = p.k_base + hoff;
    var pk = vec2<f32>(0.0);
    if (ROPE) {
        pk = kpos[p.kpos_base / 2u + kc];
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
        qk_u(0u, kc, ecol / 4u);
        qk_u(1u, kc, ecol / 4u);
        qk_u(2u, kc, ecol / 4u);
        qk_u(3u, kc, ecol / 4u);
        qk_u(4u, kc, ecol / 4u);
        qk_u(5u, kc, ecol / 4u);
        qk_u(6u, kc, ecol / 4u);
        qk_u(7u, kc, ecol / 4u);
        qk_u(8u, kc, ecol / 4u);
        qk_u(9u, kc, ecol / 4u);
        qk_u(10u, kc, ecol / 4u);
        qk_u(11u, kc, ecol / 4u);
        qk_u(12u, kc, ecol / 4u);
        qk_u(13u, kc, ecol / 4u);
        qk_u(14u, kc, ecol / 4u);
        qk_u(15u, kc, ecol / 4u);
        qk_u(16u, kc, ecol / 4u);
        qk_u(17u, kc, ecol / 4u);
        qk_u(18u, kc, ecol / 4u);
        qk_u(19u, kc, ecol / 4u);
        qk_u(20u, kc, ecol / 4u);
        qk_u(21u, kc, ecol / 4u);
        qk_u(22u, kc, ecol / 4u);
        qk_u(23u, kc, ecol / 4u);
    } else if (!QUARTER) {
        qk_g(0u, kc, ecol / 4u, pk);
        qk_g(1u, kc, ecol / 4u, pk);
        qk_g(2u, kc, ecol / 4u, pk);
        qk_g(3u, kc, ecol / 4u, pk);
        qk_g(4u, kc, ecol / 4u, pk);
        qk_g(5u, kc, ecol / 4u, pk);
    } else {
        qk_j(0u, kc, ecol, pk);
        qk_j(1u, kc, ecol, pk);
        qk_j(2u, kc, ecol, pk);
        qk_j(3u, kc, ecol, pk);
        qk_j(4u, kc, ecol, pk);
        qk_j(5u, kc, ecol, pk);
        qk_j(6u, kc, ecol, pk);
        qk_j(7u, kc, ecol, pk);
        qk_j(8u, kc, ecol, pk);
        qk_j(9u, kc, ecol, pk);
        qk_j(10u, kc, ecol, pk);
        qk_j(11u, kc, ecol, pk);
        qk_j(12u, kc, ecol, pk);
        qk_j(13u, kc, ecol, pk);
        qk_j(14u, kc, ecol, pk);
        qk_j(15u, kc, ecol, pk);
        qk_j(16u, kc, ecol, pk);
        qk_j(17u, kc, ecol, pk);
        qk_j(18u, kc, ecol, pk);
        qk_j(19u, kc, ecol, pk);
        qk_j(20u, kc, ecol, pk);
        qk_j(21u, kc, ecol, pk);
        qk_j(22u, kc, ecol, pk);
        qk_j(23u, kc, ecol, pk);
    }
    let valid = key < p.nk;
    sk[0] = select(vec4<f32>(NEG_BIG), vec4<f32>(hsum(dp[4 * 0]), hsum(dp[4 * 0 + 1]), hsum(dp[4 * 0 + 2]), hsum(dp[4 * 0 + 3])), valid);
    sk[1] = select(vec4<f32>(NEG_BIG), vec4<f32>(hsum(dp[4 * 1]), hsum(dp[4 * 1 + 1]), hsum(dp[4 * 1 + 2]), hsum(dp[4 * 1 + 3])), valid);
    sk[2] = select(vec4<f32>(NEG_BIG), vec4<f32>(hsum(dp[4 * 2]), hsum(dp[4 * 2 + 1]), hsum(dp[4 * 2 + 2]), hsum(dp[4 * 2 + 3])), valid);
}

fn put_s(b: u32) {
    sc[0][b] = sk[0];
    sc[1][b] = sk[1];
    sc[2][b] = sk[2];
}

// -- softmax of a block: running max m, sum l (a vec4 per 4 queries), weights into ew ------------
fn softmax_g(g: u32, m: vec4<f32>) -> vec4<f32> {
    return max(m, max(max(max(sc[g][0], sc[g][1]), max(sc[g][2], sc[g][3])),
                      max(max(sc[g][4], sc[g][5]), max(sc[g][6], sc[g][7]))));
}

fn weights_g(g: u32, mn: vec4<f32>) -> vec4<f32> {
    ew[0][g] = exp2(sc[g][0] - mn);
    ew[1][g] = exp2(sc[g][1] - mn);
    ew[2][g] = exp2(sc[g][2] - mn);
    ew[3][g] = exp2(sc[g][3] - mn);
    ew[4][g] = exp2(sc[g][4] - mn);
    ew[5][g] = exp2(sc[g][5] - mn);
    ew[6][g] = exp2(sc[g][6] - mn);
    ew[7][g] = exp2(sc[g][7] - mn);
    return ((ew[0][g] + ew[1][g]) + (ew[2][g] + ew[3][g])) + ((ew[4][g] + ew[5][g]) + (ew[6][g] + ew[7][g]));
}

fn rescale_u(u: u32, c: array<vec4<f32>, 3>) {
    if (u < NQ) {
        av[0u * QS + u] = av[0u * QS + u] * c[0u / 4u][0u % 4u];
        av[1u * QS + u] = av[1u * QS + u] * c[1u / 4u][1u % 4u];
        av[2u * QS + u] = av[2u * QS + u] * c[2u / 4u][2u % 4u];
        av[3u * QS + u] = av[3u * QS + u] * c[3u / 4u][3u % 4u];
        av[4u * QS + u] = av[4u * QS + u] * c[4u / 4u][4u % 4u];
        av[5u * QS + u] = av[5u * QS + u] * c[5u / 4u][5u % 4u];
        av[6u * QS + u] = av[6u * QS + u] * c[6u / 4u][6u % 4u];
        av[7u * QS + u] = av[7u * QS + u] * c[7u / 4u][7u % 4u];
        av[8u * QS + u] = av[8u * QS + u] * c[8u / 4u][8u % 4u];
        av[9u * QS + u] = av[9u * QS + u] * c[9u / 4u][9u % 4u];
        av[10u * QS + u] = av[10u * QS + u] * c[10u / 4u][10u % 4u];
        av[11u * QS + u] = av[11u * QS + u] * c[11u / 4u][11u % 4u];
    }
}

// -- value side: accumulate one value row with weights e (one per query) ------------------------
fn pv_u(u: u32, row: u32, c4: u32, e: array<vec4<f32>, 3>) {
    if (u >= NQ) {
        return;
    }
    let t = v_at(row, c4 + u);
    av[0u * QS + u] = fma(vec4<f32>(e[0u / 4u][0u % 4u]), t, av[0u * QS + u]);
    av[1u * QS + u] = fma(vec4<f32>(e[1u / 4u][1u % 4u]), t, av[1u * QS + u]);
    av[2u * QS + u] = fma(vec4<f32>(e[2u / 4u][2u % 4u]), t, av[2u * QS + u]);
    av[3u * QS + u] = fma(vec4<f32>(e[3u / 4u][3u % 4u]), t, av[3u * QS + u]);
    av[4u * QS + u] = fma(vec4<f32>(e[4u / 4u][4u % 4u]), t, av[4u * QS + u]);
    av[5u * QS + u] = fma(vec4<f32>(e[5u / 4u][5u % 4u]), t, av[5u * QS + u]);
    av[6u * QS + u] = fma(vec4<f32>(e[6u / 4u][6u % 4u]), t, av[6u * QS + u]);
    av[7u * QS + u] = fma(vec4<f32>(e[7u / 4u][7u % 4u]), t, av[7u * QS + u]);
    av[8u * QS + u] = fma(vec4<f32>(e[8u / 4u][8u % 4u]), t, av[8u * QS + u]);
    av[9u * QS + u] = fma(vec4<f32>(e[9u / 4u][9u % 4u]), t, av[9u * QS + u]);
    av[10u * QS + u] = fma(vec4<f32>(e[10u / 4u][10u % 4u]), t, av[10u * QS + u]);
    av[11u * QS + u] = fma(vec4<f32>(e[11u / 4u][11u % 4u]), t, av[11u * QS + u]);
}

fn accum(key: u32, e: array<vec4<f32>, 3>) {
    let kc = min(key, p.nk - 1u);
    let c4 = (p.v_base + hoff) / 4u;
    pv_u(0u, kc, c4, e);
    pv_u(1u, kc, c4, e);
    pv_u(2u, kc, c4, e);
    pv_u(3u, kc, c4, e);
    pv_u(4u, kc, c4, e);
    pv_u(5u, kc, c4, e);
    pv_u(6u, kc, c4, e);
    pv_u(7u, kc, c4, e);
    pv_u(8u, kc, c4, e);
    pv_u(9u, kc, c4, e);
    pv_u(10u, kc, c4, e);
    pv_u(11u, kc, c4, e);
    pv_u(12u, kc, c4, e);
    pv_u(13u, kc, c4, e);
    pv_u(14u, kc, c4, e);
    pv_u(15u, kc, c4, e);
    pv_u(16u, kc, c4, e);
    pv_u(17u, kc, c4, e);
    pv_u(18u, kc, c4, e);
    pv_u(19u, kc, c4, e);
    pv_u(20u, kc, c4, e);
    pv_u(21u, kc, c4, e);
    pv_u(22u, kc, c4, e);
    pv_u(23u, kc, c4, e);
}

fn out_u(u: u32, b4: u32, inv: f32) {
    if (u < NQ) {
        out[b4 + u] = tq[u] * inv;
    }
}

fn attention_lavapipe_body(wid: vec3<u32>, nwg: vec3<u32>, lane: u32) {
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
        th_g(4u);
        th_g(5u);
    }
    for (var i = 0u; i < 12u; i++) {
        stage_query(q0 + 8u * i);
        switch (i) {
            case 0u: { put_q(0u); }
            case 1u: { put_q(1u); }
            case 2u: { put_q(2u); }
            case 3u: { put_q(3u); }
            case 4u: { put_q(4u); }
            case 5u: { put_q(5u); }
            case 6u: { put_q(6u); }
            case 7u: { put_q(7u); }
            case 8u: { put_q(8u); }
            case 9u: { put_q(9u); }
            case 10u: { put_q(10u); }
            case 11u: { put_q(11u); }
            default: {}
        }
    }
    var m: array<vec4<f32>, 3>;
    var l: array<vec4<f32>, 3>;
    m[0] = vec4<f32>(NEG_BIG);
    m[1] = vec4<f32>(NEG_BIG);
    m[2] = vec4<f32>(NEG_BIG);
    for (var kb = 0u; kb < p.nk; kb += 8u) {
        for (var b = 0u; b < 8u; b++) {
            score(kb + b);
            switch (b) {
                case 0u: { put_s(0u); }
                case 1u: { put_s(1u); }
                case 2u: { put_s(2u); }
                case 3u: { put_s(3u); }
                case 4u: { put_s(4u); }
                case 5u: { put_s(5u); }
                case 6u: { put_s(6u); }
                case 7u: { put_s(7u); }
                default: {}
            }
        }
        var c: array<vec4<f32>, 3>;
        let n0 = softmax_g(0u, m[0]);
        let n1 = softmax_g(1u, m[1]);
        let n2 = softmax_g(2u, m[2]);
        c[0] = exp2(m[0] - n0);
        c[1] = exp2(m[1] - n1);
        c[2] = exp2(m[2] - n2);
        m[0] = n0;
        m[1] = n1;
        m[2] = n2;
        l[0] = l[0] * c[0] + weights_g(0u, n0);
        l[1] = l[1] * c[1] + weights_g(1u, n1);
        l[2] = l[2] * c[2] + weights_g(2u, n2);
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
        rescale_u(16u, c);
        rescale_u(17u, c);
        rescale_u(18u, c);
        rescale_u(19u, c);
        rescale_u(20u, c);
        rescale_u(21u, c);
        rescale_u(22u, c);
        rescale_u(23u, c);
        for (var b = 0u; b < 8u; b++) {
            var e: array<vec4<f32>, 3>;
            switch (b) {
                case 0u: { e = ew[0u]; }
                case 1u: { e = ew[1u]; }
                case 2u: { e = ew[2u]; }
                case 3u: { e = ew[3u]; }
                case 4u: { e = ew[4u]; }
                case 5u: { e = ew[5u]; }
                case 6u: { e = ew[6u]; }
                case 7u: { e = ew[7u]; }
                default: {}
            }
            accum(kb + b, e);
        }
    }
    for (var i = 0u; i < 12u; i++) {
        var inv = 0.0;
        switch (i) {
            case 0u: { get_a(0u); inv = 1.0 / l[0u / 4u][0u % 4u]; }
            case 1u: { get_a(1u); inv = 1.0 / l[1u / 4u][1u % 4u]; }
            case 2u: { get_a(2u); inv = 1.0 / l[2u / 4u][2u % 4u]; }
            case 3u: { get_a(3u); inv = 1.0 / l[3u / 4u][3u % 4u]; }
            case 4u: { get_a(4u); inv = 1.0 / l[4u / 4u][4u % 4u]; }
            case 5u: { get_a(5u); inv = 1.0 / l[5u / 4u][5u % 4u]; }
            case 6u: { get_a(6u); inv = 1.0 / l[6u / 4u][6u % 4u]; }
            case 7u: { get_a(7u); inv = 1.0 / l[7u / 4u][7u % 4u]; }
            case 8u: { get_a(8u); inv = 1.0 / l[8u / 4u][8u % 4u]; }
            case 9u: { get_a(9u); inv = 1.0 / l[9u / 4u][9u % 4u]; }
            case 10u: { get_a(10u); inv = 1.0 / l[10u / 4u][10u % 4u]; }
            case 11u: { get_a(11u); inv = 1.0 / l[11u / 4u][11u % 4u]; }
            default: {}
        }
        let n = q0 + 8u * i;
        if (n < p.nq) {
            let b4 = (p.o_base + n * p.o_stride + hoff) / 4u;
            out_u(0u, b4, inv);
            out_u(1u, b4, inv);
            out_u(2u, b4, inv);
            out_u(3u, b4, inv);
            out_u(4u, b4, inv);
            out_u(5u, b4, inv);
            out_u(6u, b4, inv);
            out_u(7u, b4, inv);
            out_u(8u, b4, inv);
            out_u(9u, b4, inv);
            out_u(10u, b4, inv);
            out_u(11u, b4, inv);
            out_u(12u, b4, inv);
            out_u(13u, b4, inv);
            out_u(14u, b4, inv);
            out_u(15u, b4, inv);
            out_u(16u, b4, inv);
            out_u(17u, b4, inv);
            out_u(18u, b4, inv);
            out_u(19u, b4, inv);
            out_u(20u, b4, inv);
            out_u(21u, b4, inv);
            out_u(22u, b4, inv);
            out_u(23u, b4, inv);
        }
    }
}
