// conv2d.wgsl — out[Ho, Wo, Cout] = bias + conv2d(x[H, W, Cin], W; kernel k, stride s, zero pad p),
// the 3×3 / k×k convolutions of the DPT head and (k = s = 16, p = 0) the patch embeddings.
// Ho = (H + 2p − k)/s + 1, Wo likewise; input pixel of output (oy, ox) and tap (ky, kx) is
// (oy·s − p + ky, ox·s − p + kx), zero outside [0, H) × [0, W).
//
// Bindings (group 0):
//   0 params   uniform Params
//   1 x        array<f32>  input map, channels-last [H, W, Cin]; a window of rows starting at global
//                          row in_row0: element (iy, ix, ci) at off_x + ((iy − in_row0)·W + ix)·Cin + ci
//   2 w        array<u32>  weight [k·k·Cin, Cout] (matmul-like), element (ky, kx, ci, co) at
//                          ((ky·k + kx)·Cin + ci)·Cout + co: f32 bits, or (W_F16) two f16 per word,
//                          element 2i in the low half
//   3 bias     array<f32>  [Cout]  (read only when flags & 1; input 0 bound as a dummy otherwise)
//   4 out      array<f32>  output pixels [pix0, pix0 + npix) of the flat pixel index q = oy·Wo + ox,
//                          channels-last: element (q, co) at off_o + (q − pix0)·Cout + co
// Entry points: conv2d_cpu (lavapipe tuning, broadcast), conv2d_gpu (shared-memory tiles).

struct Params {
    h: u32,
    w: u32,
    cin: u32,
    cout: u32,
    wo: u32,
    k: u32,
    stride: u32,
    pad: u32,
    pix0: u32,
    npix: u32,
    in_row0: u32,
    off_x: u32,
    off_o: u32,
    flags: u32,
    _pad0: u32,
    _pad1: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read> w: array<u32>;
@group(0) @binding(3) var<storage, read> bias: array<f32>;
@group(0) @binding(4) var<storage, read_write> out: array<f32>;

override W_F16: bool = false;

fn load_w(i: u32) -> f32 {
    if (W_F16) {
        let pair = unpack2x16float(w[i >> 1u]);
        return select(pair.x, pair.y, (i & 1u) == 1u);
    }
    return bitcast<f32>(w[i]);
}

// Four consecutive weights starting at element i (all in range).
fn load_w4(i: u32) -> vec4<f32> {
    if (W_F16) {
        if ((i & 1u) == 0u) {
            let j = i >> 1u;
            return vec4<f32>(unpack2x16float(w[j]), unpack2x16float(w[j + 1u]));
        }
        return vec4<f32>(load_w(i), load_w(i + 1u), load_w(i + 2u), load_w(i + 3u));
    }
    return bitcast<vec4<f32>>(vec4<u32>(w[i], w[i + 1u], w[i + 2u], w[i + 3u]));
}

fn store(q_local: u32, co: u32, acc: f32) {
    var v = acc;
    if ((p.flags & 1u) != 0u) {
        v += bias[co];
    }
    out[p.off_o + q_local * p.cout + co] = v;
}

// ---- CPU-device (lavapipe) tuning: the no-shared-memory "broadcast" kernel -------------------
// A workgroup is 8 lanes along the output channels; it owns 8 consecutive output pixels (flat
// index, so small Wo wastes nothing) × a band of 128 channels. Lane l holds 8 pixels × 4 vec4 at
// channels band·128 + j·32 + l·4 (j = 0..3): each j is one contiguous 128-byte weight load across
// the lanes, and every lane reads the same input value (pixels come from the workgroup id only).
// Per kernel row ky, when the 8 pixels' whole k-wide input run is inside the map (always when
// p = 0, e.g. the patch embedding), the (kx, ci) taps are one contiguous run of k·Cin values in
// both x and W; border blocks take a per-tap path with zero padding. Workgroups walk down the
// pixel blocks of one channel band before moving on, which keeps that band of W in cache.
const CPU_PIX: u32 = 8u;
const CPU_BAND: u32 = 128u;

// Weights of taps row `row` (a row of the [k·k·Cin, Cout] matrix) for this lane's 16 channels.
fn band(row: u32, c0: u32, full: bool) -> mat4x4<f32> {
    let i = row * p.cout + c0;
    if (full) {
        return mat4x4<f32>(load_w4(i), load_w4(i + 32u), load_w4(i + 64u), load_w4(i + 96u));
    }
    var m = mat4x4<f32>();
    for (var j = 0u; j < 4u; j++) {
        for (var e = 0u; e < 4u; e++) {
            if (c0 + j * 32u + e < p.cout) {
                m[j][e] = load_w(i + j * 32u + e);
            }
        }
    }
    return m;
}

@compute @workgroup_size(8)
fn conv2d_cpu(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
              @builtin(local_invocation_index) lane: u32) {
    let blocks = (p.npix + CPU_PIX - 1u) / CPU_PIX;
    let bands = (p.cout + CPU_BAND - 1u) / CPU_BAND;
    let flat = flat_workgroup(wid, nwg);
    if (flat >= blocks * bands) {
        return;
    }
    let q0 = (flat % blocks) * CPU_PIX;
    let c0 = (flat / blocks) * CPU_BAND + lane * 4u;
    let full = c0 + 3u * 32u + 4u <= p.cout;
    let k = p.k;
    let h = i32(p.h);
    let wi = i32(p.w);
    let kc = k * p.cin;
    // Input origin (top-left tap) of each pixel; the last block repeats its last pixel.
    var iy0: array<i32, 8>;
    var ix0: array<i32, 8>;
    for (var i = 0u; i < 8u; i++) {
        let q = p.pix0 + min(q0 + i, p.npix - 1u);
        iy0[i] = i32((q / p.wo) * p.stride) - i32(p.pad);
        ix0[i] = i32((q % p.wo) * p.stride) - i32(p.pad);
    }
    var acc: array<array<vec4<f32>, 4>, 8>;
    for (var i = 0u; i < 8u; i++) {
        for (var j = 0u; j < 4u; j++) {
            acc[i][j] = vec4<f32>(0.0);
        }
    }
    var base: array<u32, 8>;
    var ok: array<bool, 8>;
    for (var ky = 0u; ky < k; ky++) {
        var inside = true;
        for (var i = 0u; i < 8u; i++) {
            let iy = iy0[i] + i32(ky);
            let row_ok = iy >= 0 && iy < h;
            inside = inside && row_ok && ix0[i] >= 0 && ix0[i] + i32(k) <= wi;
            ok[i] = row_ok;
            // Rows outside the map point at the window's first row (read, then zeroed).
            let r = u32(select(i32(p.in_row0), iy, row_ok)) - p.in_row0;
            base[i] = p.off_x + r * p.w * p.cin;
        }
        if (inside) {
            // The k·Cin taps of this kernel row are contiguous in x and in W.
            for (var i = 0u; i < 8u; i++) {
                base[i] += u32(ix0[i]) * p.cin;
            }
            let wrow = ky * kc;
            for (var t = 0u; t < kc; t++) {
                let b = band(wrow + t, c0, full);
                for (var i = 0u; i < 8u; i++) {
                    let av = vec4<f32>(x[base[i] + t]);
                    acc[i][0] = fma(av, b[0], acc[i][0]);
                    acc[i][1] = fma(av, b[1], acc[i][1]);
                    acc[i][2] = fma(av, b[2], acc[i][2]);
                    acc[i][3] = fma(av, b[3], acc[i][3]);
                }
            }
        } else {
            // Border block: tap by tap, zero outside the map.
            for (var kx = 0u; kx < k; kx++) {
                var tb: array<u32, 8>;
                var tok: array<bool, 8>;
                for (var i = 0u; i < 8u; i++) {
                    let ix = ix0[i] + i32(kx);
                    tok[i] = ok[i] && ix >= 0 && ix < wi;
                    tb[i] = base[i] + select(0u, u32(ix) * p.cin, tok[i]);
                }
                let wrow = (ky * k + kx) * p.cin;
                for (var ci = 0u; ci < p.cin; ci++) {
                    let b = band(wrow + ci, c0, full);
                    for (var i = 0u; i < 8u; i++) {
                        let av = vec4<f32>(select(0.0, x[tb[i] + ci], tok[i]));
                        acc[i][0] = fma(av, b[0], acc[i][0]);
                        acc[i][1] = fma(av, b[1], acc[i][1]);
                        acc[i][2] = fma(av, b[2], acc[i][2]);
                        acc[i][3] = fma(av, b[3], acc[i][3]);
                    }
                }
            }
        }
    }
    for (var i = 0u; i < 8u; i++) {
        let q = q0 + i;
        if (q >= p.npix) {
            break;
        }
        for (var j = 0u; j < 4u; j++) {
            for (var e = 0u; e < 4u; e++) {
                let c = c0 + j * 32u + e;
                if (c < p.cout) {
                    store(q, c, acc[i][j][e]);
                }
            }
        }
    }
}

// ---- GPU tuning: implicit GEMM, 64 pixels × 64 channels per workgroup, 16×16 threads of 4×4
// outputs, the flat tap index t = (ky·k + kx)·Cin + ci in steps of 16 ------------------------
const TM: u32 = 64u;
const TN: u32 = 64u;
const TK: u32 = 16u;
var<workgroup> tile_a: array<f32, 1024>; // [TK][TM], transposed so a thread's 4 pixels are adjacent
var<workgroup> tile_b: array<f32, 1024>; // [TK][TN]

@compute @workgroup_size(16, 16)
fn conv2d_gpu(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
              @builtin(local_invocation_id) lid: vec3<u32>) {
    let row_tiles = (p.npix + TM - 1u) / TM;
    let col_tiles = (p.cout + TN - 1u) / TN;
    let flat = flat_workgroup(wid, nwg);
    // The whole workgroup returns together, so the barriers below stay uniform.
    if (flat >= row_tiles * col_tiles) {
        return;
    }
    let r0 = (flat % row_tiles) * TM;
    let c0 = (flat / row_tiles) * TN;
    let tid = lid.y * 16u + lid.x;
    let kdim = p.k * p.k * p.cin;
    // This thread loads A-tile tap column ak for pixels ar = tid/16 + 16e (e = 0..3) and B-tile
    // rows bk = tid/64 + 4e at column bc.
    let ak = tid % TK;
    let bc = tid % TN;
    var iy0: array<i32, 4>;
    var ix0: array<i32, 4>;
    var pix_ok: array<bool, 4>;
    for (var e = 0u; e < 4u; e++) {
        let ar = tid / TK + e * 16u;
        pix_ok[e] = r0 + ar < p.npix;
        let q = p.pix0 + min(r0 + ar, p.npix - 1u);
        iy0[e] = i32((q / p.wo) * p.stride) - i32(p.pad);
        ix0[e] = i32((q % p.wo) * p.stride) - i32(p.pad);
    }
    var acc: array<array<f32, 4>, 4>;
    for (var i = 0u; i < 4u; i++) {
        for (var j = 0u; j < 4u; j++) {
            acc[i][j] = 0.0;
        }
    }
    for (var k0 = 0u; k0 < kdim; k0 += TK) {
        let t = k0 + ak;
        let kk = t / p.cin;
        let ci = t % p.cin;
        let ky = i32(kk / p.k);
        let kx = i32(kk % p.k);
        for (var e = 0u; e < 4u; e++) {
            let ar = tid / TK + e * 16u;
            let iy = iy0[e] + ky;
            let ix = ix0[e] + kx;
            var av = 0.0;
            if (pix_ok[e] && t < kdim && iy >= 0 && iy < i32(p.h) && ix >= 0 && ix < i32(p.w)) {
                av = x[p.off_x + ((u32(iy) - p.in_row0) * p.w + u32(ix)) * p.cin + ci];
            }
            tile_a[ak * TM + ar] = av;
            let bk = tid / TN + e * 4u;
            var bv = 0.0;
            if (k0 + bk < kdim && c0 + bc < p.cout) {
                bv = load_w((k0 + bk) * p.cout + c0 + bc);
            }
            tile_b[bk * TN + bc] = bv;
        }
        workgroupBarrier();
        for (var kk2 = 0u; kk2 < TK; kk2++) {
            var av: array<f32, 4>;
            var bv: array<f32, 4>;
            for (var i = 0u; i < 4u; i++) {
                av[i] = tile_a[kk2 * TM + lid.y * 4u + i];
                bv[i] = tile_b[kk2 * TN + lid.x * 4u + i];
            }
            for (var i = 0u; i < 4u; i++) {
                for (var j = 0u; j < 4u; j++) {
                    acc[i][j] = fma(av[i], bv[j], acc[i][j]);
                }
            }
        }
        workgroupBarrier();
    }
    for (var i = 0u; i < 4u; i++) {
        let q = r0 + lid.y * 4u + i;
        for (var j = 0u; j < 4u; j++) {
            let c = c0 + lid.x * 4u + j;
            if (q < p.npix && c < p.cout) {
                store(q, c, acc[i][j]);
            }
        }
    }
}
