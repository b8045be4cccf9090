// layer_norm_common.wgsl — LayerNorm over the last dimension (docs/model.md §5, §15.3):
//   out[r, c] = (x[r, c] − mean_r) / sqrt(var_r + eps) · weight[c] + bias[c]
// with the biased variance, statistics in f32. The rows are every leading index of the tensor
// ([N, C] tokens or an [H, W, C] map seen as [H·W, C]).
//
// This part (Params and binding 0) is shared by layer_norm.wgsl (storage buffers, both tunings)
// and layer_norm_texture.wgsl (x, weight and bias through textures, lavapipe).
// Bindings (group 0):
//   0 params   uniform Params
//   1 x        [R, C] row-major, element (r, c) at off_x + r*C + c
//   2 weight   [C] gamma
//   3 bias     [C] beta, same storage type as weight
//   4 out      array<f32>  [R, C] at off_o + r*C + c
//
// Accuracy for rows with a large mean: a provisional mean m0 (pass 1), then the sums of d = x − m0
// and d² (pass 2), which gives the exact correction dm = Σd/C and var = Σd²/C − dm² with no
// cancellation; the output uses (x − m0) − dm. Partial sums are kept in several accumulators.
//
// Entry points: layer_norm_lavapipe and layer_norm_gpu (layer_norm.wgsl), layer_norm_texture
// (layer_norm_texture.wgsl).

struct Params {
    rows: u32,
    c: u32,
    off_x: u32,
    off_o: u32,
    eps: f32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
