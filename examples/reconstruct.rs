//! A reconstruction from the library: frames → pairwise predictions → global alignment, with the
//! structured result (depths, confidences, poses, intrinsics, point clouds, timings, files) printed
//! instead of the CLI's one-line summary.
//!
//! ```sh
//! cargo run --release --example reconstruct                      # the two bundled frames
//! cargo run --release --example reconstruct -- MODEL FRAMES_DIR OUT
//! ```

use std::path::{Path, PathBuf};

use huprior3r::{reconstruct, Device, DeviceOptions, LoadOptions, Network, ReconstructOptions};

fn main() -> huprior3r::Result<()> {
    let args: Vec<PathBuf> = std::env::args_os().skip(1).map(PathBuf::from).collect();
    let fixture = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/dust3r_tiny_linear");
    let (model, opts) = match args.as_slice() {
        [] => {
            let out = std::env::temp_dir().join(format!("huprior3r-example-reconstruct-{}", std::process::id()));
            let mut o = ReconstructOptions::new(&fixture, &out).graph("complete").image_size(64);
            o.frame_list = Some(vec![fixture.join("imgA.png"), fixture.join("imgB.png")]);
            o.align.iters = 50;
            (fixture.clone(), o)
        }
        [m, frames, out] => (m.clone(), ReconstructOptions::new(frames, out)),
        _ => {
            eprintln!("usage: reconstruct [MODEL FRAMES_DIR OUT]");
            std::process::exit(2);
        }
    };
    let device = Device::new(&DeviceOptions::default())?;
    let model = Network::load(&device, &model, LoadOptions::default())?;
    let r = reconstruct(&model, &opts.quiet(true))?;
    let (h, w) = r.network_hw;
    println!(
        "{} frames at {w}×{h}; {} pairs ({} computed, {} cached); alignment loss {:.4e} → {:.4e}",
        r.frames.len(),
        r.pairs,
        r.pairs_computed,
        r.pairs_cached,
        r.loss.0,
        r.loss.1
    );
    for k in 0..r.frames.len() {
        let d = &r.depths[k].data;
        let median = {
            let mut v: Vec<f32> = d.iter().copied().filter(|x| x.is_finite()).collect();
            v.sort_by(f32::total_cmp);
            v.get(v.len() / 2).copied().unwrap_or(f32::NAN)
        };
        let mean_conf = r.confidences[k].data.iter().sum::<f32>() / r.confidences[k].data.len() as f32;
        let p = r.poses_c2w[k];
        let kk = r.intrinsics[k];
        println!(
            "frame {k} {}: median depth {median:.3}, mean confidence {mean_conf:.3}, camera at ({:.3}, {:.3}, {:.3}), fx {:.1}, {} cloud points",
            r.frames[k].display(),
            p[0][3],
            p[1][3],
            p[2][3],
            kk[0][0],
            r.cloud(k).len()
        );
    }
    let t = &r.timings;
    println!(
        "inference {:.2} s, alignment {:.2} s, output {:.2} s, total {:.2} s; peak RSS {:.1} MB",
        t.inference_s,
        t.alignment_s,
        t.output_s,
        t.total_s,
        r.peak_rss_bytes as f64 / 1e6
    );
    println!("{} files in {}", r.files.len(), r.out.display());
    Ok(())
}
