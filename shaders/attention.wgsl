// attention.wgsl — attention with q, k, v in storage buffers, on top of attention_common.wgsl
// (the formula, the Params block and bindings 0, 4–6 are described there):
//   1 qs  array<vec4<f32>>  q rows, element (n, c) at q_base + n*q_stride + c (c = h·dh + d)
//   2 ks  array<vec4<f32>>  k rows, likewise with k_base, k_stride
//   3 vs  array<vec4<f32>>  v rows, likewise with v_base, v_stride
// Entry points: attention_lavapipe (lavapipe tuning, dh ≤ 96), attention_lavapipe_loop (lavapipe
// tuning, any dh), attention_gpu (shared-memory key/value tiles, any dh).

@group(0) @binding(1) var<storage, read> qs: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> ks: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> vs: array<vec4<f32>>;

// Texel (vec4) `c4` of row `row`; the row strides are multiples of 4, so rows start on a vec4.
fn q_at(row: u32, c4: u32) -> vec4<f32> {
    return qs[row * (p.q_stride / 4u) + c4];
}

fn k_at(row: u32, c4: u32) -> vec4<f32> {
    return ks[row * (p.k_stride / 4u) + c4];
}

fn v_at(row: u32, c4: u32) -> vec4<f32> {
    return vs[row * (p.v_stride / 4u) + c4];
}

// Element column `e` of row `row` of q (sel 0), k (1) or v (2).
fn elem_rc(sel: u32, row: u32, e: u32) -> f32 {
    if (sel == 0u) {
        return elem(0u, row * p.q_stride + e);
    } else if (sel == 1u) {
        return elem(1u, row * p.k_stride + e);
    }
    return elem(2u, row * p.v_stride + e);
}

// One f32 element of q (sel 0), k (1) or v (2).
fn elem(sel: u32, e: u32) -> f32 {
    if (sel == 0u) {
        return qs[e / 4u][e % 4u];
    } else if (sel == 1u) {
        return ks[e / 4u][e % 4u];
    }
    return vs[e / 4u][e % 4u];
}

// Quarter-layout vec4 j of the head row starting at element `base`.
fn load4(sel: u32, base: u32, j: u32) -> vec4<f32> {
    return vec4<f32>(elem(sel, base + j), elem(sel, base + NQ + j), elem(sel, base + 2u * NQ + j),
                     elem(sel, base + 3u * NQ + j));
}

@compute @workgroup_size(8)
fn attention_lavapipe(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                      @builtin(local_invocation_index) lane: u32) {
    attention_lavapipe_body(wid, nwg, lane);
}

// ---- CPU-device tuning, dh > 96: attention_lavapipe_loop ------------------------------------------------
// The same scheme with loops (2 queries per lane, 16 per workgroup): correct for every head dim,
// fast only where the driver unrolls the head-dim loops.
const QL: u32 = 2u;
const KB: u32 = 8u;

@compute @workgroup_size(8)
fn attention_lavapipe_loop(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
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
            let pq = qpos[p.qpos_base / 2u + n];
            py = pq.x;
            px = pq.y;
        }
        for (var j = 0u; j < NQ; j++) {
            var t = load4(0u, base, j);
            if (rope) {
                let cy = cos_sin(py * theta[j]);
                let cx = cos_sin(px * theta[j]);
                t = rotate4(t, vec2<f32>(cy.x, cx.x), vec2<f32>(cy.y, cx.y));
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
                let pk = kpos[p.kpos_base / 2u + key];
                ky = pk.x;
                kx = pk.y;
            }
            var d: array<vec4<f32>, QL>;
            for (var i = 0u; i < QL; i++) {
                d[i] = vec4<f32>(0.0);
            }
            for (var j = 0u; j < NQ; j++) {
                var t = load4(1u, base, j);
                if (rope) {
                    let cy = cos_sin(ky * theta[j]);
                    let cx = cos_sin(kx * theta[j]);
                    t = rotate4(t, vec2<f32>(cy.x, cx.x), vec2<f32>(cy.y, cx.y));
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
            let pq = qpos[p.qpos_base / 2u + n];
            py = pq.x;
            px = pq.y;
        }
        for (var j = 0u; j < NQ; j++) {
            var t = load4(0u, base, j);
            if (rope) {
                let tj = rope_theta(j);
                let cy = cos_sin(py * tj);
                let cx = cos_sin(px * tj);
                t = rotate4(t, vec2<f32>(cy.x, cx.x), vec2<f32>(cy.y, cx.y));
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
                let pk = kpos[p.kpos_base / 2u + key];
                let cy = cos_sin(pk.x * tj);
                let cx = cos_sin(pk.y * tj);
                t = rotate4(t, vec2<f32>(cy.x, cx.x), vec2<f32>(cy.y, cx.y));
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
