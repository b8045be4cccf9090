//! A HuPrior3R pair with depth priors: each view's mono depth is aligned to its SMPL (body) depth
//! (docs/model.md §11), both become point-map priors of the network, and the human-centric
//! refinement (docs/model.md §13) re-runs the crop about the body. The bundled fixture is a JPEG with EXIF rotation
//! and a PNG, with their depths and focals:
//!
//! ```sh
//! cargo run --release --example pair_with_priors                # the bundled fixture
//! cargo run --release --example pair_with_priors -- MODEL IMG1 MONO1 SMPL1 F1 IMG2 MONO2 SMPL2 F2
//! ```

use std::path::{Path, PathBuf};

use huprior3r::{
    prepare_view, run_pair, Device, DeviceOptions, Frame, LoadOptions, Network, PairOptions, RefineMode, View,
    ViewPriorFiles,
};

/// One view's files: image, mono depth, SMPL depth, focal (pixels at the original resolution).
struct ViewArgs {
    image: PathBuf,
    files: ViewPriorFiles,
}

fn view_args(img: &str, mono: &str, smpl: &str, focal: &str) -> ViewArgs {
    ViewArgs {
        image: img.into(),
        files: ViewPriorFiles {
            mono: mono.into(),
            smpl: Some(smpl.into()),
            focal: Some(focal.parse().expect("a focal in pixels")),
        },
    }
}

fn main() -> huprior3r::Result<()> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures");
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (model, views) = match args.as_slice() {
        [] => {
            let d = root.join("e2e_refine");
            let p = |f: &str| d.join(f).display().to_string();
            (
                root.join("huprior3r_tiny_ffm_refine"),
                [
                    view_args(&p("view1.jpg"), &p("mono1.npy"), &p("smpl1.npy"), "150"),
                    view_args(&p("view2.png"), &p("mono2.npy"), &p("smpl2.npy"), "170"),
                ],
            )
        }
        [m, i1, m1, s1, f1, i2, m2, s2, f2] => {
            (PathBuf::from(m), [view_args(i1, m1, s1, f1), view_args(i2, m2, s2, f2)])
        }
        _ => {
            eprintln!("usage: pair_with_priors [MODEL IMG1 MONO1 SMPL1 F1 IMG2 MONO2 SMPL2 F2]");
            std::process::exit(2);
        }
    };
    let device = Device::new(&DeviceOptions::default())?;
    let model = Network::load(&device, &model, LoadOptions::default())?;
    let opts = PairOptions::default().refine(RefineMode::On);
    let size = opts.size_for(&model);
    // One way: decode each image once, build its prior once from the decoded size, run the pair.
    let mut prepared = Vec::new();
    for v in &views {
        let frame = Frame::open(&v.image, size)?;
        let prior = prepare_view(&v.files, frame.original(), size, &opts.prior)?;
        prepared.push(View {
            frame,
            prior: Some(prior),
        });
    }
    let r = run_pair(&model, [&prepared[0], &prepared[1]], &opts)?;
    print!("{}", r.summary());
    if let Some(boxes) = &r.refined {
        for (v, b) in boxes.iter().enumerate() {
            println!(
                "view{}: refined about {:?} (original px), {:?} (network px), triggered on its own: {}",
                v + 1,
                b.crop.orig,
                b.crop.net,
                b.triggered
            );
        }
    }
    let names: Vec<&str> = r.output.intermediates.iter().map(|(n, _)| n.as_str()).collect();
    println!("intermediates: {}", names.join(", "));
    Ok(())
}
