// conv2d_common.wgsl — what the conv2d kernels share: the Params block, the bias and output
// bindings and store(). Prepended (after common.wgsl) to conv2d.wgsl and conv2d_texture.wgsl; each
// declares how it reads the input map and the weight. Bindings (group 0):
//   0 params   uniform Params (fields: see conv2d.wgsl)
//   3 bias     array<f32>  [Cout]  (read only when flags & 1; input 0 bound as a dummy otherwise)
//   4 out      array<f32>  output pixels [pix0, pix0 + npix) of the flat pixel index q = oy·Wo + ox,
//                          channels-last: element (q, co) at off_o + (q − pix0)·Cout + co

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
@group(0) @binding(3) var<storage, read> bias: array<f32>;
@group(0) @binding(4) var<storage, read_write> out: array<f32>;

fn store(q_local: u32, co: u32, acc: f32) {
    var v = acc;
    if ((p.flags & 1u) != 0u) {
        v += bias[co];
    }
    out[p.off_o + q_local * p.cout + co] = v;
}

