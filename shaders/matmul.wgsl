// matmul.wgsl — out[M,N] = epilogue(A[M,K] · W[K,N] + bias[N]), the linear layers of the network.
// Compiled with common.wgsl, weights.wgsl and matmul_common.wgsl prepended (Params, bias, res, out
// and the epilogue are there).
//
// Bindings (group 0), besides matmul_common.wgsl's 0, 3, 4, 5:
//   1 a        array<f32>  A, row-major [M, K], element (m, k) at off_a + m*K + k
//   2 w        W, row-major [K, N], with its vector views at 6 and 7: see weights.wgsl
//   6, 7       the weight buffer's vector views (weights.wgsl; W_VEC when N % 4 == 0)
// Entry points: matmul_gpu (shared-memory tiles) here; the lavapipe tuning is
// shaders/matmul_lavapipe.wgsl (storage buffers, any shape), compiled with this file prepended, and
// shaders/matmul_texture.wgsl (A and W read through textures, K % 64 == 0 and N % 4 == 0).

@group(0) @binding(1) var<storage, read> a: array<f32>;

// ---- GPU tuning: 64×64 output tiles, 16×16 threads of 4×4 outputs, K in steps of 16 ----------
const TM: u32 = 64u;
const TN: u32 = 64u;
const TK: u32 = 16u;
var<workgroup> tile_a: array<f32, 1024>; // [TK][TM], transposed so a thread's 4 rows are adjacent
var<workgroup> tile_b: array<f32, 1024>; // [TK][TN]

@compute @workgroup_size(16, 16)
fn matmul_gpu(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
              @builtin(local_invocation_id) lid: vec3<u32>) {
    let row_tiles = (p.m + TM - 1u) / TM;
    let col_tiles = (p.n + TN - 1u) / TN;
    let flat = flat_workgroup(wid, nwg);
    // The whole workgroup returns together, so the barriers below stay uniform.
    if (flat >= row_tiles * col_tiles) {
        return;
    }
    let r0 = (flat % row_tiles) * TM;
    let c0 = (flat / row_tiles) * TN;
    let tid = lid.y * 16u + lid.x;
    var acc: array<array<f32, 4>, 4>;
    for (var i = 0u; i < 4u; i++) {
        for (var j = 0u; j < 4u; j++) {
            acc[i][j] = 0.0;
        }
    }
    for (var k0 = 0u; k0 < p.k; k0 += TK) {
        // 256 threads load 1024 elements of each tile.
        for (var e = 0u; e < 4u; e++) {
            let idx = tid + e * 256u;
            // A tile: row idx / TK, k idx % TK.
            let ar = idx / TK;
            let ak = idx % TK;
            var av = 0.0;
            if (r0 + ar < p.m && k0 + ak < p.k) {
                av = a[p.off_a + (r0 + ar) * p.k + k0 + ak];
            }
            tile_a[ak * TM + ar] = av;
            // B tile: k idx / TN, col idx % TN.
            let bk = idx / TN;
            let bc = idx % TN;
            var bv = 0.0;
            if (k0 + bk < p.k && c0 + bc < p.n) {
                bv = load_w((k0 + bk) * p.n + c0 + bc);
            }
            tile_b[bk * TN + bc] = bv;
        }
        workgroupBarrier();
        for (var kk = 0u; kk < TK; kk++) {
            var av: array<f32, 4>;
            var bv: array<f32, 4>;
            for (var i = 0u; i < 4u; i++) {
                av[i] = tile_a[kk * TM + lid.y * 4u + i];
                bv[i] = tile_b[kk * TN + lid.x * 4u + i];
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
        let r = r0 + lid.y * 4u + i;
        for (var j = 0u; j < 4u; j++) {
            let c = c0 + lid.x * 4u + j;
            if (r < p.m && c < p.n) {
                epilogue(r, c, acc[i][j]);
            }
        }
    }
}
