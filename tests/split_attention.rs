//! Query-row splitting of attention and RoPE under a forced small storage-binding limit: the
//! planner windows q, qpos and the output (keys, values and key positions stay whole) and the
//! split run must give the CPU reference answer. The fused-qkv attention cannot be split (its
//! keys and values live in the same rows as its queries, so qkv is bound whole and is 3× the
//! output): there the planner must refuse with a device-limit error, not compute garbage.

mod common;
use common::test_device_options;

use huprior3r_core::Rng;
use huprior3r_engine::ops::cases::{compare, Tol};
use huprior3r_engine::ops::rope::{grid_positions, ROPE_BASE};
use huprior3r_engine::{Device, DeviceOptions, Error, ExecOptions, Executable, Graph, HostTensor, Tuning};

const LIMIT: u64 = 8192;

fn devices() -> (Device, Device) {
    let small = Device::new(&DeviceOptions {
        binding_limit: Some(LIMIT),
        ..test_device_options()
    })
    .expect("device with a small binding limit");
    let normal = Device::new(&test_device_options()).expect("device");
    (small, normal)
}

fn positions(n: usize, w: usize) -> HostTensor {
    let full = grid_positions(n.div_ceil(w), w);
    HostTensor::new(&[n, 2], full.data[..2 * n].to_vec()).unwrap()
}

/// Runs `g` on both devices, checks the small-limit run splits and matches the reference.
fn check_split(name: &str, g: &Graph, ins: &[(String, HostTensor)], small: &Device, normal: &Device) {
    let ins: Vec<(&str, &HostTensor)> = ins.iter().map(|(n, t)| (n.as_str(), t)).collect();
    let want = g.run_reference(&ins).unwrap();
    let opts = ExecOptions::default();
    let whole = Executable::compile(normal, g, &opts).unwrap();
    let split = Executable::compile(small, g, &opts).unwrap();
    assert!(
        split.launch_count() > whole.launch_count(),
        "{name}: expected a split, got {} launches (unsplit {})",
        split.launch_count(),
        whole.launch_count()
    );
    let got = split.run(&ins).unwrap();
    let r = compare(name, got.get("out").unwrap(), &want[0].1);
    println!(
        "{name}: {} launches (unsplit {}), nmse {:.2e}, max_rel {:.2e}",
        split.launch_count(),
        whole.launch_count(),
        r.nmse,
        r.max_rel()
    );
    r.check(Tol::F32).unwrap();
}

#[test]
fn attention_query_rows_split() {
    let (small, normal) = devices();
    println!("storage offset alignment {}", small.storage_alignment());
    // Cross-attention with many queries and few keys: q [296, 36] = 42 KB > 8 KB, k/v 2.9 KB. The
    // chunks are 37 rows, so odd chunks start off the storage alignment in qpos (8-byte rows) and,
    // where the alignment is 256, in q and the output (144-byte rows).
    let (nq, nk, heads, dh) = (296, 20, 3, 12);
    let c = heads * dh;
    for tuning in [Tuning::Lavapipe, Tuning::Gpu] {
        for rope in [false, true] {
            let mut g = Graph::new();
            let mut rng = Rng::new(7);
            let mut ins = Vec::new();
            let mut input = |g: &mut Graph, name: &str, t: HostTensor| {
                let id = g.input(name, &t.shape).unwrap();
                ins.push((name.to_string(), t));
                id
            };
            let q = input(&mut g, "q", rng.tensor(&[nq, c], -2.0, 2.0));
            let k = input(&mut g, "k", rng.tensor(&[nk, c], -2.0, 2.0));
            let v = input(&mut g, "v", rng.tensor(&[nk, c], -1.0, 1.0));
            let r = if rope {
                let qp = input(&mut g, "qpos", positions(nq, 17));
                let kp = input(&mut g, "kpos", positions(nk, 5));
                Some((qp, kp, ROPE_BASE))
            } else {
                None
            };
            let y = g
                .attention_ext("attn", q, k, v, heads, 0.25, r, Some(tuning), true)
                .unwrap();
            g.output("out", y).unwrap();
            let name = format!("attention/{}/rope={rope}", tuning.name());
            check_split(&name, &g, &ins, &small, &normal);
        }
    }
}

#[test]
fn rope_rows_split() {
    let (small, normal) = devices();
    let (n, heads, dh) = (157, 3, 24);
    let mut g = Graph::new();
    let mut rng = Rng::new(3);
    let xt = rng.tensor(&[n, heads * dh], -1.0, 1.0);
    let x = g.input("x", &xt.shape).unwrap();
    let p = g.input("pos", &[n, 2]).unwrap();
    let y = g.rope2d("rope", x, p, heads, ROPE_BASE).unwrap();
    g.output("out", y).unwrap();
    let ins = vec![("x".to_string(), xt), ("pos".to_string(), positions(n, 13))];
    check_split("rope", &g, &ins, &small, &normal);
}

#[test]
fn fused_qkv_attention_over_the_limit_is_refused() {
    let (small, _) = devices();
    // out [64, 64] = 16 KB > 8 KB, and qkv [64, 192] must be bound whole: no split can work.
    let mut g = Graph::new();
    let qkv = g.input("qkv", &[64, 192]).unwrap();
    let y = g.attention_qkv("attn", qkv, 4, 0.25, None).unwrap();
    g.output("out", y).unwrap();
    match Executable::compile(&small, &g, &ExecOptions::default()) {
        Err(Error::DeviceLimit(msg)) => {
            assert!(msg.contains("qkv") && msg.contains(&LIMIT.to_string()), "{msg}")
        }
        Err(e) => panic!("expected a device-limit error, got {e}"),
        Ok(_) => panic!("expected a device-limit error, the graph compiled"),
    }
}
