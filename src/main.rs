//! `huprior3r` command line: a thin client of the library. The user commands come first in
//! `--help`; the developer tools (benchmarks, kernel tuning, the self-test) live under
//! `huprior3r dev`, and their old top-level names still work, hidden from `--help`.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::builder::TypedValueParser;
use clap::{Parser, Subcommand, ValueEnum};
use huprior3r::bench::{bench_table, measure_roofline, BenchReport, BenchResult, BenchRow, RooflineJson};
use huprior3r::{DType, Error, PairOptions, PriorOptions, RefineMode, Result, ViewPriorFiles};
use huprior3r_engine::device::{list_adapters_on, Backend, Device, DeviceOptions, Tuning};
use huprior3r_geometry::align::PointStore;
use huprior3r_geometry::prior::RansacParams;
use huprior3r_geometry::refine_geom::RefineParams;
use huprior3r_model::config::PRESETS;
use huprior3r_model::{Config, LoadOptions, Network};

const DEVICE: &str = "Global options (every command)";

#[derive(Parser)]
#[command(
    name = "huprior3r",
    version,
    about = "HuPrior3R reconstruction engine on wgpu (Vulkan, Metal, DX12; lavapipe for headless runs)",
    after_help = "Developer tools (benchmarks, kernel tuning, the self-test): huprior3r dev --help"
)]
struct Cli {
    /// Adapter: an index from `huprior3r info` or a substring of its name.
    #[arg(long, global = true, env = "HUPRIOR3R_ADAPTER", help_heading = DEVICE)]
    adapter: Option<String>,
    /// wgpu backend to open adapters on (default: Vulkan, Metal and DX12, whichever this
    /// platform has; gl only when asked for).
    #[arg(long, global = true, env = "HUPRIOR3R_BACKEND", value_enum, ignore_case = true, help_heading = DEVICE)]
    backend: Option<BackendArg>,
    /// Kernel tuning (default: from the adapter's device type; `cpu` is the old name of lavapipe).
    #[arg(long, global = true, env = "HUPRIOR3R_TUNING", value_enum, ignore_case = true, help_heading = DEVICE)]
    tuning: Option<TuningArg>,
    /// Directory of the kernel-tuning cache: the kernel variants measured fastest on this device
    /// (one file per adapter, driver, CPU model and engine version). Default:
    /// $XDG_CACHE_HOME/huprior3r, else ~/.cache/huprior3r.
    #[arg(long, global = true, env = "HUPRIOR3R_TUNING_CACHE", value_name = "DIR", help_heading = DEVICE)]
    tuning_cache: Option<PathBuf>,
    /// Do not measure kernel variants the cache lacks (use each op's default variant instead).
    #[arg(long, global = true, env = "HUPRIOR3R_NO_AUTOTUNE", value_parser = clap::builder::BoolishValueParser::new(), help_heading = DEVICE)]
    no_autotune: bool,
    /// Give every graph node its own buffer (no buffer reuse): a debug switch for aliasing bugs.
    #[arg(long, global = true, env = "HUPRIOR3R_NO_REUSE", value_parser = clap::builder::BoolishValueParser::new(), help_heading = DEVICE)]
    no_reuse: bool,
    /// This program's messages on stderr at or above this level (`--quiet` lowers it to warn;
    /// dependencies log warnings only). RUST_LOG, when set, adds its own directives (e.g.
    /// RUST_LOG=wgpu_core=info).
    #[arg(long, global = true, default_value = "info", value_name = "LEVEL", help_heading = DEVICE,
          value_parser = clap::builder::PossibleValuesParser::new(["off", "error", "warn", "info", "debug", "trace"])
              .map(|s| s.parse::<log::LevelFilter>().expect("a listed level")))]
    log_level: log::LevelFilter,
    #[command(subcommand)]
    cmd: Cmd,
}

/// `--backend` values.
#[derive(ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
enum BackendArg {
    /// Vulkan (Linux, Windows, Android; lavapipe).
    #[value(alias = "vk")]
    Vulkan,
    /// Metal (macOS).
    Metal,
    /// Direct3D 12 (Windows).
    #[value(alias = "d3d12")]
    Dx12,
    /// OpenGL ES 3.1+ through EGL/WGL (refused, naming why, where it cannot run the kernels).
    #[value(alias = "gles")]
    Gl,
}

impl From<BackendArg> for Backend {
    fn from(b: BackendArg) -> Backend {
        match b {
            BackendArg::Vulkan => Backend::Vulkan,
            BackendArg::Metal => Backend::Metal,
            BackendArg::Dx12 => Backend::Dx12,
            BackendArg::Gl => Backend::Gl,
        }
    }
}

/// `--tuning` values.
#[derive(ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
enum TuningArg {
    /// Kernel variants for real GPUs.
    Gpu,
    /// Kernel variants for Mesa's lavapipe (CPU) Vulkan driver.
    #[value(alias = "cpu")]
    Lavapipe,
}

/// Weight storage on the device (`--dtype`).
#[derive(ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
enum DtypeArg {
    /// 32-bit floats (the checkpoint's values exactly when it is f32).
    F32,
    /// 16-bit floats, two per 32-bit word (half the weight memory and bandwidth).
    F16,
}

impl DtypeArg {
    fn dtype(self) -> DType {
        match self {
            DtypeArg::F32 => DType::F32,
            DtypeArg::F16 => DType::F16,
        }
    }
}

/// `--refine` values.
#[derive(ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
enum RefineArg {
    /// Refine when both views' people are small (docs/model.md §13).
    Auto,
    /// Always refine (the checkpoint must have the `ref.*` network).
    On,
    /// Never refine.
    Off,
}

impl From<RefineArg> for RefineMode {
    fn from(r: RefineArg) -> RefineMode {
        match r {
            RefineArg::Auto => RefineMode::Auto,
            RefineArg::On => RefineMode::On,
            RefineArg::Off => RefineMode::Off,
        }
    }
}

/// `--align-store` values.
#[derive(ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
enum StoreArg {
    /// Half precision: 8 bytes per pixel per view, coordinates to 2⁻¹² relative, faster.
    F16,
    /// f32: 16 bytes per pixel per view, exact.
    F32,
}

/// The standard formats `--export` writes.
#[derive(ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
enum ExportArg {
    /// scene.glb: binary glTF with the fused coloured points and a frustum per camera.
    Glb,
    /// cameras.txt, images.txt, points3D.txt: a COLMAP text model of the rgb_KKKK.png frames.
    Colmap,
    /// transforms.json: nerfstudio's cameras (OpenGL axes) for the rgb_KKKK.png frames.
    Nerfstudio,
}

impl From<ExportArg> for huprior3r::ExportFormat {
    fn from(a: ExportArg) -> Self {
        match a {
            ExportArg::Glb => huprior3r::ExportFormat::Glb,
            ExportArg::Colmap => huprior3r::ExportFormat::Colmap,
            ExportArg::Nerfstudio => huprior3r::ExportFormat::Nerfstudio,
        }
    }
}

#[derive(Subcommand)]
enum Cmd {
    /// Reconstruct a held-out synthetic human scene with the bundled tiny HuPrior3R (trained on
    /// such scenes) and score it beside the prior baselines (writes ./demo_out: the reconstruction,
    /// scene.glb, a contact sheet, a trajectory plot).
    Demo(DemoArgs),
    /// Reconstruct a folder of frames: pair graph → pairwise predictions (cached in OUT/cache,
    /// resumable) → CPU global alignment → depth, confidence, TUM poses, intrinsics, PLY clouds.
    Reconstruct(ReconstructArgs),
    /// Reconstruct one image pair: `OUT/pair.safetensors` (view1.pts3d, view1.conf,
    /// view2.pts3d_in_other_view, view2.conf), the same as .npy files, and depth/confidence PNGs.
    Pair(PairArgs),
    /// The hybrid depth prior of one image alone (docs/model.md §11): RANSAC alignment of the mono
    /// depth to the SMPL depth, both point maps at full and at network resolution, prior.json.
    Prior(PriorArgs),
    /// Generate synthetic human scenes (rooms, walking people, moving cameras) with ground truth
    /// and mono / SMPL depth priors, one folder per scene (docs/training.md §1).
    Synth(SynthArgs),
    /// Depth and pose metrics (MonST3R / Align3R / evo definitions) and dataset readers.
    Eval {
        #[command(subcommand)]
        cmd: huprior3r::eval::cli::EvalCmd,
    },
    /// List the adapters and print the chosen one's report (backend, features, limits, tuning).
    Info,
    /// Developer tools: kernel and pair benchmarks, kernel tuning, the self-test.
    Dev {
        #[command(subcommand)]
        cmd: DevCmd,
    },
    // The developer tools' old top-level names (scripts call them), hidden from --help.
    #[command(hide = true)]
    BenchOps(BenchOpsArgs),
    #[command(hide = true)]
    BenchPair(BenchPairArgs),
    #[command(hide = true)]
    Tune(TuneArgs),
    #[command(hide = true)]
    Selftest(SelftestArgs),
}

#[derive(Subcommand)]
enum DevCmd {
    /// Benchmark every kernel at the network's shapes (the op-case table's perf mode).
    BenchOps(BenchOpsArgs),
    /// Benchmark one pair with random weights: seconds per pair, slowest nodes, memory.
    BenchPair(BenchPairArgs),
    /// Measure the kernel variants for a network's shapes on this device now, print the table
    /// (every candidate's time, the choice) and store the choices in the tuning cache.
    Tune(TuneArgs),
    /// Run a small end-to-end graph on the device, check it against the CPU reference, and
    /// print its profile (by op and by node) and a Chrome trace.
    Selftest(SelftestArgs),
}

#[derive(clap::Args)]
struct DemoArgs {
    /// A HuPrior3R model (default: the tiny one built into this binary, trained on synthetic
    /// scenes; models/huprior3r_tiny_synth).
    #[arg(long)]
    model: Option<PathBuf>,
    /// Output folder (inputs/ and reconstruction/ in it).
    #[arg(short = 'o', long = "out", default_value = "demo_out")]
    out: PathBuf,
    /// Which scene of the held-out set (`huprior3r synth --seed 1000`; docs/training.md §3 scores
    /// scenes 0-7).
    #[arg(long, default_value_t = huprior3r::demo::DEFAULT_SCENE)]
    scene: usize,
    /// Frames rendered and reconstructed (≥ 3: the pose metrics need three poses; 12 is the
    /// held-out table's scene, another count draws another scene).
    #[arg(long, default_value_t = huprior3r::demo::HELDOUT_FRAMES)]
    frames: usize,
    /// Adam iterations of the global alignment.
    #[arg(long, default_value_t = 300)]
    align_iters: usize,
    /// No progress bars, warnings and errors only.
    #[arg(long)]
    quiet: bool,
    /// Do not write reconstruction/scene.glb.
    #[arg(long)]
    no_glb: bool,
    #[command(flatten)]
    outputs: OutputFlags,
}

#[derive(clap::Args)]
struct ReconstructArgs {
    /// A model folder (config.json + model.safetensors) or a .safetensors with a `config`
    /// metadata entry.
    #[arg(long)]
    model: PathBuf,
    /// Folder of PNG/JPEG frames (natural sort), or a video file (needs ffmpeg on PATH).
    #[arg(long)]
    frames: PathBuf,
    /// Output folder.
    #[arg(short = 'o', long = "out")]
    out: PathBuf,
    /// Pair graph: complete, swin-K, swinstride-K, logwin-K, oneref, oneref-mid (+ -noncyclic).
    #[arg(long, default_value = "swinstride-5-noncyclic")]
    graph: String,
    /// Every K-th frame.
    #[arg(long, default_value_t = 1, allow_negative_numbers = true, value_name = "K")]
    stride: usize,
    /// At most this many frames (after the stride; ≥ 2).
    #[arg(long, value_name = "N")]
    max_frames: Option<usize>,
    /// Preprocessing size (default: the model's img_size; 224 selects the square-crop rule).
    #[arg(long, value_name = "N")]
    image_size: Option<usize>,
    /// Weight storage on the device.
    #[arg(long, value_enum, default_value = "f32")]
    dtype: DtypeArg,
    /// Folder of per-frame mono depths (<frame stem>.npy / .png), for Align3R / HuPrior3R.
    #[arg(long, value_name = "DIR")]
    mono_depth: Option<PathBuf>,
    /// Folder of per-frame SMPL depths (<frame stem>.npy / .png; 0 = no body).
    #[arg(long, value_name = "DIR")]
    smpl_depth: Option<PathBuf>,
    /// JSON object {"<frame stem>": focal} of the SMPL focals (every frame needs an entry).
    #[arg(long, value_name = "FILE")]
    focals: Option<PathBuf>,
    /// The focal (pixels) of frames the --focals file has no entry for (each one is warned
    /// about and counted in summary.json); without it such a frame is an error.
    #[arg(long, allow_negative_numbers = true, value_name = "F")]
    default_focal: Option<f64>,
    #[command(flatten)]
    prior: PriorFlags,
    /// Adam iterations of the global alignment.
    #[arg(long, default_value_t = 300)]
    align_iters: usize,
    /// Stop the alignment after its initialisation.
    #[arg(long)]
    fast: bool,
    /// Precision of the alignment's prediction store.
    #[arg(long, value_enum, default_value = "f16")]
    align_store: StoreArg,
    /// No progress bars, warnings and errors only.
    #[arg(long)]
    quiet: bool,
    /// Uncached pairs run together as one batched graph (≥ 1; results do not depend on it).
    #[arg(long, default_value_t = 1, value_name = "N", alias = "batch")]
    batch_size: usize,
    /// Align in overlapping windows of N frames, chained by Sim(3) on the shared frames
    /// (docs/pipeline.md §10): memory then depends on the window, not the video. `auto`: windows of
    /// 40 sharing 10 past 100 frames, one global alignment below; `off`: always global.
    #[arg(long, default_value = "auto", value_name = "N|auto|off")]
    window: String,
    /// Frames consecutive windows share (with a numeric --window; default 10).
    #[arg(long, value_name = "K")]
    overlap: Option<usize>,
    #[command(flatten)]
    outputs: OutputFlags,
}

#[derive(clap::Args)]
struct PairArgs {
    /// A model folder (config.json + model.safetensors) or a .safetensors with a `config`
    /// metadata entry.
    #[arg(long)]
    model: PathBuf,
    /// The first view (PNG or JPEG): the frame the points are expressed in.
    img1: PathBuf,
    /// The second view (PNG or JPEG).
    img2: PathBuf,
    /// Output folder.
    #[arg(short = 'o', long = "out")]
    out: PathBuf,
    /// Also write the encoder output and every decoder layer's output of both views.
    #[arg(long)]
    dump_intermediates: bool,
    /// Weight storage on the device.
    #[arg(long, value_enum, default_value = "f32")]
    dtype: DtypeArg,
    /// Preprocessing size (default: the model's img_size; 224 selects the square-crop rule).
    #[arg(long, value_name = "N")]
    image_size: Option<usize>,
    /// Mono depth of each view (.npy, or 16-bit PNG with --depth-scale); for Align3R /
    /// HuPrior3R models.
    #[arg(long, num_args = 2, value_names = ["A", "B"])]
    mono_depth: Option<Vec<PathBuf>>,
    /// SMPL (body) depth of each view, 0 = no body; for HuPrior3R models.
    #[arg(long, num_args = 2, value_names = ["A", "B"])]
    smpl_depth: Option<Vec<PathBuf>>,
    /// SMPL focal (pixels, at the original resolution) of each view (default 200, Align3R's,
    /// with a warning).
    #[arg(long, num_args = 2, value_names = ["FA", "FB"], allow_negative_numbers = true)]
    focal: Option<Vec<f64>>,
    #[command(flatten)]
    prior: PriorFlags,
    #[command(flatten)]
    refine: RefineFlags,
}

#[derive(clap::Args)]
struct PriorArgs {
    /// The image (PNG or JPEG) the depth maps belong to.
    #[arg(long)]
    image: PathBuf,
    /// Its mono depth (.npy, or 16-bit PNG with --depth-scale).
    #[arg(long)]
    mono_depth: PathBuf,
    /// Its SMPL (body) depth, 0 = no body.
    #[arg(long)]
    smpl_depth: Option<PathBuf>,
    /// SMPL focal (pixels, at the original resolution; default 200, Align3R's, with a warning).
    #[arg(long, allow_negative_numbers = true, value_name = "F")]
    focal: Option<f64>,
    /// Network size the maps are resized to (as the image would be).
    #[arg(long, default_value_t = 512, value_name = "N")]
    image_size: usize,
    #[command(flatten)]
    prior: PriorFlags,
    /// Output folder.
    #[arg(short = 'o', long = "out")]
    out: PathBuf,
}

#[derive(clap::Args)]
struct BenchOpsArgs {
    /// Only cases whose name contains this.
    #[arg(long)]
    filter: Option<String>,
    /// Timed iterations per case.
    #[arg(long, default_value_t = 5)]
    iters: usize,
    /// Also write the results as JSON (with the roofline and each case's fractions of it).
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
    /// Skip measuring the device's roofline (FMA peak, read bandwidth) at start-up.
    #[arg(long)]
    no_roofline: bool,
}

/// The random-weight network the dev benchmarks build: preset, input size, weight type.
#[derive(clap::Args)]
struct PresetArgs {
    /// Architecture preset.
    #[arg(long, default_value = "dust3r_224_linear", value_parser = clap::builder::PossibleValuesParser::new(PRESETS))]
    preset: String,
    /// Image size as WxH.
    #[arg(long, default_value = "224x224")]
    size: String,
    /// Weight storage on the device.
    #[arg(long, value_enum, default_value = "f32")]
    dtype: DtypeArg,
}

#[derive(clap::Args)]
struct BenchPairArgs {
    #[command(flatten)]
    net: PresetArgs,
    /// Timed steady-state pairs.
    #[arg(long, default_value_t = 1)]
    iters: usize,
    /// Nodes in the profile table.
    #[arg(long, default_value_t = 10)]
    top: usize,
    /// Also time this many pairs per run through the batched graph (seconds per pair next to
    /// the single-pair number).
    #[arg(long, default_value_t = 1, value_name = "N", alias = "batch")]
    batch_size: usize,
    /// Measure the device's roofline first and give the profile's %FMA-peak and %bandwidth.
    #[arg(long)]
    roofline: bool,
}

#[derive(clap::Args)]
struct SynthArgs {
    /// Output folder (scene_0000, scene_0001, … and synth.json in it).
    #[arg(short = 'o', long = "out")]
    out: PathBuf,
    /// Number of scenes.
    #[arg(long, default_value_t = 1)]
    scenes: usize,
    /// Frames per scene (10 per second).
    #[arg(long, default_value_t = 20)]
    frames: usize,
    /// Frame size as WxH.
    #[arg(long, default_value = "128x96")]
    size: String,
    /// The set's seed (scene i depends on the seed and i only).
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

#[derive(clap::Args)]
struct TuneArgs {
    #[command(flatten)]
    net: PresetArgs,
    /// Also tune the batched graph of this many pairs.
    #[arg(long, default_value_t = 1, value_name = "N", alias = "batch")]
    batch_size: usize,
    /// Re-measure keys the cache already holds.
    #[arg(long)]
    force: bool,
}

#[derive(clap::Args)]
struct SelftestArgs {
    /// Where to write trace.json.
    #[arg(short = 'o', long = "out", default_value = "selftest_out")]
    out: PathBuf,
    /// Measure the device's roofline first and give the profile's %FMA-peak and %bandwidth.
    #[arg(long)]
    roofline: bool,
}

/// What a reconstruction writes beyond its fixed outputs (docs/pipeline.md §7.3).
#[derive(clap::Args, Clone)]
struct OutputFlags {
    /// Points whose confidence exceeds this go into the PLY clouds and the GLB (default 3, the
    /// alignment's threshold; recorded in summary.json as config.min_conf).
    #[arg(long, value_name = "CONF", allow_negative_numbers = true)]
    min_conf: Option<f64>,
    /// Standard formats to write too, comma-separated.
    #[arg(long, value_enum, value_delimiter = ',', value_name = "FORMAT")]
    export: Vec<ExportArg>,
    /// Write OUT/scene.glb (the same as --export glb).
    #[arg(long)]
    glb: bool,
    /// Also write depth_KKKK_input.npy / .png: depth resampled to the original frame size (NaN / 0
    /// where the preprocessing cropped the frame).
    #[arg(long)]
    depth_at_input_res: bool,
}

impl OutputFlags {
    fn options(&self) -> huprior3r::OutputOptions {
        let mut o = huprior3r::OutputOptions {
            min_conf: self.min_conf,
            depth_at_input_res: self.depth_at_input_res,
            ..Default::default()
        };
        for f in &self.export {
            o = o.with((*f).into());
        }
        if self.glb {
            o = o.with(huprior3r::ExportFormat::Glb);
        }
        o
    }
}

/// Options shared by the commands that build depth priors.
#[derive(clap::Args, Clone)]
struct PriorFlags {
    /// Multiplier of depth values (required for PNG depth maps).
    #[arg(long, allow_negative_numbers = true, value_name = "S")]
    depth_scale: Option<f64>,
    /// Resize depth maps whose size differs from their image (bilinear) instead of failing.
    #[arg(long)]
    resize_priors: bool,
    /// RANSAC iterations of the mono-to-SMPL scale/shift fit (≥ 1).
    #[arg(long, default_value_t = 1000, value_name = "N")]
    ransac_iters: usize,
    /// RANSAC inlier threshold, in SMPL depth units (metres).
    #[arg(long, default_value_t = 0.001, allow_negative_numbers = true, value_name = "TAU")]
    ransac_tau: f64,
    /// Seed of the RANSAC sampler.
    #[arg(long, default_value_t = 0, value_name = "SEED")]
    ransac_seed: u64,
}

/// The human-centric refinement's flags (`pair` only: `reconstruct` runs no refinement).
#[derive(clap::Args, Clone)]
struct RefineFlags {
    /// Human-centric refinement of the people's regions (checkpoints with `ref.*` tensors).
    #[arg(long, value_enum, default_value = "auto")]
    refine: RefineArg,
    /// Refinement triggers when the mask box covers less than this fraction of the frame.
    #[arg(long, default_value_t = 0.25, allow_negative_numbers = true, value_name = "F")]
    refine_area_frac: f64,
    /// Crop margin, as a fraction of the mask box size per axis.
    #[arg(long, default_value_t = 0.1, allow_negative_numbers = true, value_name = "F")]
    refine_margin: f64,
    /// Dilation radius (network pixels) of the paste-back mask.
    #[arg(long, default_value_t = 2, value_name = "PX")]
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

/// The device options the CLI maps from `--adapter` / `--backend` / `--tuning` (or their
/// environment variables).
fn device_options(cli: &Cli) -> Result<DeviceOptions> {
    Ok(DeviceOptions {
        adapter: cli.adapter.clone().filter(|a| !a.is_empty()),
        backend: cli.backend.map(Backend::from),
        tuning: cli.tuning.map(|t| match t {
            TuningArg::Gpu => Tuning::Gpu,
            TuningArg::Lavapipe => Tuning::Lavapipe,
        }),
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

fn parse_size(size: &str) -> Result<(usize, usize)> {
    huprior3r::validate::size_wxh("--size", size)
}

/// `huprior3r dev tune`: measures every tunable kernel of the preset's pair (and batched) graph.
fn tune(cli: &Cli, a: &TuneArgs) -> Result<()> {
    let cfg = Config::preset(&a.net.preset)?;
    let dtype = a.net.dtype.dtype();
    let (w, h) = parse_size(&a.net.size)?;
    if a.batch_size == 0 {
        return Err(Error::Usage("--batch-size must be at least 1".into()));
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
    if a.batch_size > 1 {
        graphs.push(model.build_batched((h, w), (h, w), a.batch_size)?);
    }
    let mut measured = Vec::new();
    for g in &graphs {
        measured.extend(huprior3r_engine::tune::tune_graph(&dev, g, a.force)?);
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

/// One line naming the device (the full report is `huprior3r info`'s).
fn device_line(dev: &Device) -> String {
    let i = dev.info();
    format!(
        "device: {} ({:?}, {:?}), tuning {}",
        i.name,
        i.backend,
        i.device_type,
        dev.tuning().name()
    )
}

/// Said before the first graph runs: compiling its kernels is most of a short job's time.
fn say_compiling() {
    log::info!("compiling kernels (slowest on the first run on this machine: the driver caches them on disk)");
}

/// Loads a model and applies the CLI's executor switches (`--no-reuse`).
fn load_model(cli: &Cli, dev: &Device, path: &Path, opts: LoadOptions) -> Result<Network> {
    let mut m = Network::load(dev, path, opts)?;
    if cli.no_reuse {
        m.set_exec_options(huprior3r_engine::ExecOptions {
            reuse: false,
            ..Default::default()
        });
    }
    Ok(m)
}

fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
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
    let backend = cli.backend.map(Backend::from);
    let ads = list_adapters_on(backend)?;
    let compiled: Vec<&str> = Backend::ALL.iter().filter(|b| b.compiled()).map(|b| b.name()).collect();
    println!(
        "backends compiled in: {} (searched: {})",
        compiled.join(", "),
        backend.map_or("the default ones", |b| b.name())
    );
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

fn bench_ops(cli: &Cli, a: &BenchOpsArgs) -> Result<()> {
    let dev = device(cli)?;
    let cpu = huprior3r::bench::cpu_description();
    println!("cpu: {cpu}");
    println!(
        "adapter: {} ({:?}, {:?}), tuning {}",
        dev.info().name,
        dev.info().backend,
        dev.info().device_type,
        dev.tuning().name()
    );
    let roof = if a.no_roofline {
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
    let results = bench_table(&dev, a.filter.as_deref(), a.iters, |r| match &roof {
        Some(x) => println!("{}", r.row_vs_roofline(x)),
        None => println!("{}", r.row()),
    })?;
    if let Some(p) = &a.json {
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

fn selftest(cli: &Cli, a: &SelftestArgs) -> Result<()> {
    let dev = device(cli)?;
    print!("{}", dev.report());
    let roof = a.roofline.then(|| measure_roofline(&dev)).transpose()?;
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
    let trace = a.out.join("trace.json");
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
fn pair_options(a: &PairArgs) -> PairOptions {
    let mut o = PairOptions::default()
        .dump_intermediates(a.dump_intermediates)
        .refine(a.refine.refine.into())
        .refine_params(RefineParams {
            area_frac: a.refine.refine_area_frac,
            margin: a.refine.refine_margin,
            dilate: a.refine.refine_dilate,
            ..RefineParams::default()
        })
        .prior(a.prior.options());
    o.image_size = a.image_size;
    o
}

fn warn_default_focal(what: &str) {
    log::warn!(
        "no --focal: {what} SMPL focal is {} px (Align3R's default for Depth Anything); pass --focal for your camera",
        huprior3r::DEFAULT_FOCAL
    );
}

fn pair(cli: &Cli, a: &PairArgs) -> Result<()> {
    let priors = pair_priors(&a.mono_depth, &a.smpl_depth, &a.focal)?;
    let opts = pair_options(a);
    let dtype = a.dtype.dtype();
    huprior3r::pair::preflight(&a.model, [&a.img1, &a.img2], &a.out, priors.as_ref(), &opts)?;
    if priors.is_some() && a.focal.is_none() {
        warn_default_focal("each view's");
    }
    let dev = device(cli)?;
    let t = std::time::Instant::now();
    let m = load_model(
        cli,
        &dev,
        &a.model,
        LoadOptions {
            dtype,
            keep_host: false,
        },
    )?;
    println!(
        "model {} ({} head, {:.1} MB of {} weights) loaded in {:.2} s on {} ({:?})",
        a.model.display(),
        m.cfg.head_type.name(),
        m.weight_bytes as f64 / 1e6,
        dtype.name(),
        t.elapsed().as_secs_f64(),
        dev.info().name,
        dev.info().backend
    );
    say_compiling();
    let r = huprior3r::pair_files(&m, &a.img1, &a.img2, priors.as_ref(), &opts)?;
    r.write(&a.out)?;
    print!("{}", r.summary());
    println!("wrote {}", a.out.display());
    Ok(())
}

fn bench_pair(cli: &Cli, a: &BenchPairArgs) -> Result<()> {
    if a.batch_size == 0 {
        return Err(Error::Input {
            name: "--batch-size".into(),
            msg: "must be at least 1".into(),
        });
    }
    let cfg = Config::preset(&a.net.preset)?;
    let dtype = a.net.dtype.dtype();
    let (w, h) = parse_size(&a.net.size)?;
    let dev = device(cli)?;
    println!(
        "adapter: {} ({:?}, {:?}), tuning {}; preset {}",
        dev.info().name,
        dev.info().backend,
        dev.info().device_type,
        dev.tuning().name(),
        a.net.preset
    );
    println!("cpu: {}", huprior3r::bench::cpu_description());
    let roof = a.roofline.then(|| measure_roofline(&dev)).transpose()?;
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
        a.iters,
        a.top,
        a.batch_size,
        roof.as_ref(),
    )?;
    print!("{r}");
    Ok(())
}

fn demo(cli: &Cli, a: &DemoArgs) -> Result<()> {
    huprior3r::demo::check_demo_args(&a.out, a.frames)?;
    let mut outputs = a.outputs.options();
    if !a.no_glb {
        outputs = outputs.with(huprior3r::ExportFormat::Glb);
    } else if a.outputs.glb || a.outputs.export.contains(&ExportArg::Glb) {
        return Err(Error::Usage("--no-glb contradicts --glb / --export glb".into()));
    }
    outputs.check()?;
    let (path, bundled) = match &a.model {
        Some(p) => (p.clone(), false),
        None => (huprior3r::demo::bundled_model(default_tuning_cache().as_deref())?, true),
    };
    huprior3r::validate::model_path(&path)?;
    let dev = device(cli)?;
    println!("{}", device_line(&dev));
    let m = load_model(cli, &dev, &path, LoadOptions::default())?;
    if bundled {
        println!(
            "model: {} (unpacked in {})",
            huprior3r::demo::BUNDLED_NOTE,
            path.display()
        );
    } else {
        println!("model {} ({} head)", path.display(), m.cfg.head_type.name());
    }
    say_compiling();
    let opts = huprior3r::demo::DemoOptions {
        scene: a.scene,
        quiet: a.quiet,
        outputs,
        ..huprior3r::demo::DemoOptions::new(a.frames, a.align_iters)
    };
    println!("{}", huprior3r::demo::run_demo_with(&m, Some(&path), &a.out, &opts)?);
    Ok(())
}

/// `--window N|auto|off` and `--overlap K`.
fn windowing(window: &str, overlap: Option<usize>) -> Result<huprior3r::reconstruct::Windowing> {
    use huprior3r::reconstruct::{Windowing, AUTO_OVERLAP};
    let w = match window {
        "auto" => Windowing::Auto,
        "off" => Windowing::Off,
        n => Windowing::Fixed {
            window: n
                .parse()
                .map_err(|_| Error::Usage(format!("--window `{n}`: expected a number of frames, auto or off")))?,
            overlap: overlap.unwrap_or(AUTO_OVERLAP),
        },
    };
    if overlap.is_some() && !matches!(w, Windowing::Fixed { .. }) {
        return Err(Error::Usage("--overlap needs a numeric --window".into()));
    }
    Ok(w)
}

fn reconstruct(cli: &Cli, a: &ReconstructArgs) -> Result<()> {
    let mut opts = huprior3r::ReconstructOptions::new(&a.frames, &a.out)
        .graph(a.graph.clone())
        .align(huprior3r_geometry::align::AlignOptions {
            iters: a.align_iters,
            fast_init_only: a.fast,
            store: match a.align_store {
                StoreArg::F16 => PointStore::F16,
                StoreArg::F32 => PointStore::F32,
            },
            ..Default::default()
        })
        .quiet(a.quiet)
        .batch_size(a.batch_size)
        .windowing(windowing(&a.window, a.overlap)?);
    opts.stride = a.stride;
    opts.max_frames = a.max_frames;
    opts.image_size = a.image_size;
    opts.model_path = Some(a.model.clone());
    opts.priors = match &a.mono_depth {
        Some(d) => Some(huprior3r::FramePriors {
            mono_dir: d.clone(),
            smpl_dir: a.smpl_depth.clone(),
            focals: a.focals.clone(),
            default_focal: a.default_focal,
            opts: a.prior.options(),
        }),
        None if a.smpl_depth.is_some() || a.focals.is_some() || a.default_focal.is_some() => {
            return Err(Error::Usage(
                "--smpl-depth / --focals / --default-focal need --mono-depth".into(),
            ))
        }
        None => None,
    };
    // everything that can be checked without the model, before the device opens
    let out_opts = a.outputs.options();
    out_opts.check()?;
    huprior3r::reconstruct::preflight(&opts)?;
    huprior3r::validate::model_path(&a.model)?;
    let dev = device(cli)?;
    let m = load_model(
        cli,
        &dev,
        &a.model,
        LoadOptions {
            dtype: a.dtype.dtype(),
            keep_host: false,
        },
    )?;
    log::info!("{}", device_line(&dev));
    say_compiling();
    println!("{}", huprior3r::reconstruct_with(&m, &opts, &out_opts)?.summary());
    Ok(())
}

fn prior(a: &PriorArgs) -> Result<()> {
    let files = ViewPriorFiles {
        mono: a.mono_depth.clone(),
        smpl: a.smpl_depth.clone(),
        focal: a.focal,
    };
    if a.focal.is_none() {
        warn_default_focal("the");
    }
    huprior3r::prior_job::run_prior_job(&a.image, &files, a.image_size, &a.prior.options(), &a.out)
        .map(|s| println!("{s}"))
}

fn run_dev(cli: &Cli, cmd: &DevCmd) -> Result<()> {
    match cmd {
        DevCmd::BenchOps(a) => bench_ops(cli, a),
        DevCmd::BenchPair(a) => bench_pair(cli, a),
        DevCmd::Tune(a) => tune(cli, a),
        DevCmd::Selftest(a) => selftest(cli, a),
    }
}

fn main() -> ExitCode {
    // Mesa's device-select Vulkan layer prints "XDG_RUNTIME_DIR is invalid" on every instance
    // when the variable is unset (headless runs, CI); it only reorders adapters, which we rank
    // ourselves. Set before anything can create a Vulkan instance, and only if the user did not.
    if std::env::var_os("NODEVICE_SELECT").is_none() {
        std::env::set_var("NODEVICE_SELECT", "1");
    }
    // an empty HUPRIOR3R_TUNING / HUPRIOR3R_BACKEND means "unset", as it always has
    for var in ["HUPRIOR3R_TUNING", "HUPRIOR3R_BACKEND"] {
        if std::env::var_os(var).is_some_and(|v| v.is_empty()) {
            std::env::remove_var(var);
        }
    }
    let cli = Cli::parse();
    let quiet = matches!(&cli.cmd, Cmd::Reconstruct(ReconstructArgs { quiet: true, .. }))
        || matches!(&cli.cmd, Cmd::Demo(DemoArgs { quiet: true, .. }));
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
        Cmd::Dev { cmd } => run_dev(&cli, cmd),
        Cmd::BenchOps(a) => bench_ops(&cli, a),
        Cmd::BenchPair(a) => bench_pair(&cli, a),
        Cmd::Tune(a) => tune(&cli, a),
        Cmd::Selftest(a) => selftest(&cli, a),
        Cmd::Pair(a) => pair(&cli, a),
        Cmd::Demo(a) => demo(&cli, a),
        Cmd::Reconstruct(a) => reconstruct(&cli, a),
        Cmd::Prior(a) => prior(a),
        Cmd::Synth(a) => huprior3r::synth::parse_size(&a.size).and_then(|(w, h)| {
            let o = huprior3r::synth::SynthOptions {
                out: a.out.clone(),
                scenes: a.scenes,
                frames: a.frames,
                w,
                h,
                seed: a.seed,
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
