// model_elementwise.wgsl — the model-specific per-element kernels of DUSt3R / HuPrior3R,
// registered by the model crate (huprior3r_model::kernels), compiled with common.wgsl prepended.
//
// Bindings (group 0), the same for both entry points (the op binds input 0 for inputs it lacks):
//   0 params  uniform Params
//   1 in0     array<f32>  first input
//   2 in1     array<f32>  second input (gated fusion: the gate logits)
//   3 in2     array<f32>  third input (gated fusion: b)
//   4 out     array<f32>
// Entry points:
//   gated_fusion   out = in0 + sigmoid(in1) ⊙ in2   (HuPrior3R's FFM)
//   dust3r_post    in0 [P,4] = (x,y,z,c) → out [P,4] = (v/max(‖v‖,1e-8)·expm1(‖v‖), 1 + exp(c))
// Element i of binding X is at X[off_X + i]; `n` counts the elements (post: pixels) of this launch.

struct Params {
    n: u32,
    off0: u32,   // first input
    off1: u32,   // second input (gated g)
    off2: u32,   // third input (gated b)
    off_out: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> in0: array<f32>;
@group(0) @binding(2) var<storage, read> in1: array<f32>;
@group(0) @binding(3) var<storage, read> in2: array<f32>;
@group(0) @binding(4) var<storage, read_write> out: array<f32>;

const WG: u32 = 256u;

fn index(wid: vec3<u32>, nwg: vec3<u32>, lid: u32) -> u32 {
    return flat_workgroup(wid, nwg) * WG + lid;
}

@compute @workgroup_size(256)
fn gated_fusion(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                @builtin(local_invocation_index) lid: u32) {
    let i = index(wid, nwg, lid);
    if (i >= p.n) {
        return;
    }
    out[p.off_out + i] = in0[p.off0 + i] + sigmoid_f32(in1[p.off1 + i]) * in2[p.off2 + i];
}

@compute @workgroup_size(256)
fn dust3r_post(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
               @builtin(local_invocation_index) lid: u32) {
    let i = index(wid, nwg, lid);
    if (i >= p.n) {
        return;
    }
    let s = p.off0 + 4u * i;
    let v = vec3<f32>(in0[s], in0[s + 1u], in0[s + 2u]);
    let d = length(v);
    let scale = expm1_f32(d) / max(d, 1e-8);
    let o = p.off_out + 4u * i;
    out[o] = v.x * scale;
    out[o + 1u] = v.y * scale;
    out[o + 2u] = v.z * scale;
    out[o + 3u] = 1.0 + exp(in0[s + 3u]);
}
