//! Embedding the engine: load a DUSt3R-family model once, reconstruct several image pairs.
//!
//! ```sh
//! cargo run --release --example pair -- tests/fixtures/dust3r_tiny_linear \
//!     tests/fixtures/dust3r_tiny_linear/imgA.png tests/fixtures/dust3r_tiny_linear/imgB.png
//! ```

use std::path::PathBuf;

use huprior3r::preprocess::load_image;
use huprior3r::{DType, Device, DeviceOptions};
use huprior3r_model::{Network, LoadOptions};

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
    let size = model.cfg.img_size.0;
    let (a, b) = (load_image(a, size)?, load_image(b, size)?);
    // Both orders of the pair: the second and third calls reuse the compiled plan.
    for (x, y) in [(&a, &b), (&b, &a), (&a, &b)] {
        let out = model.pair(&x.tensor, &y.tensor, false)?;
        let (h, w) = (out.pts3d.shape[0], out.pts3d.shape[1]);
        let mid = &out.pts3d.data[3 * (h / 2 * w + w / 2)..][..3];
        let mean_conf = out.conf.data.iter().sum::<f32>() / out.conf.data.len() as f32;
        println!("{w}×{h}: centre point {mid:?}, mean confidence {mean_conf:.3}");
    }
    Ok(())
}
