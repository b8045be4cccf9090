// rope.wgsl — RoPE2D ("RoPE100", docs/model.md §4) on a token tensor out[N, C] = RoPE(x[N, C], pos).
//
// Bindings (group 0):
//   0 params   uniform Params
//   1 x        array<f32>  [N, C] row-major, element (n, c) at off_x + n*C + c; C = heads*dh,
//                          channel h*dh + d (head-major)
//   2 pos      array<f32>  [N, 2] at off_p + n*2: (y, x) integer values stored as f32
//   3 out      array<f32>  [N, C] at off_o + n*C + c
// Per head, D = dh/2 dims per axis: dims [0, D) rotated by y, [D, 2D) by x; inside each half,
// element j pairs with j + D/2 (j < D/2), θ_j = base^(−2j/D) in f32:
//   out[j]       = a·cos(pθ_j) − b·sin(pθ_j)
//   out[j + D/2] = b·cos(pθ_j) + a·sin(pθ_j)        (a = x[j], b = x[j + D/2])
// One invocation per rotated pair; `rows` is the chunk's row count (row-split by the planner).
// Entry point: rope2d.

struct Params {
    rows: u32,
    c: u32,
    dh: u32,
    off_x: u32,
    off_p: u32,
    off_o: u32,
    log2_base: f32,
    _pad: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read> pos: array<f32>;
@group(0) @binding(3) var<storage, read_write> out: array<f32>;

const TWO_PI_HI: f32 = 6.28318548202514648;   // f32(2π)
const TWO_PI_LO: f32 = -1.74845553e-7;        // 2π − f32(2π)
const INV_TWO_PI: f32 = 0.159154943091895336;

// (cos, sin) of p·θ_j, θ_j = base^(−2j/D): the angle reduced to [−π, π] first so drivers with
// short-range sin/cos stay accurate.
fn rope_cs(pv: f32, j: u32, d: u32) -> vec2<f32> {
    let theta = exp2(-f32(2u * j) / f32(d) * p.log2_base);
    let a = pv * theta;
    let k = round(a * INV_TWO_PI);
    let r = fma(-k, TWO_PI_LO, fma(-k, TWO_PI_HI, a));
    return vec2<f32>(cos(r), sin(r));
}

const WG: u32 = 64u;

@compute @workgroup_size(64)
fn rope2d(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
          @builtin(local_invocation_index) lane: u32) {
    let half_c = p.c / 2u;
    let t = flat_workgroup(wid, nwg) * WG + lane;
    if (t >= p.rows * half_c) {
        return;
    }
    let n = t / half_c;
    let r = t % half_c;
    let hd = p.dh / 2u;          // pairs per head = D
    let q = p.dh / 4u;           // D/2
    let h = r / hd;
    let rr = r % hd;
    let axis = rr / q;           // 0 = y, 1 = x
    let j = rr % q;
    let e0 = h * p.dh + axis * hd + j;
    let e1 = e0 + q;
    let cs = rope_cs(pos[p.off_p + n * 2u + axis], j, hd);
    let a = x[p.off_x + n * p.c + e0];
    let b = x[p.off_x + n * p.c + e1];
    out[p.off_o + n * p.c + e0] = a * cs.x - b * cs.y;
    out[p.off_o + n * p.c + e1] = b * cs.x + a * cs.y;
}
