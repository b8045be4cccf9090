// elementwise.wgsl — per-element ops over flat f32 tensors.
//
// Bindings (group 0), the same for every entry point; an entry point ignores the inputs it lacks
// (the op binds input 0 there):
//   0 params  uniform Params
//   1 in0     array<f32>  first input
//   2 in1     array<f32>  second input
//   3 out     array<f32>
// Entry points:
//   unary          out = f(in0), f by override UNARY_OP (0 GELU exact erf, 1 sigmoid, 2 ReLU, 3 copy)
//   binary         out = in0 op in1, op by BINARY_OP (0 add, 1 mul); in1 has len_b elements and is
//                  repeated along the flat index (len_b == n, or the last dim to broadcast a row)
// Element i of binding X is at X[off_X + i]; `n` counts the elements of this launch.
// The model-specific elementwise kernels (gated fusion, DUSt3R post-processing) are
// model_elementwise.wgsl, registered by the model crate.

struct Params {
    n: u32,
    off0: u32,   // first input
    off1: u32,   // second input (binary b)
    off_out: u32,
    len_b: u32,  // binary: elements of b (== n, or the last dim when broadcasting)
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> in0: array<f32>;
@group(0) @binding(2) var<storage, read> in1: array<f32>;
@group(0) @binding(3) var<storage, read_write> out: array<f32>;

override UNARY_OP: u32 = 0u;
override BINARY_OP: u32 = 0u;
const WG: u32 = 256u;

fn index(wid: vec3<u32>, nwg: vec3<u32>, lid: u32) -> u32 {
    return flat_workgroup(wid, nwg) * WG + lid;
}

@compute @workgroup_size(256)
fn unary(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
         @builtin(local_invocation_index) lid: u32) {
    let i = index(wid, nwg, lid);
    if (i >= p.n) {
        return;
    }
    let x = in0[p.off0 + i];
    var y: f32;
    switch UNARY_OP {
        case 0u: { y = gelu_f32(x); }
        case 1u: { y = sigmoid_f32(x); }
        case 2u: { y = max(x, 0.0); }
        default: { y = x; }
    }
    out[p.off_out + i] = y;
}

@compute @workgroup_size(256)
fn binary(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
          @builtin(local_invocation_index) lid: u32) {
    let i = index(wid, nwg, lid);
    if (i >= p.n) {
        return;
    }
    let a = in0[p.off0 + i];
    let b = in1[p.off1 + (i % p.len_b)];
    var y: f32;
    switch BINARY_OP {
        case 1u: { y = a * b; }
        default: { y = a + b; }
    }
    out[p.off_out + i] = y;
}
