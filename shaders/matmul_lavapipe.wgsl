// matmul_lavapipe.wgsl — the lavapipe ("Cpu" tuning) kernel of matmul: out[M,N] = epilogue(A·W + bias).
// Compiled with common.wgsl, weights.wgsl and matmul.wgsl prepended (`MATMUL_LAVAPIPE` in
// crates/engine/src/ops/matmul.rs), which give Params, the bindings 0-7 and epilogue(); it adds
//   8 a4       array<vec4<f32>>  A again, as vectors (read only when A_VEC: K % 4 == 0 and
//              off_a % 4 == 0, so every row starts on a vector and the binding is whole vectors)
// It uses subgroupBroadcast (wgpu Features::SUBGROUP; lavapipe's subgroup is its 8 SIMD lanes,
// the workgroup), which is why it is a file of its own: matmul.wgsl stays subgroup-free.

@group(0) @binding(8) var<storage, read> a4: array<vec4<f32>>;

override A_VEC: bool = false;

// A[i .. i+4] (i % 4 == 0 when A_VEC): one vector load instead of four scalar ones.
fn load_a4(i: u32) -> vec4<f32> {
    if (A_VEC) {
        return a4[i >> 2u];
    }
    return vec4<f32>(a[i], a[i + 1u], a[i + 2u], a[i + 3u]);
}

// ---- the no-shared-memory "broadcast" kernel ------------------------------------------------
// A workgroup is 8 lanes along the columns; it owns CPU_ROWS rows × CPU_BAND columns. Lane l
// holds CPU_ROWS rows × CPU_VECS vec4 at columns band*CPU_BAND + j*32 + l*4, so each j is one
// contiguous 128-byte load across the lanes. Workgroups walk down the row blocks of one column
// band before moving on, which keeps the band of W in cache.
// Why this shape (llvmpipe 22.3): every storage load is a loop over the 8 lanes with a bounds
// check per component, so the cost goes by the number of load instructions, more than by their
// width. Hence: W as vec4 (vec2<u32> for f16), k unrolled 4x so A comes as one vec4 per row, and
// the A rows of a workgroup loaded once per lane (lane l: row 8g + l) and handed round with
// subgroupBroadcast (a register extract) instead of all 8 lanes loading the same value.
// Accumulators are named variables, since local arrays live in scratch memory. GFLOP per
// CPU-second, 576×1024×4096 f32/f16: 16 rows × 4 vec4, k by 1: 7.5/8.3; k by 4 with vec4 A:
// 9.2/11.5; + subgroup A: 15.4/17.3. JIT time grows steeply with the accumulator count.
// ---- begin generated: tools/gen_matmul_lavapipe.py 16 4 4 --inter --subgroup (do not edit by hand) ----
const CPU_ROWS: u32 = 16u;
const CPU_VECS: u32 = 4u;
const CPU_BAND: u32 = 128u;

@compute @workgroup_size(8)
fn matmul_lavapipe(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
              @builtin(local_invocation_index) lane: u32) {
    let row_blocks = (p.m + CPU_ROWS - 1u) / CPU_ROWS;
    let bands = (p.n + CPU_BAND - 1u) / CPU_BAND;
    let flat = flat_workgroup(wid, nwg);
    if (flat >= row_blocks * bands) {
        return;
    }
    let r0 = (flat % row_blocks) * CPU_ROWS;
    let c0 = (flat / row_blocks) * CPU_BAND + lane * 4u;
    var acc0_0 = vec4<f32>(0.0); var acc0_1 = vec4<f32>(0.0); var acc0_2 = vec4<f32>(0.0); var acc0_3 = vec4<f32>(0.0);
    var acc1_0 = vec4<f32>(0.0); var acc1_1 = vec4<f32>(0.0); var acc1_2 = vec4<f32>(0.0); var acc1_3 = vec4<f32>(0.0);
    var acc2_0 = vec4<f32>(0.0); var acc2_1 = vec4<f32>(0.0); var acc2_2 = vec4<f32>(0.0); var acc2_3 = vec4<f32>(0.0);
    var acc3_0 = vec4<f32>(0.0); var acc3_1 = vec4<f32>(0.0); var acc3_2 = vec4<f32>(0.0); var acc3_3 = vec4<f32>(0.0);
    var acc4_0 = vec4<f32>(0.0); var acc4_1 = vec4<f32>(0.0); var acc4_2 = vec4<f32>(0.0); var acc4_3 = vec4<f32>(0.0);
    var acc5_0 = vec4<f32>(0.0); var acc5_1 = vec4<f32>(0.0); var acc5_2 = vec4<f32>(0.0); var acc5_3 = vec4<f32>(0.0);
    var acc6_0 = vec4<f32>(0.0); var acc6_1 = vec4<f32>(0.0); var acc6_2 = vec4<f32>(0.0); var acc6_3 = vec4<f32>(0.0);
    var acc7_0 = vec4<f32>(0.0); var acc7_1 = vec4<f32>(0.0); var acc7_2 = vec4<f32>(0.0); var acc7_3 = vec4<f32>(0.0);
    var acc8_0 = vec4<f32>(0.0); var acc8_1 = vec4<f32>(0.0); var acc8_2 = vec4<f32>(0.0); var acc8_3 = vec4<f32>(0.0);
    var acc9_0 = vec4<f32>(0.0); var acc9_1 = vec4<f32>(0.0); var acc9_2 = vec4<f32>(0.0); var acc9_3 = vec4<f32>(0.0);
    var acc10_0 = vec4<f32>(0.0); var acc10_1 = vec4<f32>(0.0); var acc10_2 = vec4<f32>(0.0); var acc10_3 = vec4<f32>(0.0);
    var acc11_0 = vec4<f32>(0.0); var acc11_1 = vec4<f32>(0.0); var acc11_2 = vec4<f32>(0.0); var acc11_3 = vec4<f32>(0.0);
    var acc12_0 = vec4<f32>(0.0); var acc12_1 = vec4<f32>(0.0); var acc12_2 = vec4<f32>(0.0); var acc12_3 = vec4<f32>(0.0);
    var acc13_0 = vec4<f32>(0.0); var acc13_1 = vec4<f32>(0.0); var acc13_2 = vec4<f32>(0.0); var acc13_3 = vec4<f32>(0.0);
    var acc14_0 = vec4<f32>(0.0); var acc14_1 = vec4<f32>(0.0); var acc14_2 = vec4<f32>(0.0); var acc14_3 = vec4<f32>(0.0);
    var acc15_0 = vec4<f32>(0.0); var acc15_1 = vec4<f32>(0.0); var acc15_2 = vec4<f32>(0.0); var acc15_3 = vec4<f32>(0.0);
    let ra0 = p.off_a + min(r0 + 0u, p.m - 1u) * p.k;
    let ra1 = p.off_a + min(r0 + 1u, p.m - 1u) * p.k;
    let ra2 = p.off_a + min(r0 + 2u, p.m - 1u) * p.k;
    let ra3 = p.off_a + min(r0 + 3u, p.m - 1u) * p.k;
    let ra4 = p.off_a + min(r0 + 4u, p.m - 1u) * p.k;
    let ra5 = p.off_a + min(r0 + 5u, p.m - 1u) * p.k;
    let ra6 = p.off_a + min(r0 + 6u, p.m - 1u) * p.k;
    let ra7 = p.off_a + min(r0 + 7u, p.m - 1u) * p.k;
    let ra8 = p.off_a + min(r0 + 8u, p.m - 1u) * p.k;
    let ra9 = p.off_a + min(r0 + 9u, p.m - 1u) * p.k;
    let ra10 = p.off_a + min(r0 + 10u, p.m - 1u) * p.k;
    let ra11 = p.off_a + min(r0 + 11u, p.m - 1u) * p.k;
    let ra12 = p.off_a + min(r0 + 12u, p.m - 1u) * p.k;
    let ra13 = p.off_a + min(r0 + 13u, p.m - 1u) * p.k;
    let ra14 = p.off_a + min(r0 + 14u, p.m - 1u) * p.k;
    let ra15 = p.off_a + min(r0 + 15u, p.m - 1u) * p.k;
    let ral0 = p.off_a + min(r0 + 0u + lane, p.m - 1u) * p.k;
    let ral1 = p.off_a + min(r0 + 8u + lane, p.m - 1u) * p.k;
    // Columns of the ragged last band are clamped into the matrix: they compute garbage that
    // the epilogue never writes, and the loop stays free of per-lane guards.
    let cw0 = clamp_col(c0 + 0u);
    let cw1 = clamp_col(c0 + 32u);
    let cw2 = clamp_col(c0 + 64u);
    let cw3 = clamp_col(c0 + 96u);
    // The k loop is unrolled 4x: llvmpipe writes a loop-carried variable back through the
    // execution mask once per iteration, so each accumulator takes 4 FMAs per write-back.
    let k_main = p.k - p.k % 4u;
    var k = 0u;
    for (; k < k_main; k += 4u) {
        let wrow0 = (k) * p.n;
        let b0_0 = load_w_cols(wrow0, cw0);
        let b0_1 = load_w_cols(wrow0, cw1);
        let b0_2 = load_w_cols(wrow0, cw2);
        let b0_3 = load_w_cols(wrow0, cw3);
        let wrow1 = (k + 1u) * p.n;
        let b1_0 = load_w_cols(wrow1, cw0);
        let b1_1 = load_w_cols(wrow1, cw1);
        let b1_2 = load_w_cols(wrow1, cw2);
        let b1_3 = load_w_cols(wrow1, cw3);
        let wrow2 = (k + 2u) * p.n;
        let b2_0 = load_w_cols(wrow2, cw0);
        let b2_1 = load_w_cols(wrow2, cw1);
        let b2_2 = load_w_cols(wrow2, cw2);
        let b2_3 = load_w_cols(wrow2, cw3);
        let wrow3 = (k + 3u) * p.n;
        let b3_0 = load_w_cols(wrow3, cw0);
        let b3_1 = load_w_cols(wrow3, cw1);
        let b3_2 = load_w_cols(wrow3, cw2);
        let b3_3 = load_w_cols(wrow3, cw3);
        let avl0 = load_a4(ral0 + k);
        let avl1 = load_a4(ral1 + k);
        let av0 = subgroupBroadcast(avl0, 0u);
        let a0_0 = vec4<f32>(av0.x); acc0_0 = fma(a0_0, b0_0, acc0_0); acc0_1 = fma(a0_0, b0_1, acc0_1); acc0_2 = fma(a0_0, b0_2, acc0_2); acc0_3 = fma(a0_0, b0_3, acc0_3);
        let a0_1 = vec4<f32>(av0.y); acc0_0 = fma(a0_1, b1_0, acc0_0); acc0_1 = fma(a0_1, b1_1, acc0_1); acc0_2 = fma(a0_1, b1_2, acc0_2); acc0_3 = fma(a0_1, b1_3, acc0_3);
        let a0_2 = vec4<f32>(av0.z); acc0_0 = fma(a0_2, b2_0, acc0_0); acc0_1 = fma(a0_2, b2_1, acc0_1); acc0_2 = fma(a0_2, b2_2, acc0_2); acc0_3 = fma(a0_2, b2_3, acc0_3);
        let a0_3 = vec4<f32>(av0.w); acc0_0 = fma(a0_3, b3_0, acc0_0); acc0_1 = fma(a0_3, b3_1, acc0_1); acc0_2 = fma(a0_3, b3_2, acc0_2); acc0_3 = fma(a0_3, b3_3, acc0_3);
        let av1 = subgroupBroadcast(avl0, 1u);
        let a1_0 = vec4<f32>(av1.x); acc1_0 = fma(a1_0, b0_0, acc1_0); acc1_1 = fma(a1_0, b0_1, acc1_1); acc1_2 = fma(a1_0, b0_2, acc1_2); acc1_3 = fma(a1_0, b0_3, acc1_3);
        let a1_1 = vec4<f32>(av1.y); acc1_0 = fma(a1_1, b1_0, acc1_0); acc1_1 = fma(a1_1, b1_1, acc1_1); acc1_2 = fma(a1_1, b1_2, acc1_2); acc1_3 = fma(a1_1, b1_3, acc1_3);
        let a1_2 = vec4<f32>(av1.z); acc1_0 = fma(a1_2, b2_0, acc1_0); acc1_1 = fma(a1_2, b2_1, acc1_1); acc1_2 = fma(a1_2, b2_2, acc1_2); acc1_3 = fma(a1_2, b2_3, acc1_3);
        let a1_3 = vec4<f32>(av1.w); acc1_0 = fma(a1_3, b3_0, acc1_0); acc1_1 = fma(a1_3, b3_1, acc1_1); acc1_2 = fma(a1_3, b3_2, acc1_2); acc1_3 = fma(a1_3, b3_3, acc1_3);
        let av2 = subgroupBroadcast(avl0, 2u);
        let a2_0 = vec4<f32>(av2.x); acc2_0 = fma(a2_0, b0_0, acc2_0); acc2_1 = fma(a2_0, b0_1, acc2_1); acc2_2 = fma(a2_0, b0_2, acc2_2); acc2_3 = fma(a2_0, b0_3, acc2_3);
        let a2_1 = vec4<f32>(av2.y); acc2_0 = fma(a2_1, b1_0, acc2_0); acc2_1 = fma(a2_1, b1_1, acc2_1); acc2_2 = fma(a2_1, b1_2, acc2_2); acc2_3 = fma(a2_1, b1_3, acc2_3);
        let a2_2 = vec4<f32>(av2.z); acc2_0 = fma(a2_2, b2_0, acc2_0); acc2_1 = fma(a2_2, b2_1, acc2_1); acc2_2 = fma(a2_2, b2_2, acc2_2); acc2_3 = fma(a2_2, b2_3, acc2_3);
        let a2_3 = vec4<f32>(av2.w); acc2_0 = fma(a2_3, b3_0, acc2_0); acc2_1 = fma(a2_3, b3_1, acc2_1); acc2_2 = fma(a2_3, b3_2, acc2_2); acc2_3 = fma(a2_3, b3_3, acc2_3);
        let av3 = subgroupBroadcast(avl0, 3u);
        let a3_0 = vec4<f32>(av3.x); acc3_0 = fma(a3_0, b0_0, acc3_0); acc3_1 = fma(a3_0, b0_1, acc3_1); acc3_2 = fma(a3_0, b0_2, acc3_2); acc3_3 = fma(a3_0, b0_3, acc3_3);
        let a3_1 = vec4<f32>(av3.y); acc3_0 = fma(a3_1, b1_0, acc3_0); acc3_1 = fma(a3_1, b1_1, acc3_1); acc3_2 = fma(a3_1, b1_2, acc3_2); acc3_3 = fma(a3_1, b1_3, acc3_3);
        let a3_2 = vec4<f32>(av3.z); acc3_0 = fma(a3_2, b2_0, acc3_0); acc3_1 = fma(a3_2, b2_1, acc3_1); acc3_2 = fma(a3_2, b2_2, acc3_2); acc3_3 = fma(a3_2, b2_3, acc3_3);
        let a3_3 = vec4<f32>(av3.w); acc3_0 = fma(a3_3, b3_0, acc3_0); acc3_1 = fma(a3_3, b3_1, acc3_1); acc3_2 = fma(a3_3, b3_2, acc3_2); acc3_3 = fma(a3_3, b3_3, acc3_3);
        let av4 = subgroupBroadcast(avl0, 4u);
        let a4_0 = vec4<f32>(av4.x); acc4_0 = fma(a4_0, b0_0, acc4_0); acc4_1 = fma(a4_0, b0_1, acc4_1); acc4_2 = fma(a4_0, b0_2, acc4_2); acc4_3 = fma(a4_0, b0_3, acc4_3);
        let a4_1 = vec4<f32>(av4.y); acc4_0 = fma(a4_1, b1_0, acc4_0); acc4_1 = fma(a4_1, b1_1, acc4_1); acc4_2 = fma(a4_1, b1_2, acc4_2); acc4_3 = fma(a4_1, b1_3, acc4_3);
        let a4_2 = vec4<f32>(av4.z); acc4_0 = fma(a4_2, b2_0, acc4_0); acc4_1 = fma(a4_2, b2_1, acc4_1); acc4_2 = fma(a4_2, b2_2, acc4_2); acc4_3 = fma(a4_2, b2_3, acc4_3);
        let a4_3 = vec4<f32>(av4.w); acc4_0 = fma(a4_3, b3_0, acc4_0); acc4_1 = fma(a4_3, b3_1, acc4_1); acc4_2 = fma(a4_3, b3_2, acc4_2); acc4_3 = fma(a4_3, b3_3, acc4_3);
        let av5 = subgroupBroadcast(avl0, 5u);
        let a5_0 = vec4<f32>(av5.x); acc5_0 = fma(a5_0, b0_0, acc5_0); acc5_1 = fma(a5_0, b0_1, acc5_1); acc5_2 = fma(a5_0, b0_2, acc5_2); acc5_3 = fma(a5_0, b0_3, acc5_3);
        let a5_1 = vec4<f32>(av5.y); acc5_0 = fma(a5_1, b1_0, acc5_0); acc5_1 = fma(a5_1, b1_1, acc5_1); acc5_2 = fma(a5_1, b1_2, acc5_2); acc5_3 = fma(a5_1, b1_3, acc5_3);
        let a5_2 = vec4<f32>(av5.z); acc5_0 = fma(a5_2, b2_0, acc5_0); acc5_1 = fma(a5_2, b2_1, acc5_1); acc5_2 = fma(a5_2, b2_2, acc5_2); acc5_3 = fma(a5_2, b2_3, acc5_3);
        let a5_3 = vec4<f32>(av5.w); acc5_0 = fma(a5_3, b3_0, acc5_0); acc5_1 = fma(a5_3, b3_1, acc5_1); acc5_2 = fma(a5_3, b3_2, acc5_2); acc5_3 = fma(a5_3, b3_3, acc5_3);
        let av6 = subgroupBroadcast(avl0, 6u);
        let a6_0 = vec4<f32>(av6.x); acc6_0 = fma(a6_0, b0_0, acc6_0); acc6_1 = fma(a6_0, b0_1, acc6_1); acc6_2 = fma(a6_0, b0_2, acc6_2); acc6_3 = fma(a6_0, b0_3, acc6_3);
        let a6_1 = vec4<f32>(av6.y); acc6_0 = fma(a6_1, b1_0, acc6_0); acc6_1 = fma(a6_1, b1_1, acc6_1); acc6_2 = fma(a6_1, b1_2, acc6_2); acc6_3 = fma(a6_1, b1_3, acc6_3);
        let a6_2 = vec4<f32>(av6.z); acc6_0 = fma(a6_2, b2_0, acc6_0); acc6_1 = fma(a6_2, b2_1, acc6_1); acc6_2 = fma(a6_2, b2_2, acc6_2); acc6_3 = fma(a6_2, b2_3, acc6_3);
        let a6_3 = vec4<f32>(av6.w); acc6_0 = fma(a6_3, b3_0, acc6_0); acc6_1 = fma(a6_3, b3_1, acc6_1); acc6_2 = fma(a6_3, b3_2, acc6_2); acc6_3 = fma(a6_3, b3_3, acc6_3);
        let av7 = subgroupBroadcast(avl0, 7u);
        let a7_0 = vec4<f32>(av7.x); acc7_0 = fma(a7_0, b0_0, acc7_0); acc7_1 = fma(a7_0, b0_1, acc7_1); acc7_2 = fma(a7_0, b0_2, acc7_2); acc7_3 = fma(a7_0, b0_3, acc7_3);
        let a7_1 = vec4<f32>(av7.y); acc7_0 = fma(a7_1, b1_0, acc7_0); acc7_1 = fma(a7_1, b1_1, acc7_1); acc7_2 = fma(a7_1, b1_2, acc7_2); acc7_3 = fma(a7_1, b1_3, acc7_3);
        let a7_2 = vec4<f32>(av7.z); acc7_0 = fma(a7_2, b2_0, acc7_0); acc7_1 = fma(a7_2, b2_1, acc7_1); acc7_2 = fma(a7_2, b2_2, acc7_2); acc7_3 = fma(a7_2, b2_3, acc7_3);
        let a7_3 = vec4<f32>(av7.w); acc7_0 = fma(a7_3, b3_0, acc7_0); acc7_1 = fma(a7_3, b3_1, acc7_1); acc7_2 = fma(a7_3, b3_2, acc7_2); acc7_3 = fma(a7_3, b3_3, acc7_3);
        let av8 = subgroupBroadcast(avl1, 0u);
        let a8_0 = vec4<f32>(av8.x); acc8_0 = fma(a8_0, b0_0, acc8_0); acc8_1 = fma(a8_0, b0_1, acc8_1); acc8_2 = fma(a8_0, b0_2, acc8_2); acc8_3 = fma(a8_0, b0_3, acc8_3);
        let a8_1 = vec4<f32>(av8.y); acc8_0 = fma(a8_1, b1_0, acc8_0); acc8_1 = fma(a8_1, b1_1, acc8_1); acc8_2 = fma(a8_1, b1_2, acc8_2); acc8_3 = fma(a8_1, b1_3, acc8_3);
        let a8_2 = vec4<f32>(av8.z); acc8_0 = fma(a8_2, b2_0, acc8_0); acc8_1 = fma(a8_2, b2_1, acc8_1); acc8_2 = fma(a8_2, b2_2, acc8_2); acc8_3 = fma(a8_2, b2_3, acc8_3);
        let a8_3 = vec4<f32>(av8.w); acc8_0 = fma(a8_3, b3_0, acc8_0); acc8_1 = fma(a8_3, b3_1, acc8_1); acc8_2 = fma(a8_3, b3_2, acc8_2); acc8_3 = fma(a8_3, b3_3, acc8_3);
        let av9 = subgroupBroadcast(avl1, 1u);
        let a9_0 = vec4<f32>(av9.x); acc9_0 = fma(a9_0, b0_0, acc9_0); acc9_1 = fma(a9_0, b0_1, acc9_1); acc9_2 = fma(a9_0, b0_2, acc9_2); acc9_3 = fma(a9_0, b0_3, acc9_3);
        let a9_1 = vec4<f32>(av9.y); acc9_0 = fma(a9_1, b1_0, acc9_0); acc9_1 = fma(a9_1, b1_1, acc9_1); acc9_2 = fma(a9_1, b1_2, acc9_2); acc9_3 = fma(a9_1, b1_3, acc9_3);
        let a9_2 = vec4<f32>(av9.z); acc9_0 = fma(a9_2, b2_0, acc9_0); acc9_1 = fma(a9_2, b2_1, acc9_1); acc9_2 = fma(a9_2, b2_2, acc9_2); acc9_3 = fma(a9_2, b2_3, acc9_3);
        let a9_3 = vec4<f32>(av9.w); acc9_0 = fma(a9_3, b3_0, acc9_0); acc9_1 = fma(a9_3, b3_1, acc9_1); acc9_2 = fma(a9_3, b3_2, acc9_2); acc9_3 = fma(a9_3, b3_3, acc9_3);
        let av10 = subgroupBroadcast(avl1, 2u);
        let a10_0 = vec4<f32>(av10.x); acc10_0 = fma(a10_0, b0_0, acc10_0); acc10_1 = fma(a10_0, b0_1, acc10_1); acc10_2 = fma(a10_0, b0_2, acc10_2); acc10_3 = fma(a10_0, b0_3, acc10_3);
        let a10_1 = vec4<f32>(av10.y); acc10_0 = fma(a10_1, b1_0, acc10_0); acc10_1 = fma(a10_1, b1_1, acc10_1); acc10_2 = fma(a10_1, b1_2, acc10_2); acc10_3 = fma(a10_1, b1_3, acc10_3);
        let a10_2 = vec4<f32>(av10.z); acc10_0 = fma(a10_2, b2_0, acc10_0); acc10_1 = fma(a10_2, b2_1, acc10_1); acc10_2 = fma(a10_2, b2_2, acc10_2); acc10_3 = fma(a10_2, b2_3, acc10_3);
        let a10_3 = vec4<f32>(av10.w); acc10_0 = fma(a10_3, b3_0, acc10_0); acc10_1 = fma(a10_3, b3_1, acc10_1); acc10_2 = fma(a10_3, b3_2, acc10_2); acc10_3 = fma(a10_3, b3_3, acc10_3);
        let av11 = subgroupBroadcast(avl1, 3u);
        let a11_0 = vec4<f32>(av11.x); acc11_0 = fma(a11_0, b0_0, acc11_0); acc11_1 = fma(a11_0, b0_1, acc11_1); acc11_2 = fma(a11_0, b0_2, acc11_2); acc11_3 = fma(a11_0, b0_3, acc11_3);
        let a11_1 = vec4<f32>(av11.y); acc11_0 = fma(a11_1, b1_0, acc11_0); acc11_1 = fma(a11_1, b1_1, acc11_1); acc11_2 = fma(a11_1, b1_2, acc11_2); acc11_3 = fma(a11_1, b1_3, acc11_3);
        let a11_2 = vec4<f32>(av11.z); acc11_0 = fma(a11_2, b2_0, acc11_0); acc11_1 = fma(a11_2, b2_1, acc11_1); acc11_2 = fma(a11_2, b2_2, acc11_2); acc11_3 = fma(a11_2, b2_3, acc11_3);
        let a11_3 = vec4<f32>(av11.w); acc11_0 = fma(a11_3, b3_0, acc11_0); acc11_1 = fma(a11_3, b3_1, acc11_1); acc11_2 = fma(a11_3, b3_2, acc11_2); acc11_3 = fma(a11_3, b3_3, acc11_3);
        let av12 = subgroupBroadcast(avl1, 4u);
        let a12_0 = vec4<f32>(av12.x); acc12_0 = fma(a12_0, b0_0, acc12_0); acc12_1 = fma(a12_0, b0_1, acc12_1); acc12_2 = fma(a12_0, b0_2, acc12_2); acc12_3 = fma(a12_0, b0_3, acc12_3);
        let a12_1 = vec4<f32>(av12.y); acc12_0 = fma(a12_1, b1_0, acc12_0); acc12_1 = fma(a12_1, b1_1, acc12_1); acc12_2 = fma(a12_1, b1_2, acc12_2); acc12_3 = fma(a12_1, b1_3, acc12_3);
        let a12_2 = vec4<f32>(av12.z); acc12_0 = fma(a12_2, b2_0, acc12_0); acc12_1 = fma(a12_2, b2_1, acc12_1); acc12_2 = fma(a12_2, b2_2, acc12_2); acc12_3 = fma(a12_2, b2_3, acc12_3);
        let a12_3 = vec4<f32>(av12.w); acc12_0 = fma(a12_3, b3_0, acc12_0); acc12_1 = fma(a12_3, b3_1, acc12_1); acc12_2 = fma(a12_3, b3_2, acc12_2); acc12_3 = fma(a12_3, b3_3, acc12_3);
        let av13 = subgroupBroadcast(avl1, 5u);
        let a13_0 = vec4<f32>(av13.x); acc13_0 = fma(a13_0, b0_0, acc13_0); acc13_1 = fma(a13_0, b0_1, acc13_1); acc13_2 = fma(a13_0, b0_2, acc13_2); acc13_3 = fma(a13_0, b0_3, acc13_3);
        let a13_1 = vec4<f32>(av13.y); acc13_0 = fma(a13_1, b1_0, acc13_0); acc13_1 = fma(a13_1, b1_1, acc13_1); acc13_2 = fma(a13_1, b1_2, acc13_2); acc13_3 = fma(a13_1, b1_3, acc13_3);
        let a13_2 = vec4<f32>(av13.z); acc13_0 = fma(a13_2, b2_0, acc13_0); acc13_1 = fma(a13_2, b2_1, acc13_1); acc13_2 = fma(a13_2, b2_2, acc13_2); acc13_3 = fma(a13_2, b2_3, acc13_3);
        let a13_3 = vec4<f32>(av13.w); acc13_0 = fma(a13_3, b3_0, acc13_0); acc13_1 = fma(a13_3, b3_1, acc13_1); acc13_2 = fma(a13_3, b3_2, acc13_2); acc13_3 = fma(a13_3, b3_3, acc13_3);
        let av14 = subgroupBroadcast(avl1, 6u);
        let a14_0 = vec4<f32>(av14.x); acc14_0 = fma(a14_0, b0_0, acc14_0); acc14_1 = fma(a14_0, b0_1, acc14_1); acc14_2 = fma(a14_0, b0_2, acc14_2); acc14_3 = fma(a14_0, b0_3, acc14_3);
        let a14_1 = vec4<f32>(av14.y); acc14_0 = fma(a14_1, b1_0, acc14_0); acc14_1 = fma(a14_1, b1_1, acc14_1); acc14_2 = fma(a14_1, b1_2, acc14_2); acc14_3 = fma(a14_1, b1_3, acc14_3);
        let a14_2 = vec4<f32>(av14.z); acc14_0 = fma(a14_2, b2_0, acc14_0); acc14_1 = fma(a14_2, b2_1, acc14_1); acc14_2 = fma(a14_2, b2_2, acc14_2); acc14_3 = fma(a14_2, b2_3, acc14_3);
        let a14_3 = vec4<f32>(av14.w); acc14_0 = fma(a14_3, b3_0, acc14_0); acc14_1 = fma(a14_3, b3_1, acc14_1); acc14_2 = fma(a14_3, b3_2, acc14_2); acc14_3 = fma(a14_3, b3_3, acc14_3);
        let av15 = subgroupBroadcast(avl1, 7u);
        let a15_0 = vec4<f32>(av15.x); acc15_0 = fma(a15_0, b0_0, acc15_0); acc15_1 = fma(a15_0, b0_1, acc15_1); acc15_2 = fma(a15_0, b0_2, acc15_2); acc15_3 = fma(a15_0, b0_3, acc15_3);
        let a15_1 = vec4<f32>(av15.y); acc15_0 = fma(a15_1, b1_0, acc15_0); acc15_1 = fma(a15_1, b1_1, acc15_1); acc15_2 = fma(a15_1, b1_2, acc15_2); acc15_3 = fma(a15_1, b1_3, acc15_3);
        let a15_2 = vec4<f32>(av15.z); acc15_0 = fma(a15_2, b2_0, acc15_0); acc15_1 = fma(a15_2, b2_1, acc15_1); acc15_2 = fma(a15_2, b2_2, acc15_2); acc15_3 = fma(a15_2, b2_3, acc15_3);
        let a15_3 = vec4<f32>(av15.w); acc15_0 = fma(a15_3, b3_0, acc15_0); acc15_1 = fma(a15_3, b3_1, acc15_1); acc15_2 = fma(a15_3, b3_2, acc15_2); acc15_3 = fma(a15_3, b3_3, acc15_3);
    }
    for (; k < p.k; k++) {
        let wrow0 = (k) * p.n;
        let b0_0 = load_w_cols(wrow0, cw0);
        let b0_1 = load_w_cols(wrow0, cw1);
        let b0_2 = load_w_cols(wrow0, cw2);
        let b0_3 = load_w_cols(wrow0, cw3);
        let a0_0 = vec4<f32>(a[ra0 + k]); acc0_0 = fma(a0_0, b0_0, acc0_0); acc0_1 = fma(a0_0, b0_1, acc0_1); acc0_2 = fma(a0_0, b0_2, acc0_2); acc0_3 = fma(a0_0, b0_3, acc0_3);
        let a1_0 = vec4<f32>(a[ra1 + k]); acc1_0 = fma(a1_0, b0_0, acc1_0); acc1_1 = fma(a1_0, b0_1, acc1_1); acc1_2 = fma(a1_0, b0_2, acc1_2); acc1_3 = fma(a1_0, b0_3, acc1_3);
        let a2_0 = vec4<f32>(a[ra2 + k]); acc2_0 = fma(a2_0, b0_0, acc2_0); acc2_1 = fma(a2_0, b0_1, acc2_1); acc2_2 = fma(a2_0, b0_2, acc2_2); acc2_3 = fma(a2_0, b0_3, acc2_3);
        let a3_0 = vec4<f32>(a[ra3 + k]); acc3_0 = fma(a3_0, b0_0, acc3_0); acc3_1 = fma(a3_0, b0_1, acc3_1); acc3_2 = fma(a3_0, b0_2, acc3_2); acc3_3 = fma(a3_0, b0_3, acc3_3);
        let a4_0 = vec4<f32>(a[ra4 + k]); acc4_0 = fma(a4_0, b0_0, acc4_0); acc4_1 = fma(a4_0, b0_1, acc4_1); acc4_2 = fma(a4_0, b0_2, acc4_2); acc4_3 = fma(a4_0, b0_3, acc4_3);
        let a5_0 = vec4<f32>(a[ra5 + k]); acc5_0 = fma(a5_0, b0_0, acc5_0); acc5_1 = fma(a5_0, b0_1, acc5_1); acc5_2 = fma(a5_0, b0_2, acc5_2); acc5_3 = fma(a5_0, b0_3, acc5_3);
        let a6_0 = vec4<f32>(a[ra6 + k]); acc6_0 = fma(a6_0, b0_0, acc6_0); acc6_1 = fma(a6_0, b0_1, acc6_1); acc6_2 = fma(a6_0, b0_2, acc6_2); acc6_3 = fma(a6_0, b0_3, acc6_3);
        let a7_0 = vec4<f32>(a[ra7 + k]); acc7_0 = fma(a7_0, b0_0, acc7_0); acc7_1 = fma(a7_0, b0_1, acc7_1); acc7_2 = fma(a7_0, b0_2, acc7_2); acc7_3 = fma(a7_0, b0_3, acc7_3);
        let a8_0 = vec4<f32>(a[ra8 + k]); acc8_0 = fma(a8_0, b0_0, acc8_0); acc8_1 = fma(a8_0, b0_1, acc8_1); acc8_2 = fma(a8_0, b0_2, acc8_2); acc8_3 = fma(a8_0, b0_3, acc8_3);
        let a9_0 = vec4<f32>(a[ra9 + k]); acc9_0 = fma(a9_0, b0_0, acc9_0); acc9_1 = fma(a9_0, b0_1, acc9_1); acc9_2 = fma(a9_0, b0_2, acc9_2); acc9_3 = fma(a9_0, b0_3, acc9_3);
        let a10_0 = vec4<f32>(a[ra10 + k]); acc10_0 = fma(a10_0, b0_0, acc10_0); acc10_1 = fma(a10_0, b0_1, acc10_1); acc10_2 = fma(a10_0, b0_2, acc10_2); acc10_3 = fma(a10_0, b0_3, acc10_3);
        let a11_0 = vec4<f32>(a[ra11 + k]); acc11_0 = fma(a11_0, b0_0, acc11_0); acc11_1 = fma(a11_0, b0_1, acc11_1); acc11_2 = fma(a11_0, b0_2, acc11_2); acc11_3 = fma(a11_0, b0_3, acc11_3);
        let a12_0 = vec4<f32>(a[ra12 + k]); acc12_0 = fma(a12_0, b0_0, acc12_0); acc12_1 = fma(a12_0, b0_1, acc12_1); acc12_2 = fma(a12_0, b0_2, acc12_2); acc12_3 = fma(a12_0, b0_3, acc12_3);
        let a13_0 = vec4<f32>(a[ra13 + k]); acc13_0 = fma(a13_0, b0_0, acc13_0); acc13_1 = fma(a13_0, b0_1, acc13_1); acc13_2 = fma(a13_0, b0_2, acc13_2); acc13_3 = fma(a13_0, b0_3, acc13_3);
        let a14_0 = vec4<f32>(a[ra14 + k]); acc14_0 = fma(a14_0, b0_0, acc14_0); acc14_1 = fma(a14_0, b0_1, acc14_1); acc14_2 = fma(a14_0, b0_2, acc14_2); acc14_3 = fma(a14_0, b0_3, acc14_3);
        let a15_0 = vec4<f32>(a[ra15 + k]); acc15_0 = fma(a15_0, b0_0, acc15_0); acc15_1 = fma(a15_0, b0_1, acc15_1); acc15_2 = fma(a15_0, b0_2, acc15_2); acc15_3 = fma(a15_0, b0_3, acc15_3);
    }
    // One epilogue loop with a data-dependent trip count, so the driver emits the epilogue once
    // instead of unrolling it for every accumulator (which made pipeline creation take seconds).
    var tile: array<vec4<f32>, 64>;
    tile[0u] = acc0_0;
    tile[1u] = acc0_1;
    tile[2u] = acc0_2;
    tile[3u] = acc0_3;
    tile[4u] = acc1_0;
    tile[5u] = acc1_1;
    tile[6u] = acc1_2;
    tile[7u] = acc1_3;
    tile[8u] = acc2_0;
    tile[9u] = acc2_1;
    tile[10u] = acc2_2;
    tile[11u] = acc2_3;
    tile[12u] = acc3_0;
    tile[13u] = acc3_1;
    tile[14u] = acc3_2;
    tile[15u] = acc3_3;
    tile[16u] = acc4_0;
    tile[17u] = acc4_1;
    tile[18u] = acc4_2;
    tile[19u] = acc4_3;
    tile[20u] = acc5_0;
    tile[21u] = acc5_1;
    tile[22u] = acc5_2;
    tile[23u] = acc5_3;
    tile[24u] = acc6_0;
    tile[25u] = acc6_1;
    tile[26u] = acc6_2;
    tile[27u] = acc6_3;
    tile[28u] = acc7_0;
    tile[29u] = acc7_1;
    tile[30u] = acc7_2;
    tile[31u] = acc7_3;
    tile[32u] = acc8_0;
    tile[33u] = acc8_1;
    tile[34u] = acc8_2;
    tile[35u] = acc8_3;
    tile[36u] = acc9_0;
    tile[37u] = acc9_1;
    tile[38u] = acc9_2;
    tile[39u] = acc9_3;
    tile[40u] = acc10_0;
    tile[41u] = acc10_1;
    tile[42u] = acc10_2;
    tile[43u] = acc10_3;
    tile[44u] = acc11_0;
    tile[45u] = acc11_1;
    tile[46u] = acc11_2;
    tile[47u] = acc11_3;
    tile[48u] = acc12_0;
    tile[49u] = acc12_1;
    tile[50u] = acc12_2;
    tile[51u] = acc12_3;
    tile[52u] = acc13_0;
    tile[53u] = acc13_1;
    tile[54u] = acc13_2;
    tile[55u] = acc13_3;
    tile[56u] = acc14_0;
    tile[57u] = acc14_1;
    tile[58u] = acc14_2;
    tile[59u] = acc14_3;
    tile[60u] = acc15_0;
    tile[61u] = acc15_1;
    tile[62u] = acc15_2;
    tile[63u] = acc15_3;
    let rows = min(CPU_ROWS, p.m - r0);
    for (var t = 0u; t < rows * CPU_VECS * 4u; t++) {
        let i = t / (CPU_VECS * 4u);
        let j = (t / 4u) % CPU_VECS;
        let c = c0 + j * 32u + (t % 4u);
        if (c < p.n) {
            epilogue(r0 + i, c, tile[i * CPU_VECS + j][t % 4u]);
        }
    }
}

// With W_VEC (N % 4 == 0) a lane's 4 columns are all in range or all past the end; the latter
// are clamped to the row's last 4 columns. Otherwise columns are clamped one by one.
fn clamp_col(c: u32) -> u32 {
    return select(c, min(c, p.n - 4u), W_VEC);
}

fn load_w_cols(row: u32, c: u32) -> vec4<f32> {
    if (W_VEC) {
        return load_w4(row + c);
    }
    let last = p.n - 1u;
    return vec4<f32>(load_w(row + min(c, last)), load_w(row + min(c + 1u, last)),
                     load_w(row + min(c + 2u, last)), load_w(row + min(c + 3u, last)));
}

// ---- end generated ----

// ---- the narrow kernel: N ≤ 16 output columns (hand-written) ---------------------------------
// The broadcast kernel above spreads a workgroup's lanes along the columns, so at N = 4 (the DPT
// head's last 1×1 conv) seven of its eight lanes compute clamped columns and each useful FMA pays
// for ~20 load instructions: 0.05 GFLOP/s. Here the lanes run along the rows: lane l owns rows
// r0 + l + 8i (i < 4) and all NV = N/4 column vectors of them. A k step (4 k) is one A vec4 per
// row (one load instruction serves the 8 lanes' rows) and 4·NV W vectors every lane shares.
// Needs A_VEC and W_VEC (K % 4 == 0, N % 4 == 0). As in the attention kernel, private arrays are
// indexed only by literals (helpers called with literal arguments), so they stay in registers.
const NARROW_ROWS: u32 = 32u;   // 8 lanes × 4 rows
override NV: u32 = 1u;          // N / 4, 1…4

var<private> nacc: array<vec4<f32>, 16>;   // [i*4 + j]: row i, columns 4j … 4j+3
var<private> nw: array<vec4<f32>, 16>;     // [kk*4 + j]: W row k+kk, columns 4j … 4j+3

fn narrow_w(kk: u32, j: u32, k: u32) {
    if (j < NV) {
        nw[kk * 4u + j] = load_w4((k + kk) * p.n + 4u * j);
    }
}

fn narrow_fma(i: u32, j: u32, a: vec4<f32>) {
    if (j < NV) {
        var acc = nacc[i * 4u + j];
        acc = fma(vec4<f32>(a.x), nw[0u * 4u + j], acc);
        acc = fma(vec4<f32>(a.y), nw[1u * 4u + j], acc);
        acc = fma(vec4<f32>(a.z), nw[2u * 4u + j], acc);
        nacc[i * 4u + j] = fma(vec4<f32>(a.w), nw[3u * 4u + j], acc);
    }
}

fn narrow_row(i: u32, a: vec4<f32>) {
    narrow_fma(i, 0u, a);
    narrow_fma(i, 1u, a);
    narrow_fma(i, 2u, a);
    narrow_fma(i, 3u, a);
}

fn narrow_store(i: u32, row: u32) {
    if (row >= p.m) {
        return;
    }
    for (var j = 0u; j < NV; j++) {
        var v = vec4<f32>(0.0);
        switch (j) {
            case 0u: { v = nacc[i * 4u + 0u]; }
            case 1u: { v = nacc[i * 4u + 1u]; }
            case 2u: { v = nacc[i * 4u + 2u]; }
            default: { v = nacc[i * 4u + 3u]; }
        }
        epilogue(row, 4u * j, v.x);
        epilogue(row, 4u * j + 1u, v.y);
        epilogue(row, 4u * j + 2u, v.z);
        epilogue(row, 4u * j + 3u, v.w);
    }
}

@compute @workgroup_size(8)
fn matmul_narrow(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                 @builtin(local_invocation_index) lane: u32) {
    let flat = flat_workgroup(wid, nwg);
    let r0 = flat * NARROW_ROWS + lane;
    if (flat * NARROW_ROWS >= p.m) {
        return;
    }
    // nacc starts at zero: private variables are zero-initialised per invocation.
    // Rows past the end read the last row (their results are never stored).
    let ra0 = p.off_a + min(r0, p.m - 1u) * p.k;
    let ra1 = p.off_a + min(r0 + 8u, p.m - 1u) * p.k;
    let ra2 = p.off_a + min(r0 + 16u, p.m - 1u) * p.k;
    let ra3 = p.off_a + min(r0 + 24u, p.m - 1u) * p.k;
    for (var k = 0u; k < p.k; k += 4u) {
        narrow_w(0u, 0u, k); narrow_w(0u, 1u, k); narrow_w(0u, 2u, k); narrow_w(0u, 3u, k);
        narrow_w(1u, 0u, k); narrow_w(1u, 1u, k); narrow_w(1u, 2u, k); narrow_w(1u, 3u, k);
        narrow_w(2u, 0u, k); narrow_w(2u, 1u, k); narrow_w(2u, 2u, k); narrow_w(2u, 3u, k);
        narrow_w(3u, 0u, k); narrow_w(3u, 1u, k); narrow_w(3u, 2u, k); narrow_w(3u, 3u, k);
        narrow_row(0u, load_a4(ra0 + k));
        narrow_row(1u, load_a4(ra1 + k));
        narrow_row(2u, load_a4(ra2 + k));
        narrow_row(3u, load_a4(ra3 + k));
    }
    narrow_store(0u, r0);
    narrow_store(1u, r0 + 8u);
    narrow_store(2u, r0 + 16u);
    narrow_store(3u, r0 + 24u);
}
