//! `cargo bench --bench ops [-- FILTER]`: the op-case table's perf cases on the default adapter,
//! the same numbers as `huprior3r bench-ops` (wall, GPU and CPU time; GFLOP/s, GFLOP per
//! CPU-second, GB/s). A plain harness: the cases are long-running GPU jobs, not micro-benchmarks.

use huprior3r::bench::{bench_table, BenchResult};
use huprior3r::Device;

fn main() {
    let filter: Option<String> = std::env::args().skip(1).find(|a| !a.starts_with('-'));
    let dev = match huprior3r_engine::ops::cases::test_device_options().and_then(|o| Device::new(&o)) {
        Ok(d) => d,
        Err(e) => {
            eprintln!("{e}");
            std::process::exit(1);
        }
    };
    println!(
        "adapter: {} ({:?}), tuning {}",
        dev.info().name,
        dev.info().device_type,
        dev.tuning().name()
    );
    println!("{}", BenchResult::header());
    if let Err(e) = bench_table(&dev, filter.as_deref(), 3, |r| println!("{}", r.row())) {
        eprintln!("{e}");
        std::process::exit(1);
    }
}
