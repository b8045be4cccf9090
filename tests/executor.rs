//! Executor and planner behaviour: buffer reuse changes nothing, the split planner handles tensors
//! over the binding limit, bad inputs and impossible graphs give one clear error.

mod common;
use common::{test_device, test_device_options};

use huprior3r_core::Rng;
use huprior3r_engine::ops::cases::{compare, Tol};
use huprior3r_engine::ops::matmul::Epilogue;
use huprior3r_engine::{DType, Device, DeviceOptions, Error, ExecOptions, Executable, Graph, HostTensor, TensorId};
use huprior3r_model::kernels::ModelKernels;

/// A small MLP block: LN-free residual MLP chain with several intermediates of different sizes,
/// so reuse has something to share.
fn mlp_graph(rng: &mut Rng, n: usize, c: usize, hidden: usize, dt: DType) -> (Graph, HostTensor) {
    let mut g = Graph::new();
    let x = g.input("x", &[n, c]).unwrap();
    let mut h: TensorId = x;
    for l in 0..3 {
        let w1 = g
            .weight(&format!("l{l}.fc1.w"), &rng.tensor(&[c, hidden], -0.2, 0.2), dt)
            .unwrap();
        let b1 = g
            .weight(&format!("l{l}.fc1.b"), &rng.tensor(&[hidden], -0.1, 0.1), DType::F32)
            .unwrap();
        let w2 = g
            .weight(&format!("l{l}.fc2.w"), &rng.tensor(&[hidden, c], -0.2, 0.2), dt)
            .unwrap();
        let b2 = g
            .weight(&format!("l{l}.fc2.b"), &rng.tensor(&[c], -0.1, 0.1), DType::F32)
            .unwrap();
        let a = g.linear_gelu(&format!("l{l}.fc1"), h, w1, Some(b1)).unwrap();
        let s = g.sigmoid(&format!("l{l}.gate"), a).unwrap();
        let m = g.mul(&format!("l{l}.gated"), a, s).unwrap();
        h = g.linear_residual(&format!("l{l}.fc2"), m, w2, Some(b2), h).unwrap();
    }
    g.output("y", h).unwrap();
    let input = rng.tensor(&[n, c], -1.0, 1.0);
    (g, input)
}

#[test]
fn reuse_on_and_off_give_identical_bits() {
    let (_l, dev) = test_device();
    let mut rng = Rng::new(7);
    let (g, x) = mlp_graph(&mut rng, 37, 24, 70, DType::F32);
    let on = Executable::compile(&dev, &g, &ExecOptions::default()).unwrap();
    let off = Executable::compile(
        &dev,
        &g,
        &ExecOptions {
            reuse: false,
            ..ExecOptions::default()
        },
    )
    .unwrap();
    assert!(
        on.plan().pool_bytes < off.plan().pool_bytes,
        "reuse should shrink the pool: {} vs {}",
        on.plan().pool_bytes,
        off.plan().pool_bytes
    );
    let a = on.run(&[("x", &x)]).unwrap();
    let b = off.run(&[("x", &x)]).unwrap();
    let (ya, yb) = (a.get("y").unwrap(), b.get("y").unwrap());
    assert_eq!(
        ya.data.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
        yb.data.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
    );
    // And both are right.
    let want = g.run_reference(&[("x", &x)]).unwrap();
    compare("mlp", ya, &want[0].1).check(Tol::F32).unwrap();
}

#[test]
fn a_planned_graph_replays_and_is_deterministic() {
    let (_l, dev) = test_device();
    let mut rng = Rng::new(8);
    let (g, x1) = mlp_graph(&mut rng, 20, 16, 40, DType::F16);
    let x2 = rng.tensor(&[20, 16], -1.0, 1.0);
    let exe = Executable::compile(&dev, &g, &ExecOptions::default()).unwrap();
    let r1 = exe.run(&[("x", &x1)]).unwrap().get("y").unwrap().clone();
    let r2 = exe.run(&[("x", &x2)]).unwrap().get("y").unwrap().clone();
    let r1b = exe.run(&[("x", &x1)]).unwrap().get("y").unwrap().clone();
    assert_eq!(r1, r1b, "same input, same bits");
    assert_ne!(r1, r2);
    for (x, r) in [(&x1, &r1), (&x2, &r2)] {
        let want = g.run_reference(&[("x", x)]).unwrap();
        compare("replay", r, &want[0].1).check(Tol::F16).unwrap();
    }
}

#[test]
fn tensors_over_the_binding_limit_are_split_into_row_chunks() {
    // Plan as if bindings could hold only 4 KiB: every activation below is larger.
    let dev = Device::new(&DeviceOptions {
        binding_limit: Some(4096),
        ..test_device_options()
    })
    .unwrap();
    let mut rng = Rng::new(9);
    let (n, c, hidden) = (53, 24, 40); // x: 5088 B, hidden: 8480 B, weights ≤ 3840 B
    let mut g = Graph::new();
    let x = g.input("x", &[n, c]).unwrap();
    let w1 = g
        .weight("w1", &rng.tensor(&[c, hidden], -0.3, 0.3), DType::F32)
        .unwrap();
    let b1 = g.weight("b1", &rng.tensor(&[hidden], -0.1, 0.1), DType::F32).unwrap();
    let w2 = g
        .weight("w2", &rng.tensor(&[hidden, c], -0.3, 0.3), DType::F16)
        .unwrap();
    let h = g.linear_gelu("fc1", x, w1, Some(b1)).unwrap();
    let s = g.sigmoid("sig", h).unwrap();
    let y = g
        .matmul_ext("fc2", s, w2, None, Some(x), Epilogue::default(), None)
        .unwrap();
    let post_in = g.input("p", &[300, 4]).unwrap(); // 4800 B
    let post = g.dust3r_post("post", post_in).unwrap();
    g.output("y", y).unwrap();
    g.output("post", post).unwrap();
    let exe = Executable::compile(
        &dev,
        &g,
        &ExecOptions {
            guard_bytes: 256,
            ..ExecOptions::default()
        },
    )
    .unwrap();
    assert!(
        exe.launch_count() > g.nodes().len(),
        "expected chunked launches, got {}",
        exe.launch_count()
    );
    for st in &exe.plan().steps {
        for (_, ws) in &st.chunks {
            assert!(ws.iter().all(|w| w.size <= 4096), "a window exceeds the limit: {ws:?}");
        }
    }
    let xv = rng.tensor(&[n, c], -1.0, 1.0);
    let pv = rng.tensor(&[300, 4], -2.0, 2.0);
    let got = exe.run(&[("x", &xv), ("p", &pv)]).unwrap();
    exe.check_guards().unwrap();
    let want = g.run_reference(&[("x", &xv), ("p", &pv)]).unwrap();
    compare("split y", got.get("y").unwrap(), &want[0].1)
        .check(Tol::F32)
        .unwrap();
    compare("split post", got.get("post").unwrap(), &want[1].1)
        .check(Tol::F32)
        .unwrap();
}

#[test]
fn a_weight_over_the_binding_limit_is_a_clear_error() {
    let dev = Device::new(&DeviceOptions {
        binding_limit: Some(1024),
        ..test_device_options()
    })
    .unwrap();
    let mut g = Graph::new();
    let x = g.input("x", &[4, 64]).unwrap();
    let w = g
        .weight("big.weight", &HostTensor::zeros(&[64, 64]), DType::F32)
        .unwrap();
    let y = g.linear("fc", x, w, None).unwrap();
    g.output("y", y).unwrap();
    let e = Executable::compile(&dev, &g, &ExecOptions::default())
        .err()
        .expect("must fail")
        .to_string();
    assert!(
        e.contains("fc") && e.contains("big.weight") && e.contains("binding limit"),
        "{e}"
    );
}

#[test]
fn shape_errors_name_the_op_the_node_and_both_shapes() {
    let mut g = Graph::new();
    let x = g.input("x", &[5, 7]).unwrap();
    let w = g.weight("w", &HostTensor::zeros(&[8, 3]), DType::F32).unwrap();
    let e = g.linear("enc.fc1", x, w, None).unwrap_err();
    assert!(matches!(e, Error::Shape { .. }));
    let s = e.to_string();
    assert!(
        s.contains("matmul") && s.contains("enc.fc1") && s.contains("[5, 7]") && s.contains("[8, 3]"),
        "{s}"
    );
    let b = g.input("b", &[5, 6]).unwrap();
    let s = g.add("sum", x, b).unwrap_err().to_string();
    assert!(
        s.contains("add") && s.contains("sum") && s.contains("[5, 7]") && s.contains("[5, 6]"),
        "{s}"
    );
}

#[test]
fn bad_run_inputs_are_rejected_by_name() {
    let (_l, dev) = test_device();
    let mut g = Graph::new();
    let x = g.input("x", &[3, 4]).unwrap();
    let y = g.relu("r", x).unwrap();
    g.output("y", y).unwrap();
    let exe = Executable::compile(&dev, &g, &ExecOptions::default()).unwrap();
    let wrong = HostTensor::zeros(&[4, 3]);
    let e = exe.run(&[("x", &wrong)]).unwrap_err().to_string();
    assert!(e.contains("`x`") && e.contains("[4, 3]") && e.contains("[3, 4]"), "{e}");
    let e = exe.run(&[]).unwrap_err().to_string();
    assert!(e.contains("`x`") && e.contains("not given"), "{e}");
    let mut nan = HostTensor::zeros(&[3, 4]);
    nan.data[5] = f32::NAN;
    let e = exe.run(&[("x", &nan)]).unwrap_err().to_string();
    assert!(e.contains("`x`") && e.contains("element 5"), "{e}");
    let ok = HostTensor::zeros(&[3, 4]);
    let e = exe.run(&[("x", &ok), ("zz", &ok)]).unwrap_err().to_string();
    assert!(e.contains("zz"), "{e}");
}

#[test]
fn an_unknown_adapter_name_lists_the_available_ones() {
    let e = Device::new(&DeviceOptions {
        adapter: Some("no-such-gpu-xyz".into()),
        ..DeviceOptions::default()
    })
    .err()
    .expect("must fail")
    .to_string();
    assert!(
        e.contains("no-such-gpu-xyz") && e.contains("available") && e.contains("mesa-vulkan-drivers"),
        "{e}"
    );
}

#[test]
fn profile_reports_every_node() {
    let (_l, dev) = test_device();
    let mut rng = Rng::new(3);
    let (g, x) = mlp_graph(&mut rng, 16, 16, 32, DType::F32);
    let exe = Executable::compile(&dev, &g, &ExecOptions::default()).unwrap();
    let p = exe.profile(&[("x", &x)]).unwrap();
    assert_eq!(p.nodes.len(), g.nodes().len());
    assert!(p.total_ns() > 0.0);
    let table = p.table_by_op();
    assert!(table.contains("matmul") && table.contains("sigmoid"), "{table}");
    let trace: serde_json::Value = serde_json::from_str(&p.chrome_trace()).unwrap();
    assert_eq!(trace["traceEvents"].as_array().unwrap().len(), g.nodes().len());
}

#[test]
fn reshapes_are_free_views_and_keep_their_storage_alive() {
    let (_l, dev) = test_device();
    let mut rng = Rng::new(11);
    let mut g = Graph::new();
    let x = g.input("x", &[6, 8]).unwrap();
    let a = g.relu("a", x).unwrap();
    let m = g.reshape("as_map", a, &[2, 3, 8]).unwrap();
    let up = g.upsample2x_bilinear("up", m, true).unwrap(); // reads the view
    let s = g.sigmoid("s", a).unwrap(); // a is still live after the view's consumer
    let t = g.reshape("tokens", up, &[24, 8]).unwrap();
    g.output("up", t).unwrap();
    g.output("s", s).unwrap();
    let exe = Executable::compile(&dev, &g, &ExecOptions::default()).unwrap();
    assert_eq!(exe.launch_count(), 3, "reshapes must not launch anything");
    let xv = rng.tensor(&[6, 8], -1.0, 1.0);
    let got = exe.run(&[("x", &xv)]).unwrap();
    let want = g.run_reference(&[("x", &xv)]).unwrap();
    assert_eq!(got.get("up").unwrap().shape, vec![24, 8]);
    compare("up", got.get("up").unwrap(), &want[0].1)
        .check(Tol::F32)
        .unwrap();
    compare("s", got.get("s").unwrap(), &want[1].1).check(Tol::F32).unwrap();
    let e = g.reshape("bad", x, &[7, 7]).unwrap_err().to_string();
    assert!(
        e.contains("reshape") && e.contains("[6, 8]") && e.contains("[7, 7]"),
        "{e}"
    );
}
