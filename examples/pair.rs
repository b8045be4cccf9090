//! Embedding the engine: load a DUSt3R-family model once, decode two images once, run the pair in
//! both orders and hand the predictions to the global aligner's input type.
//!
//! ```sh
//! cargo run --release --example pair -- tests/fixtures/dust3r_tiny_linear \
//!     tests/fixtures/dust3r_tiny_linear/imgA.png tests/fixtures/dust3r_tiny_linear/imgB.png
//! ```

use std::path::PathBuf;

use huprior3r::geometry::align::PairPrediction;
use huprior3r::{run_pair, DType, Device, DeviceOptions, Frame, LoadOptions, Network, PairOptions, View};

fn main() -> huprior3r::Result<()> {
    let args: Vec<PathBuf> = std::env::args_os().skip(1).map(PathBuf::from).collect();
    let [model, a, b] = args.as_slice() else {
        eprintln!("usage: pair MODEL IMG1 IMG2");
        std::process::exit(2);
    };
    let device = Device::new(&DeviceOptions::default())?;
    // Weights are uploaded once; the host copy is dropped after upload.
    let model = Network::load(
        &device,
        model,
        LoadOptions {
            dtype: DType::F32,
            keep_host: false,
        },
    )?;
    let opts = PairOptions::default();
    let size = opts.size_for(&model);
    // Each file is read and decoded once; the views serve every pair they are part of.
    let a = View {
        frame: Frame::open(a, size)?,
        prior: None,
    };
    let b = View {
        frame: Frame::open(b, size)?,
        prior: None,
    };
    // Both orders of the pair: the second and third runs reuse the compiled plan.
    for (k, (x, y)) in [(&a, &b), (&b, &a), (&a, &b)].into_iter().enumerate() {
        let r = run_pair(&model, [x, y], &opts)?;
        let out = &r.output;
        let (h, w) = (out.pts3d.shape[0], out.pts3d.shape[1]);
        let mid = &out.pts3d.data[3 * (h / 2 * w + w / 2)..][..3];
        let mean_conf = out.conf.data.iter().sum::<f32>() / out.conf.data.len() as f32;
        println!(
            "{w}×{h}: centre point {mid:?}, mean confidence {mean_conf:.3} (forward {:.0} ms)",
            r.timings.forward_ms
        );
        // What the global aligner takes, without copying by hand.
        let p: PairPrediction = r.into_prediction(k % 2, 1 - k % 2);
        assert_eq!(p.pts_i.len(), p.h * p.w);
    }
    Ok(())
}
