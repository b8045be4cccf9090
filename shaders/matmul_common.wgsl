// matmul_common.wgsl — what every matmul kernel shares: the Params block, the bias / residual /
// output bindings and the epilogue. Prepended (after common.wgsl) to matmul.wgsl (the GPU tuning
// and, with matmul_lavapipe.wgsl, the lavapipe storage-buffer kernel) and to matmul_texture.wgsl
// (the lavapipe texture kernels); each of those declares how it reads A and W.
//
// Bindings (group 0):
//   0 params   uniform Params
//   3 bias     array<f32>  [N]            (read only when flags & 1)
//   4 res      array<f32>  residual [M,N] at off_r + m*N + n (read only when flags & 4)
//   5 out      array<f32>  [M, N] at off_o + m*N + n
// Epilogue: v = acc (+ bias) ; v = gelu(v) if flags & 2 ; v += res if flags & 4.
//   Linear+residual is also the ZeroConv add of Align3R/HuPrior3R (a per-token linear accumulated
//   into an existing tensor).

struct Params {
    m: u32,
    k: u32,
    n: u32,
    off_a: u32,
    off_r: u32,
    off_o: u32,
    flags: u32,
    _pad: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(3) var<storage, read> bias: array<f32>;
@group(0) @binding(4) var<storage, read> res: array<f32>;
@group(0) @binding(5) var<storage, read_write> out: array<f32>;
fn epilogue(row: u32, col: u32, acc: f32) {
    var v = acc;
    if ((p.flags & 1u) != 0u) {
        v += bias[col];
    }
    if ((p.flags & 2u) != 0u) {
        v = gelu_f32(v);
    }
    if ((p.flags & 4u) != 0u) {
        v += res[p.off_r + row * p.n + col];
    }
    out[p.off_o + row * p.n + col] = v;
}

