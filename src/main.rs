//! `huprior3r` command line: a thin client of the library.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use huprior3r::bench::{bench_table, BenchResult};
use huprior3r::device::{list_adapters, Device, DeviceOptions, Tuning};
use huprior3r::{Error, Result};

#[derive(Parser)]
#[command(
    name = "huprior3r",
    version,
    about = "HuPrior3R reconstruction engine on wgpu (Vulkan / lavapipe)"
)]
struct Cli {
    /// Adapter: an index from `huprior3r info` or a substring of its name (env HUPRIOR3R_ADAPTER).
    #[arg(long, global = true)]
    adapter: Option<String>,
    /// Kernel tuning: gpu or cpu (default: from the adapter's device type; env HUPRIOR3R_TUNING).
    #[arg(long, global = true)]
    tuning: Option<String>,
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// List the adapters and print the chosen one's report (features, limits, tuning).
    Info,
    /// Benchmark every kernel at the network's shapes (the op-case table's perf mode).
    BenchOps {
        /// Only cases whose name contains this.
        #[arg(long)]
        filter: Option<String>,
        /// Timed iterations per case.
        #[arg(long, default_value_t = 5)]
        iters: usize,
        /// Also write the results as JSON.
        #[arg(long)]
        json: Option<PathBuf>,
    },
    /// Run a small end-to-end graph on the device, check it against the CPU reference, and
    /// print its profile (by op and by node) and a Chrome trace.
    Selftest {
        /// Where to write trace.json.
        #[arg(long, default_value = "selftest_out")]
        out: PathBuf,
    },
}

fn device(cli: &Cli) -> Result<Device> {
    let mut opts = DeviceOptions::from_env();
    if let Some(a) = &cli.adapter {
        opts.adapter = Some(a.clone());
    }
    if let Some(t) = &cli.tuning {
        opts.tuning = Some(Tuning::parse(t)?);
    }
    Device::new(&opts)
}

fn write_atomic(path: &std::path::Path, bytes: &[u8]) -> Result<()> {
    let io = |e| Error::Io {
        path: path.display().to_string(),
        source: e,
    };
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(io)?;
    }
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, bytes).map_err(io)?;
    std::fs::rename(&tmp, path).map_err(io)
}

fn info(cli: &Cli) -> Result<()> {
    let ads = list_adapters();
    println!("adapters (preference order):");
    for (i, a) in ads.iter().enumerate() {
        println!(
            "  [{i}] {} ({:?}, {:?}, driver {})",
            a.name, a.device_type, a.backend, a.driver
        );
    }
    let dev = device(cli)?;
    println!("\nselected:");
    print!("{}", dev.report());
    Ok(())
}

fn bench_ops(cli: &Cli, filter: Option<&str>, iters: usize, json: Option<&PathBuf>) -> Result<()> {
    let dev = device(cli)?;
    println!(
        "adapter: {} ({:?}), tuning {}",
        dev.info().name,
        dev.info().device_type,
        dev.tuning().name()
    );
    println!("{}", BenchResult::header());
    let results = bench_table(&dev, filter, iters, |r| println!("{}", r.row()))?;
    if let Some(p) = json {
        let s = serde_json::to_string_pretty(&results).map_err(|e| Error::Other(e.to_string()))?;
        write_atomic(p, s.as_bytes())?;
    }
    Ok(())
}

fn selftest(cli: &Cli, out: &std::path::Path) -> Result<()> {
    let dev = device(cli)?;
    print!("{}", dev.report());
    let report = huprior3r::selftest::run(&dev)?;
    println!("\n{}", report.summary);
    println!("{}", report.profile.table_by_op());
    println!("{}", report.profile.table_by_node());
    let trace = out.join("trace.json");
    write_atomic(&trace, report.profile.chrome_trace().as_bytes())?;
    println!("chrome trace: {}", trace.display());
    if let Some(e) = report.failure {
        return Err(Error::Other(e));
    }
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let r = match &cli.cmd {
        Cmd::Info => info(&cli),
        Cmd::BenchOps { filter, iters, json } => bench_ops(&cli, filter.as_deref(), *iters, json.as_ref()),
        Cmd::Selftest { out } => selftest(&cli, out),
    };
    match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
