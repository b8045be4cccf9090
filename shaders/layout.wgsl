// layout.wgsl — data movement: pixel shuffle (DUSt3R linear head, docs/model.md §7.1), channel
// concat and slice, 2-D crop, and 2-D paste with an optional mask (docs/model.md §13 paste-back).
// One invocation per output element; `n` output elements per launch, element i of this launch
// at out[off_o + i] (the launch's first output row is global row `row0`).
//
// Bindings (group 0), the same for every entry point (an entry point that lacks an input gets
// input 0 bound again there):
//   0 params  uniform Params
//   1 in0     array<f32>  first input, from element off0 (global row in_row0 of it)
//   2 in1     array<f32>  second input, from element off1 (global row in_row1)
//   3 in2     array<f32>  third input, from element off2 (global row in_row2)
//   4 out     array<f32>  output, from element off_o
//
// Entry points and what they read (row-major, channels last):
//   pixel_shuffle   in0 tokens [h·w, C·p²] (w = w0, row length ca = C·p²) → out [h·p, w·p, C]
//                   (wo = w·p, c = C): out[p·y + i, p·x + j, ch] = in0[y·w + x, ch·p² + i·p + j]
//   concat_channels in0 [R, ca], in1 [R, cb] → out [R, c = ca + cb] (R = all leading indices)
//   slice_channels  in0 [R, ca] → out [R, c]: out[r, ch] = in0[r, c0 + ch]
//   crop2d          in0 map [H, w0, c] → out [Ho, wo, c]: out[y, x, ch] = in0[y0 + y, x0 + x, ch]
//   paste2d         in0 base [H, wo, c], in1 patch [h1, w1, c], in2 mask [h1, w1] (flags & 1) →
//                   out [H, wo, c] = base, except inside the box rows y0..y0+h1, cols x0..x0+w1
//                   (where the mask, if any, is > 0.5): patch[y − y0, x − x0, ch]

struct Params {
    n: u32,        // output elements of this launch
    off0: u32,
    off1: u32,
    off2: u32,
    off_o: u32,
    c: u32,        // output channels (last dimension)
    wo: u32,       // output width (maps)
    ca: u32,       // row length of in0 (channels; pixel shuffle: C·p²)
    cb: u32,       // channels of in1 (concat)
    c0: u32,       // first channel (slice)
    p: u32,        // patch size (pixel shuffle)
    w0: u32,       // width of in0 (pixel shuffle: token grid width; crop: input width)
    w1: u32,       // patch width (paste)
    h1: u32,       // patch height (paste)
    y0: u32,       // box origin: crop in the input, paste in the output
    x0: u32,
    row0: u32,     // global first output row of this launch
    in_row0: u32,  // global first row of each input's bound window
    in_row1: u32,
    in_row2: u32,
    flags: u32,    // paste: 1 = masked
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
fn pixel_shuffle(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                 @builtin(local_invocation_index) lid: u32) {
    let e = index(wid, nwg, lid);
    if (e >= p.n) {
        return;
    }
    let row_len = p.wo * p.c;
    let yo = p.row0 + e / row_len;
    let rem = e % row_len;
    let xo = rem / p.c;
    let ch = rem % p.c;
    let tok = (yo / p.p) * p.w0 + xo / p.p;
    let k = (ch * p.p + yo % p.p) * p.p + xo % p.p;
    out[p.off_o + e] = in0[p.off0 + (tok - p.in_row0) * p.ca + k];
}

@compute @workgroup_size(256)
fn concat_channels(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                   @builtin(local_invocation_index) lid: u32) {
    let e = index(wid, nwg, lid);
    if (e >= p.n) {
        return;
    }
    let r = e / p.c;
    let ch = e % p.c;
    var v: f32;
    if (ch < p.ca) {
        v = in0[p.off0 + r * p.ca + ch];
    } else {
        v = in1[p.off1 + r * p.cb + (ch - p.ca)];
    }
    out[p.off_o + e] = v;
}

@compute @workgroup_size(256)
fn slice_channels(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                  @builtin(local_invocation_index) lid: u32) {
    let e = index(wid, nwg, lid);
    if (e >= p.n) {
        return;
    }
    let r = e / p.c;
    let ch = e % p.c;
    out[p.off_o + e] = in0[p.off0 + r * p.ca + p.c0 + ch];
}

@compute @workgroup_size(256)
fn crop2d(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
          @builtin(local_invocation_index) lid: u32) {
    let e = index(wid, nwg, lid);
    if (e >= p.n) {
        return;
    }
    // A cropped row is one contiguous run of wo·c elements of an input row.
    let row_len = p.wo * p.c;
    let yi = p.row0 + e / row_len + p.y0;
    let rem = e % row_len;
    out[p.off_o + e] = in0[p.off0 + ((yi - p.in_row0) * p.w0 + p.x0) * p.c + rem];
}

@compute @workgroup_size(256)
fn paste2d(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
           @builtin(local_invocation_index) lid: u32) {
    let e = index(wid, nwg, lid);
    if (e >= p.n) {
        return;
    }
    let row_len = p.wo * p.c;
    let yo = p.row0 + e / row_len;
    let rem = e % row_len;
    let xo = rem / p.c;
    let ch = rem % p.c;
    var v = in0[p.off0 + e];
    if (yo >= p.y0 && yo < p.y0 + p.h1 && xo >= p.x0 && xo < p.x0 + p.w1) {
        let py = yo - p.y0;
        let px = xo - p.x0;
        var take = true;
        if ((p.flags & 1u) != 0u) {
            take = in2[p.off2 + (py - p.in_row2) * p.w1 + px] > 0.5;
        }
        if (take) {
            v = in1[p.off1 + ((py - p.in_row1) * p.w1 + px) * p.c + ch];
        }
    }
    out[p.off_o + e] = v;
}
