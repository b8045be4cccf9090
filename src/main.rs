//! `huprior3r` command line: a thin client of the library.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use huprior3r::bench::{bench_table, measure_roofline, BenchReport, BenchResult, BenchRow, RooflineJson};
use huprior3r::{DType, Error, PairOptions, PriorOptions, RefineMode, Result, ViewPriorFiles};
use huprior3r_engine::device::{list_adapters, Device, DeviceOptions, Tuning};
use huprior3r_geometry::prior::RansacParams;
use huprior3r_geometry::refine_geom::RefineParams;
use huprior3r_model::{Config, LoadOptions, Network};

#[derive(Parser)]
#[command(
    name = "huprior3r",
    version,
    about = "HuPrior3R reconstruction engine on wgpu (Vulkan / lavapipe)"
)]
struct Cli {
    /// Adapter: an index from `huprior3r info` or a substring of its name.
    #[arg(long, global = true, env = "HUPRIOR3R_ADAPTER")]
    adapter: Option<String>,
    /// Kernel tuning: gpu or lavapipe (default: from the adapter's device type).
    #[arg(long, global = true, env = "HUPRIOR3R_TUNING")]
    tuning: Option<String>,
    /// Directory of the kernel-tuning cache: the kernel variants measured fastest on this device
    /// (one file per adapter, driver, CPU model and engine version). Default:
    /// $XDG_CACHE_HOME/huprior3r, else ~/.cache/huprior3r.
    #[arg(long, global = true, env = "HUPRIOR3R_TUNING_CACHE")]
    tuning_cache: Option<PathBuf>,
    /// Do not measure kernel variants the cache lacks (use each op's default variant instead).
    #[arg(long, global = true, env = "HUPRIOR3R_NO_AUTOTUNE", value_parser = clap::builder::BoolishValueParser::new())]
    no_autotune: bool,
    /// Give every graph node its own buffer (no buffer reuse): a debug switch for aliasing bugs.
    #[arg(long, global = true, env = "HUPRIOR3R_NO_REUSE", value_parser = clap::builder::BoolishValueParser::new())]
    no_reuse: bool,
    /// This program's messages on stderr at or above this level: error, warn, info, debug or trace
    /// (`--quiet` lowers it to warn; dependencies log warnings only). RUST_LOG, when set, adds
    /// its own directives (e.g. RUST_LOG=wgpu_core=info).
    #[arg(long, global = true, default_value = "info")]
    log_level: log::LevelFilter,
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Depth and pose metrics (MonST3R / Align3R / evo definitions) and dataset readers.
    Eval {
        #[command(subcommand)]
        cmd: huprior3r::eval::cli::EvalCmd,
    },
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
        /// Also write the results as JSON (with the roofline and each case's fractions of it).
        #[arg(long)]
        json: Option<PathBuf>,
        /// Skip measuring the device's roofline (FMA peak, read bandwidth) at start-up.
        #[arg(long)]
        no_roofline: bool,
    },
    /// Reconstruct one image pair: `OUT/pair.safetensors` (view1.pts3d, view1.conf,
    /// view2.pts3d_in_other_view, view2.conf), the same as .npy files, and depth/confidence PNGs.
    Pair {
        /// A model folder (config.json + model.safetensors) or a .safetensors with a `config`
        /// metadata entry.
        #[arg(long)]
        model: PathBuf,
        img1: PathBuf,
        img2: PathBuf,
        #[arg(short = 'o', long = "out")]
        out: PathBuf,
        /// Also write the encoder output and every decoder layer's output of both views.
        #[arg(long)]
        dump_intermediates: bool,
        /// Weight storage on the device: f32 or f16.
        #[arg(long, default_value = "f32")]
        dtype: String,
        /// Preprocessing size (default: the model's img_size; 224 selects the square-crop rule).
        #[arg(long)]
        image_size: Option<usize>,
        /// Mono depth of each view (.npy, or 16-bit PNG with --depth-scale); for Align3R /
        /// HuPrior3R models.
        #[arg(long, num_args = 2, value_names = ["A", "B"])]
        mono_depth: Option<Vec<PathBuf>>,
        /// SMPL (body) depth of each view, 0 = no body; for HuPrior3R models.
        #[arg(long, num_args = 2, value_names = ["A", "B"])]
        smpl_depth: Option<Vec<PathBuf>>,
        /// Focal (pixels, at the original resolution) of each view's SMPL estimate (default 200).
        #[arg(long, num_args = 2, value_names = ["FA", "FB"], allow_negative_numbers = true)]
        focal: Option<Vec<f64>>,
        #[command(flatten)]
        prior: PriorFlags,
    },
    /// Render a small synthetic human scene, reconstruct it with the bundled tiny HuPrior3R model
    /// and score it against the ground truth (writes ./demo_out).
    Demo {
        /// A HuPrior3R model (default: the bundled tiny one, seeded random weights).
        #[arg(long)]
        model: Option<PathBuf>,
        #[arg(short = 'o', long = "out", default_value = "demo_out")]
        out: PathBuf,
        #[arg(long, default_value_t = 8)]
        frames: usize,
        #[arg(long, default_value_t = 100)]
        align_iters: usize,
    },
    /// Reconstruct a folder of frames: pair graph → pairwise predictions (cached in OUT/cache,
    /// resumable) → CPU global alignment → depth, confidence, TUM poses, intrinsics, PLY clouds.
    Reconstruct {
        #[arg(long)]
        model: PathBuf,
        /// Folder of PNG/JPEG frames (natural sort).
        #[arg(long)]
        frames: PathBuf,
        #[arg(short = 'o', long = "out")]
        out: PathBuf,
        /// Pair graph: complete, swin-K, swinstride-K, logwin-K, oneref, oneref-mid (+ -noncyclic).
        #[arg(long, default_value = "swinstride-5-noncyclic")]
        graph: String,
        #[arg(long, default_value_t = 1, allow_negative_numbers = true)]
        stride: usize,
        #[arg(long)]
        max_frames: Option<usize>,
        #[arg(long)]
        image_size: Option<usize>,
        #[arg(long, default_value = "f32")]
        dtype: String,
        /// Folder of per-frame mono depths (<frame stem>.npy / .png), for Align3R / HuPrior3R.
        #[arg(long)]
        mono_depth: Option<PathBuf>,
        /// Folder of per-frame SMPL depths.
        #[arg(long)]
        smpl_depth: Option<PathBuf>,
        /// JSON object {"<frame stem>": focal} of the SMPL focals (every frame needs an entry).
        #[arg(long)]
        focals: Option<PathBuf>,
        /// The focal (pixels) of frames the --focals file has no entry for (each one is warned
        /// about and counted in summary.json); without it such a frame is an error.
        #[arg(long, allow_negative_numbers = true)]
        default_focal: Option<f64>,
        #[command(flatten)]
        prior: PriorFlags,
        /// Adam iterations of the global alignment.
        #[arg(long, default_value_t = 300)]
        align_iters: usize,
        /// Stop the alignment after its initialisation.
        #[arg(long)]
        fast: bool,
        /// Precision of the alignment's prediction store: f16 (8 B per pixel per view, the
        /// default, faster) or f32 (16 B, exact).
        #[arg(long, default_value = "f16")]
        align_store: String,
        /// No progress bars, warnings and errors only.
        #[arg(long)]
        quiet: bool,
        /// Uncached pairs run together as one batched graph (≥ 1; results do not depend on it).
        #[arg(long, default_value_t = 1)]
        batch_size: usize,
    },
    /// The hybrid depth prior of one image alone (docs/model.md §11): RANSAC alignment of the mono
    /// depth to the SMPL depth, both point maps at full and at network resolution, prior.json.
    Prior {
        #[arg(long)]
        image: PathBuf,
        #[arg(long)]
        mono_depth: PathBuf,
        #[arg(long)]
        smpl_depth: Option<PathBuf>,
        #[arg(long, allow_negative_numbers = true)]
        focal: Option<f64>,
        /// Network size the maps are resized to (as the image would be).
        #[arg(long, default_value_t = 512)]
        image_size: usize,
        #[command(flatten)]
        prior: PriorFlags,
        #[arg(short = 'o', long = "out")]
        out: PathBuf,
    },
    /// Benchmark one pair with random weights: seconds per pair, slowest nodes, memory.
    BenchPair {
        /// Architecture preset (dust3r_224_linear, dust3r_512_linear, dust3r_512_dpt, monst3r_512_dpt).
        #[arg(long, default_value = "dust3r_224_linear")]
        preset: String,
        /// Image size as WxH.
        #[arg(long, default_value = "224x224")]
        size: String,
        #[arg(long, default_value = "f32")]
        dtype: String,
        /// Timed steady-state pairs.
        #[arg(long, default_value_t = 1)]
        iters: usize,
        /// Nodes in the profile table.
        #[arg(long, default_value_t = 10)]
        top: usize,
        /// Also time this many pairs per run through the batched graph (seconds per pair next to
        /// the single-pair number).
        #[arg(long, default_value_t = 1)]
        batch: usize,
        /// Measure the device's roofline first and give the profile's %FMA-peak and %bandwidth.
        #[arg(long)]
        roofline: bool,
    },
    /// Generate synthetic human scenes (rooms, walking people, moving cameras) with ground truth
    /// and mono / SMPL depth priors, one folder per scene (docs/training.md §1).
    Synth {
        #[arg(short = 'o', long = "out")]
        out: PathBuf,
        #[arg(long, default_value_t = 1)]
        scenes: usize,
        #[arg(long, default_value_t = 20)]
        frames: usize,
        /// Frame size as WxH.
        #[arg(long, default_value = "128x96")]
        size: String,
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
    /// Measure the kernel variants for a network's shapes on this device now, print the table
    /// (every candidate's time, the choice) and store the choices in the tuning cache.
    Tune {
        /// Architecture preset (dust3r_224_linear, dust3r_512_linear, dust3r_512_dpt, monst3r_512_dpt).
        #[arg(long, default_value = "dust3r_224_linear")]
        preset: String,
        /// Image size as WxH.
        #[arg(long, default_value = "224x224")]
        size: String,
        #[arg(long, default_value = "f32")]
        dtype: String,
        /// Also tune the batched graph of this many pairs.
        #[arg(long, default_value_t = 1)]
        batch: usize,
        /// Re-measure keys the cache already holds.
        #[arg(long)]
        force: bool,
    },
    /// Run a small end-to-end graph on the device, check it against the CPU reference, and
    /// print its profile (by op and by node) and a Chrome trace.
    Selftest {
        /// Where to write trace.json.
        #[arg(long, default_value = "selftest_out")]
        out: PathBuf,
        /// Measure the device's roofline first and give the profile's %FMA-peak and %bandwidth.
        #[arg(long)]
        roofline: bool,
    },
}

/// Options shared by the commands that build depth priors.
#[derive(clap::Args, Clone)]
struct PriorFlags {
    /// Multiplier of depth values (required for PNG depth maps).
    #[arg(long, allow_negative_numbers = true)]
    depth_scale: Option<f64>,
    /// Resize depth maps whose size differs from their image (bilinear) instead of failing.
    #[arg(long)]
    resize_priors: bool,
    #[arg(long, default_value_t = 1000)]
    ransac_iters: usize,
    /// RANSAC inlier threshold, in SMPL depth units (metres).
    #[arg(long, default_value_t = 0.001, allow_negative_numbers = true)]
    ransac_tau: f64,
    #[arg(long, default_value_t = 0)]
    ransac_seed: u64,
    /// Human-centric refinement: auto (when both views' people are small), on, off.
    #[arg(long, default_value = "auto")]
    refine: String,
    /// Refinement triggers when the mask box covers less than this fraction of the frame.
    #[arg(long, default_value_t = 0.25, allow_negative_numbers = true)]
    refine_area_frac: f64,
    /// Crop margin, as a fraction of the mask box size per axis.
    #[arg(long, default_value_t = 0.1, allow_negative_numbers = true)]
    refine_margin: f64,
    /// Dilation radius (network pixels) of the paste-back mask.
    #[arg(long, default_value_t = 2)]
    refine_dilate: usize,
}

impl PriorFlags {
    fn options(&self) -> PriorOptions {
        PriorOptions {
            depth_scale: self.depth_scale,
            resize_priors: self.resize_priors,
            ransac: RansacParams {
                iters: self.ransac_iters,
                tau: self.ransac_tau,
                seed: self.ransac_seed,
            },
        }
    }
}

/// The device options the CLI maps from `--adapter` / `--tuning` (or their environment variables).
fn device_options(cli: &Cli) -> Result<DeviceOptions> {
    Ok(DeviceOptions {
        adapter: cli.adapter.clone().filter(|a| !a.is_empty()),
        tuning: cli
            .tuning
            .as_deref()
            .filter(|t| !t.is_empty())
            .map(Tuning::parse)
            .transpose()?,
        tuning_cache: cli.tuning_cache.clone().or_else(default_tuning_cache),
        autotune: !cli.no_autotune,
        ..DeviceOptions::default()
    })
}

/// $XDG_CACHE_HOME/huprior3r, else $HOME/.cache/huprior3r (none without either variable).
fn default_tuning_cache() -> Option<PathBuf> {
    let base = std::env::var_os("XDG_CACHE_HOME")
        .filter(|v| !v.is_empty())
        .map(PathBuf::from)
        .or_else(|| {
            std::env::var_os("HOME")
                .filter(|v| !v.is_empty())
                .map(|h| PathBuf::from(h).join(".cache"))
        })?;
    Some(base.join("huprior3r"))
}

/// `huprior3r tune`: measures every tunable kernel of the preset's pair (and batched) graph.
fn tune(cli: &Cli, preset: &str, size: &str, dtype: &str, batch: usize, force: bool) -> Result<()> {
    let cfg = Config::preset(preset)?;
    let dtype = DType::parse(dtype)?;
    let (w, h) = size
        .split_once('x')
        .and_then(|(w, h)| Some((w.parse::<usize>().ok()?, h.parse::<usize>().ok()?)))
        .ok_or_else(|| Error::Usage(format!("--size `{size}`: expected WxH, e.g. 512x288")))?;
    if batch == 0 {
        return Err(Error::Usage("--batch must be at least 1".into()));
    }
    let dev = device(cli)?;
    println!(
        "device: {}",
        huprior3r_engine::tune::device_key(dev.info(), dev.tuning().name())
    );
    let model = Network::random(
        &dev,
        cfg,
        1,
        LoadOptions {
            dtype,
            keep_host: false,
        },
    )?;
    let mut graphs = vec![model.build_pair((h, w), (h, w), false)?];
    if batch > 1 {
        graphs.push(model.build_batched((h, w), (h, w), batch)?);
    }
    let mut measured = Vec::new();
    for g in &graphs {
        measured.extend(huprior3r_engine::tune::tune_graph(&dev, g, force)?);
    }
    let choices = dev.choices();
    println!("{:<44} {:<8} candidates (best ms of one run)", "key", "chosen");
    for (key, c) in &choices.map {
        let times: Vec<String> = c.times.iter().map(|(n, ms)| format!("{n} {ms:.2}")).collect();
        let now = if measured.iter().any(|(k, _)| k == key) {
            ""
        } else {
            " (cached)"
        };
        println!("{key:<44} {:<8} {}{now}", c.variant, times.join(", "));
    }
    match dev.tuning_cache_file() {
        Some(file) => println!("{} measured now; cache: {}", measured.len(), file.display()),
        None => println!(
            "{} measured now; no cache directory (set --tuning-cache)",
            measured.len()
        ),
    }
    Ok(())
}

fn device(cli: &Cli) -> Result<Device> {
    Ok(Device::new(&device_options(cli)?)?)
}

/// Loads a model and applies the CLI's executor switches (`--no-reuse`).
fn load_model(cli: &Cli, dev: &Device, path: &std::path::Path, opts: LoadOptions) -> Result<Network> {
    let mut m = Network::load(dev, path, opts)?;
    if cli.no_reuse {
        m.set_exec_options(huprior3r_engine::ExecOptions {
            reuse: false,
            ..Default::default()
        });
    }
    Ok(m)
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
    println!("cpu:          {}", huprior3r::bench::cpu_description());
    // The device loaded its choices from the cache when it opened: report those.
    match dev.tuning_cache_file() {
        Some(file) => println!(
            "tuning cache: {} ({} measured kernel choices)",
            file.display(),
            dev.choices().map.len()
        ),
        None => println!("tuning cache: none (set --tuning-cache)"),
    }
    Ok(())
}

fn bench_ops(cli: &Cli, filter: Option<&str>, iters: usize, json: Option<&PathBuf>, no_roofline: bool) -> Result<()> {
    let dev = device(cli)?;
    let cpu = huprior3r::bench::cpu_description();
    println!("cpu: {cpu}");
    println!(
        "adapter: {} ({:?}), tuning {}",
        dev.info().name,
        dev.info().device_type,
        dev.tuning().name()
    );
    let roof = if no_roofline {
        None
    } else {
        let r = measure_roofline(&dev)?;
        print!("{}", r.report());
        Some(r)
    };
    match &roof {
        Some(_) => println!("{}", BenchResult::header_vs_roofline()),
        None => println!("{}", BenchResult::header()),
    }
    let results = bench_table(&dev, filter, iters, |r| match &roof {
        Some(x) => println!("{}", r.row_vs_roofline(x)),
        None => println!("{}", r.row()),
    })?;
    if let Some(p) = json {
        let report = BenchReport {
            cpu,
            adapter: dev.info().name.clone(),
            tuning: dev.tuning().name().to_string(),
            roofline: roof.as_ref().map(RooflineJson::new),
            results: results.iter().map(|r| BenchRow::new(r, roof.as_ref())).collect(),
        };
        let s = serde_json::to_string_pretty(&report).map_err(|e| Error::Output {
            path: p.display().to_string(),
            msg: e.to_string(),
        })?;
        write_atomic(p, s.as_bytes())?;
    }
    Ok(())
}

fn selftest(cli: &Cli, out: &std::path::Path, roofline: bool) -> Result<()> {
    let dev = device(cli)?;
    print!("{}", dev.report());
    let roof = roofline.then(|| measure_roofline(&dev)).transpose()?;
    let report = huprior3r::selftest::run(&dev)?;
    println!("\n{}", report.summary);
    match &roof {
        Some(r) => {
            print!("{}", r.report());
            println!("{}", huprior3r::bench::profile_by_op(&report.profile, r));
            println!("{}", huprior3r::bench::profile_by_node(&report.profile, r));
        }
        None => {
            println!("{}", report.profile.table_by_op());
            println!("{}", report.profile.table_by_node());
        }
    }
    let trace = out.join("trace.json");
    write_atomic(&trace, report.profile.chrome_trace().as_bytes())?;
    println!("chrome trace: {}", trace.display());
    if let Some(e) = report.failure {
        return Err(Error::Check {
            job: "selftest".into(),
            msg: e,
        });
    }
    Ok(())
}

/// The pair's prior files from the flags: mono depth is what turns priors on.
fn pair_priors(
    mono: &Option<Vec<PathBuf>>,
    smpl: &Option<Vec<PathBuf>>,
    focal: &Option<Vec<f64>>,
) -> Result<Option<[ViewPriorFiles; 2]>> {
    let Some(mono) = mono else {
        if smpl.is_some() || focal.is_some() {
            return Err(Error::Usage("--smpl-depth / --focal need --mono-depth".into()));
        }
        return Ok(None);
    };
    let view = |v: usize| ViewPriorFiles {
        mono: mono[v].clone(),
        smpl: smpl.as_ref().map(|s| s[v].clone()),
        focal: focal.as_ref().map(|f| f[v]),
    };
    Ok(Some([view(0), view(1)]))
}

/// The pair options from the flags.
fn pair_options(dump: bool, image_size: Option<usize>, flags: &PriorFlags) -> Result<PairOptions> {
    let mut o = PairOptions::default()
        .dump_intermediates(dump)
        .refine(RefineMode::parse(&flags.refine)?)
        .refine_params(RefineParams {
            area_frac: flags.refine_area_frac,
            margin: flags.refine_margin,
            dilate: flags.refine_dilate,
            ..RefineParams::default()
        })
        .prior(flags.options());
    o.image_size = image_size;
    Ok(o)
}

fn pair(
    cli: &Cli,
    model: &std::path::Path,
    [img1, img2]: [&std::path::Path; 2],
    out: &std::path::Path,
    dtype: &str,
    priors: Option<&[ViewPriorFiles; 2]>,
    opts: &PairOptions,
) -> Result<()> {
    let dtype = DType::parse(dtype)?;
    huprior3r::pair::preflight(model, [img1, img2], out, priors, opts)?;
    let dev = device(cli)?;
    let t = std::time::Instant::now();
    let m = load_model(
        cli,
        &dev,
        model,
        LoadOptions {
            dtype,
            keep_host: false,
        },
    )?;
    println!(
        "model {} ({} head, {:.1} MB of {} weights) loaded in {:.2} s on {}",
        model.display(),
        m.cfg.head_type.name(),
        m.weight_bytes as f64 / 1e6,
        dtype.name(),
        t.elapsed().as_secs_f64(),
        dev.info().name
    );
    let r = huprior3r::pair_files(&m, img1, img2, priors, opts)?;
    r.write(out)?;
    print!("{}", r.summary());
    println!("wrote {}", out.display());
    Ok(())
}

#[allow(clippy::too_many_arguments)]
fn bench_pair(
    cli: &Cli,
    preset: &str,
    size: &str,
    dtype: &str,
    iters: usize,
    top: usize,
    batch: usize,
    roofline: bool,
) -> Result<()> {
    if batch == 0 {
        return Err(Error::Input {
            name: "--batch".into(),
            msg: "must be at least 1".into(),
        });
    }
    let cfg = Config::preset(preset)?;
    let dtype = DType::parse(dtype)?;
    let (w, h) = size
        .split_once('x')
        .and_then(|(w, h)| Some((w.parse::<usize>().ok()?, h.parse::<usize>().ok()?)))
        .ok_or_else(|| Error::Usage(format!("--size `{size}`: expected WxH, e.g. 512x288")))?;
    let dev = device(cli)?;
    println!(
        "adapter: {} ({:?}), tuning {}; preset {preset}",
        dev.info().name,
        dev.info().device_type,
        dev.tuning().name()
    );
    println!("cpu: {}", huprior3r::bench::cpu_description());
    let roof = roofline.then(|| measure_roofline(&dev)).transpose()?;
    if let Some(r) = &roof {
        print!("{}", r.report());
    }
    let r = huprior3r::pair::bench_pair(
        &dev,
        cfg,
        (h, w),
        LoadOptions {
            dtype,
            keep_host: false,
        },
        iters,
        top,
        batch,
        roof.as_ref(),
    )?;
    print!("{r}");
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let quiet = matches!(&cli.cmd, Cmd::Reconstruct { quiet: true, .. });
    let level = if quiet {
        cli.log_level.min(log::LevelFilter::Warn)
    } else {
        cli.log_level
    };
    // the level is this program's; dependencies (wgpu, naga) log at warn and above
    env_logger::Builder::new()
        .filter_level(level.min(log::LevelFilter::Warn))
        .filter_module("huprior3r", level)
        .format_timestamp(None)
        .format_target(false)
        .parse_default_env()
        .init();
    // the crash tests' hook (tests/crash_resume.rs): pause at a named point to be killed there
    if let (Some(at), Some(file)) = (
        std::env::var_os("HUPRIOR3R_PAUSE_AT"),
        std::env::var_os("HUPRIOR3R_PAUSE_FILE"),
    ) {
        huprior3r::out_dir::set_pause_point(at.to_string_lossy().into_owned(), file.into());
    }
    let r = match &cli.cmd {
        Cmd::Eval { cmd } => device_options(&cli).and_then(|d| huprior3r::eval::cli::run(cmd, &d)),
        Cmd::Info => info(&cli),
        Cmd::BenchOps {
            filter,
            iters,
            json,
            no_roofline,
        } => bench_ops(&cli, filter.as_deref(), *iters, json.as_ref(), *no_roofline),
        Cmd::Selftest { out, roofline } => selftest(&cli, out, *roofline),
        Cmd::Pair {
            model,
            img1,
            img2,
            out,
            dump_intermediates,
            dtype,
            image_size,
            mono_depth,
            smpl_depth,
            focal,
            prior,
        } => pair_priors(mono_depth, smpl_depth, focal).and_then(|p| {
            let opts = pair_options(*dump_intermediates, *image_size, prior)?;
            pair(&cli, model, [img1, img2], out, dtype, p.as_ref(), &opts)
        }),
        Cmd::Demo {
            model,
            out,
            frames,
            align_iters,
        } => (|| {
            let path = model.clone().unwrap_or_else(|| {
                let rel = PathBuf::from("tests/fixtures/huprior3r_tiny_ffm");
                if rel.is_dir() {
                    rel
                } else {
                    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(rel)
                }
            });
            huprior3r::demo::check_demo_args(out, *frames)?;
            huprior3r::validate::model_path(&path)?;
            let dev = device(&cli)?;
            print!("{}", dev.report());
            let m = load_model(&cli, &dev, &path, LoadOptions::default())?;
            println!("model {} ({} head)", path.display(), m.cfg.head_type.name());
            println!(
                "{}",
                huprior3r::demo::run_demo_from(&m, Some(&path), out, *frames, *align_iters)?
            );
            Ok(())
        })(),
        Cmd::Reconstruct {
            model,
            frames,
            out,
            graph,
            stride,
            max_frames,
            image_size,
            dtype,
            mono_depth,
            smpl_depth,
            focals,
            default_focal,
            prior,
            align_iters,
            fast,
            align_store,
            quiet,
            batch_size,
        } => (|| {
            let mut opts = huprior3r::ReconstructOptions::new(frames, out)
                .graph(graph.clone())
                .align(huprior3r_geometry::align::AlignOptions {
                    iters: *align_iters,
                    fast_init_only: *fast,
                    store: huprior3r_geometry::align::PointStore::parse(align_store)?,
                    ..Default::default()
                })
                .quiet(*quiet)
                .batch_size(*batch_size);
            opts.stride = *stride;
            opts.max_frames = *max_frames;
            opts.image_size = *image_size;
            opts.model_path = Some(model.clone());
            opts.priors = match mono_depth {
                Some(d) => Some(huprior3r::FramePriors {
                    mono_dir: d.clone(),
                    smpl_dir: smpl_depth.clone(),
                    focals: focals.clone(),
                    default_focal: *default_focal,
                    opts: prior.options(),
                }),
                None if smpl_depth.is_some() || focals.is_some() || default_focal.is_some() => {
                    return Err(Error::Usage(
                        "--smpl-depth / --focals / --default-focal need --mono-depth".into(),
                    ))
                }
                None => None,
            };
            // everything that can be checked without the model, before the device opens
            let dtype = DType::parse(dtype)?;
            huprior3r::reconstruct::preflight(&opts)?;
            huprior3r::validate::model_path(model)?;
            let dev = device(&cli)?;
            let m = load_model(
                &cli,
                &dev,
                model,
                LoadOptions {
                    dtype,
                    keep_host: false,
                },
            )?;
            println!("{}", huprior3r::reconstruct(&m, &opts)?.summary());
            Ok(())
        })(),
        Cmd::Prior {
            image,
            mono_depth,
            smpl_depth,
            focal,
            image_size,
            prior,
            out,
        } => {
            let files = ViewPriorFiles {
                mono: mono_depth.clone(),
                smpl: smpl_depth.clone(),
                focal: *focal,
            };
            huprior3r::prior_job::run_prior_job(image, &files, *image_size, &prior.options(), out)
                .map(|s| println!("{s}"))
        }
        Cmd::BenchPair {
            preset,
            size,
            dtype,
            iters,
            top,
            batch,
            roofline,
        } => bench_pair(&cli, preset, size, dtype, *iters, *top, *batch, *roofline),
        Cmd::Tune {
            preset,
            size,
            dtype,
            batch,
            force,
        } => tune(&cli, preset, size, dtype, *batch, *force),
        Cmd::Synth {
            out,
            scenes,
            frames,
            size,
            seed,
        } => huprior3r::synth::parse_size(size).and_then(|(w, h)| {
            let o = huprior3r::synth::SynthOptions {
                out: out.clone(),
                scenes: *scenes,
                frames: *frames,
                w,
                h,
                seed: *seed,
            };
            huprior3r::synth::run(&o).map(|s| println!("{s}"))
        }),
    };
    match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
