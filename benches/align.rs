//! `cargo bench --bench align [-- FRAMES H W ITERS GRAPH]`: global-alignment time on synthetic
//! predictions (default 50 frames at 512×288, 300 iterations, swinstride-5-noncyclic, noise 0.2% of ‖point‖ per coordinate, env ALIGN_NOISE;
//! store precision env ALIGN_STORE = f16 (default) or f32),
//! split into ingest (`add_pair`), MST init and Adam; prints the store size and peak RSS.

use std::time::Instant;

use huprior3r_geometry::align::synth::SynthScene;
use huprior3r_geometry::align::{AlignOptions, Aligner, PairGraph};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).filter(|a| !a.starts_with('-')).collect();
    let get = |i: usize, d: usize| args.get(i).and_then(|s| s.parse().ok()).unwrap_or(d);
    let (n, h, w, iters) = (get(0, 50), get(1, 288), get(2, 512), get(3, 300));
    let graph = args.get(4).cloned().unwrap_or_else(|| "swinstride-5-noncyclic".into());
    let pairs = PairGraph::parse(&graph).and_then(|g| g.pairs(n)).unwrap_or_else(|e| {
        eprintln!("{e}");
        std::process::exit(1)
    });
    let noise: f64 = std::env::var("ALIGN_NOISE")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(0.002);
    let sc = SynthScene::new(n, h, w, 0.8 * w.max(h) as f64, 1);
    let store = std::env::var("ALIGN_STORE").unwrap_or_else(|_| "f16".into());
    let opts = AlignOptions {
        iters,
        store: huprior3r_geometry::align::PointStore::parse(&store).unwrap_or_else(|e| {
            eprintln!("{e}");
            std::process::exit(1)
        }),
        ..Default::default()
    };
    let threads = std::thread::available_parallelism().map(|v| v.get()).unwrap_or(1);
    println!(
        "align bench: {n} frames {w}×{h}, {graph} → {} directed pairs, {iters} iterations, {threads} threads",
        pairs.len()
    );
    let mut al = Aligner::new(n, h, w, opts.clone()).unwrap();
    let mut make = 0.0;
    let t0 = Instant::now();
    for (e, &(i, j)) in pairs.iter().enumerate() {
        let tm = Instant::now();
        let p = sc.prediction(i, j, noise, e as u64);
        make += tm.elapsed().as_secs_f64();
        al.add_pair(&p).unwrap();
    }
    let ingest = t0.elapsed().as_secs_f64() - make;
    println!(
        "store {:.2} GB ({store}: {} B/px/view); ingest {ingest:.2} s (synthesis {make:.1} s, not counted)",
        al.store_bytes() as f64 / 1e9,
        opts.store.bytes_per_pixel()
    );
    let t1 = Instant::now();
    let cpu0 = huprior3r::bench::process_cpu_seconds();
    let a = al.run().unwrap();
    let cpu = huprior3r::bench::process_cpu_seconds() - cpu0;
    let total = t1.elapsed().as_secs_f64();
    let per_it = if iters > 0 { a.optimize_s / iters as f64 } else { 0.0 };
    let e = sc.errors(&a);
    println!(
        "run: {total:.2} s wall, {cpu:.2} CPU-s = MST init {:.2} s + {iters} Adam iterations {:.2} s ({per_it:.3} s/iter); loss {:.4e} → {:.4e}",
        a.init_s,
        a.optimize_s,
        a.init_loss,
        a.loss_history.last().copied().unwrap_or(a.init_loss)
    );
    println!(
        "errors vs ground truth: rot {:.2e} rad, trans {:.2e} (rel. mean depth), focal {:.2e}, depth mean {:.2e}",
        e.rot_rad, e.trans_rel, e.focal_rel, e.depth_rel_mean
    );
    println!("peak RSS {:.2} GB", huprior3r::pair::peak_rss_bytes() as f64 / 1e9);
}
