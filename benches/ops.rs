//! `cargo bench --bench ops [-- FILTER]`: the op-case table's perf cases on the default adapter,
//! the same numbers as `huprior3r bench-ops` (wall, GPU and CPU time; GFLOP/s, GFLOP per
//! CPU-second, GB/s). A plain harness: the cases are long-running GPU jobs, not micro-benchmarks.

use huprior3r::bench::{bench_case, BenchResult};
use huprior3r::ops::cases::{self, Mode};
use huprior3r::Device;

fn main() {
    let filter: Option<String> = std::env::args().skip(1).find(|a| !a.starts_with('-'));
    let dev = match Device::from_env() {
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
    for case in cases::all(Mode::Perf) {
        if filter.as_deref().is_some_and(|f| !case.name.contains(f)) {
            continue;
        }
        match bench_case(&dev, &case, 3) {
            Ok(r) => println!("{}", r.row()),
            Err(e) => {
                eprintln!("{}: {e}", case.name);
                std::process::exit(1);
            }
        }
    }
}
