//! `huprior3r reconstruct`: a folder of frames → pair graph → pairwise network predictions (cached
//! on disk, so a re-run resumes) → CPU global alignment → per-frame depth, confidence, poses,
//! intrinsics and point clouds, written all-or-nothing.
//!
//! Outputs in `OUT/` (frame k = the k-th frame after natural sort, stride and max-frames):
//! - `depth_KKKK.npy` (f32 `[H, W]`, alignment units), `depth_KKKK.png` (16-bit, value =
//!   round(depth / `DEPTH_PNG_SCALE`), i.e. depth = value × 0.001), `depth_KKKK_preview.png`;
//! - `conf_KKKK.npy` (f32 `[H, W]`, the alignment's per-pixel confidence), `conf_KKKK_preview.png`;
//! - `poses_tum.txt`: camera-to-world poses, one line per frame in TUM order
//!   `timestamp tx ty tz qx qy qz qw` (timestamp = the frame stems when all are increasing
//!   numbers, else the frame index), OpenCV camera axes;
//! - `intrinsics.json` (per frame fx, fy, cx, cy and K at network resolution, its width and height,
//!   and the resize scale and crop offset to the original frame, with K there);
//! - `cloud_KKKK.ply` and `fused.ply`: binary little-endian PLY, x y z float + RGB + confidence,
//!   pixels whose confidence exceeds `--min-conf` (default the alignment's `min_conf_thr`);
//! - `rgb_KKKK.png`: the network-resolution input frame;
//! - with [`OutputOptions`]: `scene.glb`, the COLMAP and nerfstudio camera files,
//!   `depth_KKKK_input.npy` / `.png` at the original frame size (docs/pipeline.md §7.3);
//! - `summary.json`: model, frames, pair graph, config (`batch_size`), timings, per-frame prior
//!   reports.
//!
//! `OUT/cache/pair_IIIII_JJJJJ.safetensors` holds each directed pair's prediction.

use std::cmp::Ordering;
use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::error::{to_json, Error, Result};
use crate::export::{CloudSample, ExportFrame, InputMapping, OutputOptions};
use crate::out_dir::OutputLock;
use crate::outputs::{
    conf_preview_png, depth_preview_png, write_npy, write_ply_with_confidence, write_rgb_png, FileWriter,
};
use crate::pair::prediction;
use crate::pair_walk::{FrameInput, PairCounts, PairRunner};
use crate::parallel::parallel_map;
use crate::preprocess::{load_image, Preprocessed};
use crate::prior_job::{prepare_view, report_json, PriorOptions, ViewPriorFiles};
use huprior3r_core::HostTensor;
use huprior3r_geometry::align::{rot_to_quat, AlignOptions, Aligner, Alignment, PairGraph, WindowChain, WindowPlan};
use huprior3r_model::Network;

/// 16-bit depth PNGs store depth / this.
pub const DEPTH_PNG_SCALE: f64 = 0.001;

/// Per-frame prior files: `<stem>.npy` or `<stem>.png` in each folder, focals from a JSON object
/// `{ "<stem>": focal, … }`. A frame without an entry is an error naming the file and the frame,
/// unless `default_focal` is set (then that frame uses it, with a warning, and the summary counts
/// it).
#[derive(Clone, Debug)]
pub struct FramePriors {
    /// The folder of mono depths.
    pub mono_dir: PathBuf,
    /// The folder of SMPL depths; `None`: no human prior.
    pub smpl_dir: Option<PathBuf>,
    /// The JSON object of SMPL focals; `None`: `default_focal`, else [`crate::DEFAULT_FOCAL`],
    /// for every frame.
    pub focals: Option<PathBuf>,
    /// The focal of the frames `focals` has no entry for (`--default-focal`); `None`: such a
    /// frame is an error.
    pub default_focal: Option<f64>,
    /// How the depth files are read and aligned.
    pub opts: PriorOptions,
}

impl FramePriors {
    /// Mono depths from `mono_dir`, no SMPL depths, default focals and options.
    pub fn new(mono_dir: impl Into<PathBuf>) -> FramePriors {
        FramePriors {
            mono_dir: mono_dir.into(),
            smpl_dir: None,
            focals: None,
            default_focal: None,
            opts: PriorOptions::default(),
        }
    }
}

/// What to reconstruct and how. [`ReconstructOptions::new`] gives the CLI's defaults; set fields
/// or use the builder methods.
#[derive(Clone, Debug)]
#[non_exhaustive]
pub struct ReconstructOptions {
    /// A folder of frames, or a video file (decoded with `ffmpeg` into `OUT/video_frames`).
    pub frames: PathBuf,
    /// Explicit frame files (used instead of listing `frames`; stride and max-frames still apply).
    pub frame_list: Option<Vec<PathBuf>>,
    /// The output folder (created; its `cache/` makes a re-run resume).
    pub out: PathBuf,
    /// The model's folder or file, whose weights' digest is part of the cache key; `None`: only
    /// the model's config and dtype identify it (docs/pipeline.md §1.4).
    pub model_path: Option<PathBuf>,
    /// Pair graph (docs/pipeline.md §1), e.g. `swinstride-5-noncyclic`, `complete`, `oneref`.
    pub graph: String,
    /// Every `stride`-th frame.
    pub stride: usize,
    /// At most this many frames (after the stride).
    pub max_frames: Option<usize>,
    /// Preprocessing size; `None`: the model's `img_size`.
    pub image_size: Option<usize>,
    /// Per-frame depth priors (required exactly when the model has a prior branch).
    pub priors: Option<FramePriors>,
    /// The global alignment's options.
    pub align: AlignOptions,
    /// No progress bars.
    pub quiet: bool,
    /// Uncached pairs run together as one batched graph ([`Network::pairs_batched`]), ≥ 1; only
    /// one batch of predictions is held at a time. The results do not depend on it.
    pub batch_size: usize,
    /// Global or windowed alignment ([`Windowing::Auto`]: windowed past [`AUTO_WINDOW_FRAMES`]).
    pub windowing: Windowing,
}

impl ReconstructOptions {
    /// The frames of `frames` (a folder or a video) into `out`, with the CLI's defaults: pair graph
    /// `swinstride-5-noncyclic`, every frame, the model's image size, no priors, the default
    /// alignment, progress bars, batch size 1.
    pub fn new(frames: impl Into<PathBuf>, out: impl Into<PathBuf>) -> ReconstructOptions {
        ReconstructOptions {
            frames: frames.into(),
            frame_list: None,
            out: out.into(),
            model_path: None,
            graph: "swinstride-5-noncyclic".into(),
            stride: 1,
            max_frames: None,
            image_size: None,
            priors: None,
            align: AlignOptions::default(),
            quiet: false,
            batch_size: 1,
            windowing: Windowing::Auto,
        }
    }
    /// Sets [`ReconstructOptions::graph`].
    pub fn graph(mut self, graph: impl Into<String>) -> Self {
        self.graph = graph.into();
        self
    }
    /// Sets [`ReconstructOptions::image_size`].
    pub fn image_size(mut self, size: usize) -> Self {
        self.image_size = Some(size);
        self
    }
    /// Sets [`ReconstructOptions::priors`].
    pub fn priors(mut self, priors: FramePriors) -> Self {
        self.priors = Some(priors);
        self
    }
    /// Sets [`ReconstructOptions::align`].
    pub fn align(mut self, align: AlignOptions) -> Self {
        self.align = align;
        self
    }
    /// Sets [`ReconstructOptions::quiet`].
    pub fn quiet(mut self, quiet: bool) -> Self {
        self.quiet = quiet;
        self
    }
    /// Sets [`ReconstructOptions::batch_size`].
    pub fn batch_size(mut self, n: usize) -> Self {
        self.batch_size = n;
        self
    }
    /// Sets [`ReconstructOptions::windowing`].
    pub fn windowing(mut self, windowing: Windowing) -> Self {
        self.windowing = windowing;
        self
    }
}

/// Whether [`reconstruct`] aligns the video in overlapping windows (docs/pipeline.md §10).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Windowing {
    /// Windows of [`AUTO_WINDOW`] frames sharing [`AUTO_OVERLAP`] when the video has more than
    /// [`AUTO_WINDOW_FRAMES`] frames; one global alignment otherwise.
    Auto,
    /// One global alignment, whatever the length.
    Off,
    /// Windows of `window` frames, consecutive ones sharing `overlap`.
    Fixed {
        /// Frames per window.
        window: usize,
        /// Frames consecutive windows share.
        overlap: usize,
    },
}

/// Past this many frames [`Windowing::Auto`] aligns in windows (docs/pipeline.md §10 has the
/// measurements behind the three numbers).
pub const AUTO_WINDOW_FRAMES: usize = 100;
/// [`Windowing::Auto`]'s frames per window.
pub const AUTO_WINDOW: usize = 40;
/// [`Windowing::Auto`]'s frames shared by consecutive windows.
pub const AUTO_OVERLAP: usize = 10;
/// Every `max(4, H·W / CHAIN_PIXELS)`-th pixel of each shared frame enters the chaining and the
/// pose graph: at most ~4096 per frame past 128×128 — plenty for a Sim(3), and a long 512×288
/// video's hundreds of shared views stay at ~80 KB each.
const CHAIN_PIXELS: usize = 4096;
/// At most this many block-descent sweeps of the windows' pose graph.
const POSE_GRAPH_SWEEPS: usize = 50;

/// The window plan of `n` frames, `None` for one global alignment.
pub fn window_plan(windowing: Windowing, n: usize) -> Result<Option<WindowPlan>> {
    match windowing {
        Windowing::Off => Ok(None),
        Windowing::Auto if n <= AUTO_WINDOW_FRAMES => Ok(None),
        Windowing::Auto => WindowPlan::new(n, AUTO_WINDOW, AUTO_OVERLAP)
            .map(Some)
            .map_err(bad_flag),
        Windowing::Fixed { window, overlap } => {
            let p = WindowPlan::new(n, window, overlap).map_err(bad_flag)?;
            Ok((p.windows.len() > 1).then_some(p))
        }
    }
}

/// A window plan's refusal is about the user's flags (`--window`, `--overlap`, the graph), not a
/// geometry failure: it is reported as bad input.
fn bad_flag(e: huprior3r_geometry::Error) -> Error {
    match e {
        huprior3r_geometry::Error::Input { name, msg } => Error::Input { name, msg },
        other => other.into(),
    }
}

/// What the whole run keeps of every frame: the digest of its network input and priors (the
/// pair cache's key; a window that decodes the frame again checks it), its colours at network
/// resolution and its original size.
struct KeptFrame {
    digest: [u8; 32],
    rgb: Vec<[u8; 3]>,
    original: (usize, usize),
}

/// The cloud of one frame: pixels whose confidence exceeds `min_conf` and whose world point
/// `c2w · [D(u−cx)/fx, D(v−cy)/fy, D]` is finite.
fn cloud_samples(
    depth: &[f32],
    conf: &[f32],
    rgb: &[[u8; 3]],
    c2w: &[[f64; 4]; 4],
    k: &[[f64; 3]; 3],
    w: usize,
    min_conf: f64,
) -> Vec<CloudSample> {
    let (fx, fy, cx, cy) = (k[0][0], k[1][1], k[0][2], k[1][2]);
    (0..depth.len())
        .filter(|&px| conf[px] as f64 > min_conf)
        .filter_map(|px| {
            let d = depth[px] as f64;
            let c = [d * ((px % w) as f64 - cx) / fx, d * ((px / w) as f64 - cy) / fy, d];
            let mut pos = [0f32; 3];
            for (r, v) in pos.iter_mut().enumerate() {
                *v = (c2w[r][0] * c[0] + c2w[r][1] * c[1] + c2w[r][2] * c[2] + c2w[r][3]) as f32;
            }
            pos.iter().all(|x| x.is_finite()).then_some(CloudSample {
                px: px as u32,
                pos,
                rgb: rgb[px],
                conf: conf[px],
            })
        })
        .collect()
}

/// A coloured point of a cloud: world position and RGB.
pub type CloudPoint = ([f32; 3], [u8; 3]);

/// Wall-clock seconds of a reconstruction's phases.
#[derive(Clone, Copy, Debug, Default)]
pub struct ReconstructTimings {
    /// Pairwise predictions (cache reads included).
    pub inference_s: f64,
    /// The global alignment.
    pub alignment_s: f64,
    /// Writing the outputs.
    pub output_s: f64,
    /// Everything, image reading and priors included.
    pub total_s: f64,
}

/// A finished reconstruction: per-frame results (frame k = the k-th frame after sort, stride and
/// max-frames), how it ran, and what it wrote.
#[derive(Clone, Debug)]
#[non_exhaustive]
pub struct Reconstruction {
    /// The frame files.
    pub frames: Vec<PathBuf>,
    /// `(H, W)` at network resolution (every result map's size).
    pub network_hw: (usize, usize),
    /// Directed pairs of the pair graph.
    pub pairs: usize,
    /// Pairs run through the network.
    pub pairs_computed: usize,
    /// Pairs read from `OUT/cache`.
    pub pairs_cached: usize,
    /// Cache files made from other inputs or options, recomputed.
    pub cache_stale: usize,
    /// Cache files that did not read back or failed their checksum, recomputed.
    pub cache_damaged: usize,
    /// Why the alignment is taken to have diverged (see [`divergence`]); `None`: it did not.
    pub divergence: Option<String>,
    /// Depth maps `[H, W]`, alignment units.
    pub depths: Vec<HostTensor>,
    /// The alignment's per-pixel confidence `[H, W]`.
    pub confidences: Vec<HostTensor>,
    /// Camera-to-world, OpenCV camera axes, row-major 4×4.
    pub poses_c2w: Vec<[[f64; 4]; 4]>,
    /// Intrinsics K at network resolution.
    pub intrinsics: Vec<[[f64; 3]; 3]>,
    /// Per frame, the network input's colour of every pixel (row-major `H·W`).
    pub colours: Vec<Vec<[u8; 3]>>,
    /// The clouds' confidence threshold (`--min-conf`, else the alignment's `min_conf_thr`).
    pub min_conf: f64,
    /// The alignment's loss at its initialisation and after its last iteration.
    pub loss: (f64, f64),
    /// Where the time went.
    pub timings: ReconstructTimings,
    /// Peak resident set of the process at the end, bytes.
    pub peak_rss_bytes: u64,
    /// The output folder.
    pub out: PathBuf,
    /// The files written into it (the pair cache aside).
    pub files: Vec<PathBuf>,
}

impl Reconstruction {
    /// Frame k's cloud: the world points whose confidence exceeds the clouds' threshold, with their
    /// colour and confidence (what `cloud_KKKK.ply` holds; computed on demand, so a long video's
    /// points are never all in memory).
    pub fn cloud(&self, k: usize) -> Vec<CloudSample> {
        let w = self.network_hw.1;
        cloud_samples(
            &self.depths[k].data,
            &self.confidences[k].data,
            &self.colours[k],
            &self.poses_c2w[k],
            &self.intrinsics[k],
            w,
            self.min_conf,
        )
    }

    /// The console summary: sizes, pair counts, timings, memory, and where the results are.
    pub fn summary(&self) -> String {
        let (h, w) = self.network_hw;
        let n = self.frames.len();
        let t = &self.timings;
        let mut notes = String::new();
        if self.cache_stale + self.cache_damaged > 0 {
            notes.push_str(&format!(
                "\ncache: {} pair(s) made from other inputs and {} damaged were recomputed",
                self.cache_stale, self.cache_damaged
            ));
        }
        if let Some(d) = &self.divergence {
            notes.push_str(&format!("\nwarning: the alignment diverged ({d})"));
        }
        format!(
            "{n} frames {w}×{h}, {} pairs ({} computed, {} cached): inference {:.2} s, alignment {:.2} s, output {:.2} s, total {:.2} s ({:.3} s per frame), peak RSS {:.1} MB{notes}\nwrote {}",
            self.pairs,
            self.pairs_computed,
            self.pairs_cached,
            t.inference_s,
            t.alignment_s,
            t.output_s,
            t.total_s,
            t.total_s / n as f64,
            self.peak_rss_bytes as f64 / 1e6,
            self.out.display()
        )
    }
}

/// Natural order: digit runs compare as numbers (`f2` < `f10`).
pub fn natural_cmp(a: &str, b: &str) -> Ordering {
    let (mut x, mut y) = (a.chars().peekable(), b.chars().peekable());
    loop {
        match (x.peek().copied(), y.peek().copied()) {
            (None, None) => return Ordering::Equal,
            (None, _) => return Ordering::Less,
            (_, None) => return Ordering::Greater,
            (Some(c), Some(d)) if c.is_ascii_digit() && d.is_ascii_digit() => {
                let mut na = String::new();
                while let Some(c) = x.peek().copied().filter(char::is_ascii_digit) {
                    na.push(c);
                    x.next();
                }
                let mut nb = String::new();
                while let Some(d) = y.peek().copied().filter(char::is_ascii_digit) {
                    nb.push(d);
                    y.next();
                }
                let (ta, tb) = (na.trim_start_matches('0'), nb.trim_start_matches('0'));
                let o = ta.len().cmp(&tb.len()).then(ta.cmp(tb)).then(na.len().cmp(&nb.len()));
                if o != Ordering::Equal {
                    return o;
                }
            }
            (Some(c), Some(d)) => {
                if c != d {
                    return c.cmp(&d);
                }
                x.next();
                y.next();
            }
        }
    }
}

/// A video file's frames extracted with `ffmpeg` (which must be on PATH) into `into/`, once: a
/// second run with the folder present reuses it.
pub fn extract_video(video: &Path, into: &Path) -> Result<PathBuf> {
    if into.join(".complete").is_file() {
        return Ok(into.to_path_buf());
    }
    let tmp = into.with_extension("partial");
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp).map_err(|e| Error::Io {
        path: tmp.display().to_string(),
        source: e,
    })?;
    let st = std::process::Command::new("ffmpeg")
        .args(["-loglevel", "error", "-nostdin", "-i"])
        .arg(video)
        .args(["-vsync", "0"])
        .arg(tmp.join("frame_%05d.png"))
        .status()
        .map_err(|e| Error::Input {
            name: video.display().to_string(),
            msg: format!("video input needs `ffmpeg` on PATH ({e}); or pass a folder of frames"),
        })?;
    if !st.success() {
        let _ = std::fs::remove_dir_all(&tmp);
        return Err(Error::Input {
            name: video.display().to_string(),
            msg: format!("ffmpeg could not decode it ({st})"),
        });
    }
    std::fs::write(tmp.join(".complete"), b"").map_err(|e| Error::Io {
        path: tmp.display().to_string(),
        source: e,
    })?;
    let _ = std::fs::remove_dir_all(into);
    std::fs::rename(&tmp, into).map_err(|e| Error::Io {
        path: into.display().to_string(),
        source: e,
    })?;
    Ok(into.to_path_buf())
}

/// The frame files of a folder (PNG/JPEG by extension), naturally sorted, strided and capped.
pub fn list_frames(dir: &Path, stride: usize, max_frames: Option<usize>) -> Result<Vec<PathBuf>> {
    let io = |e| Error::Io {
        path: dir.display().to_string(),
        source: e,
    };
    if !dir.is_dir() {
        return Err(Error::Input {
            name: dir.display().to_string(),
            msg: "is not a folder of frames".into(),
        });
    }
    if stride == 0 {
        return Err(Error::input("--stride", "must be at least 1 (every stride-th frame)"));
    }
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(io)?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.extension()
                .and_then(|e| e.to_str())
                .is_some_and(|e| matches!(e.to_ascii_lowercase().as_str(), "png" | "jpg" | "jpeg"))
        })
        .collect();
    v.sort_by(|a, b| natural_cmp(&a.to_string_lossy(), &b.to_string_lossy()));
    let v: Vec<PathBuf> = v
        .into_iter()
        .step_by(stride)
        .take(max_frames.unwrap_or(usize::MAX))
        .collect();
    if v.len() < 2 {
        return Err(Error::Input {
            name: dir.display().to_string(),
            msg: format!(
                "{} frame(s) after stride and max-frames; reconstruction needs at least 2",
                v.len()
            ),
        });
    }
    Ok(v)
}

fn stem(p: &Path) -> String {
    p.file_stem()
        .map(|s| s.to_string_lossy().to_string())
        .unwrap_or_default()
}

/// `<dir>/<stem>.npy` or `.png`.
fn prior_file(dir: &Path, frame: &Path, what: &str) -> Result<PathBuf> {
    let s = stem(frame);
    for ext in ["npy", "png"] {
        let p = dir.join(format!("{s}.{ext}"));
        if p.is_file() {
            return Ok(p);
        }
    }
    Err(Error::Input {
        name: frame.display().to_string(),
        msg: format!("no {what} depth `{s}.npy` or `{s}.png` in {}", dir.display()),
    })
}

/// Whether `name` is one of the files a reconstruction writes into its output folder (an earlier
/// run's copy of it, not rewritten by this run, is stale).
fn is_output_name(name: &str) -> bool {
    let indexed = |prefix: &str, suffix: &str| {
        name.strip_prefix(prefix)
            .and_then(|r| r.strip_suffix(suffix))
            .is_some_and(|d| !d.is_empty() && d.bytes().all(|b| b.is_ascii_digit()))
    };
    matches!(
        name,
        "poses_tum.txt" | "intrinsics.json" | "fused.ply" | "summary.json" | "scene.glb"
    ) || indexed("depth_", ".npy")
        || indexed("depth_", "_input.npy")
        || indexed("depth_", "_input.png")
        || indexed("rgb_", ".png")
        || indexed("depth_", ".png")
        || indexed("depth_", "_preview.png")
        || indexed("conf_", ".npy")
        || indexed("conf_", "_preview.png")
        || indexed("cloud_", ".ply")
}

/// The alignment's sane range: a final loss that is not finite or above 100× the initial one,
/// or depths that are not finite, not positive or beyond 1e6 (alignment units are O(1)), mean it
/// diverged. Returns why.
pub fn divergence(init_loss: f64, final_loss: f64, depths: &[Vec<f32>]) -> Option<String> {
    if !final_loss.is_finite() {
        return Some(format!("the final loss is {final_loss}"));
    }
    if init_loss.is_finite() && final_loss > 100.0 * init_loss.max(1e-12) {
        return Some(format!("the loss grew from {init_loss:.4e} to {final_loss:.4e}"));
    }
    let mut max = 0f32;
    let mut bad = 0usize;
    for d in depths.iter().flatten() {
        if d.is_finite() && *d > 0.0 {
            max = max.max(*d);
        } else {
            bad += 1;
        }
    }
    if bad > 0 {
        return Some(format!("{bad} depth value(s) are not finite and positive"));
    }
    if max > 1e6 {
        return Some(format!("depths reach {max:.3e} (alignment units are of order 1)"));
    }
    None
}

/// The options' ranges and the output path, checked before anything is read or written.
pub fn check_options(opts: &ReconstructOptions) -> Result<()> {
    crate::out_dir::check_not_locked(&opts.out)?;
    if opts.batch_size == 0 {
        return Err(Error::Input {
            name: "--batch-size".into(),
            msg: "must be at least 1 (the number of pairs run together)".into(),
        });
    }
    if opts.stride == 0 {
        return Err(Error::input("--stride", "must be at least 1 (every stride-th frame)"));
    }
    if let Some(m) = opts.max_frames {
        if m < 2 {
            return Err(Error::input(
                "--max-frames",
                format!("must be at least 2 (a reconstruction needs 2 frames), got {m}"),
            ));
        }
    }
    if let Some(s) = opts.image_size {
        crate::validate::image_size(s)?;
    }
    let graph = PairGraph::parse(&opts.graph)?;
    if let Windowing::Fixed { window, overlap } = opts.windowing {
        WindowPlan::check(window, overlap).map_err(bad_flag)?;
        // the windows' own pairs: a graph that leaves a window's frame unpaired fails here
        let probe = WindowPlan::new(window + 1, window, overlap).map_err(bad_flag)?;
        probe.pairs(0, &graph).map_err(bad_flag)?;
    }
    if let Some(p) = &opts.priors {
        crate::validate::prior_options(p.opts.depth_scale, &p.opts.ransac)?;
        if let Some(f) = p.default_focal {
            crate::validate::focal("--default-focal", f)?;
        }
        for (d, flag) in [
            (Some(&p.mono_dir), "--mono-depth"),
            (p.smpl_dir.as_ref(), "--smpl-depth"),
        ] {
            if let Some(d) = d {
                if !d.is_dir() {
                    return Err(Error::input(
                        d.display().to_string(),
                        format!("{flag} must be a folder of per-frame depth maps"),
                    ));
                }
            }
        }
        if let Some(f) = &p.focals {
            crate::validate::input_file(f, "focals")?;
        }
    }
    crate::validate::out_dir(&opts.out)
}

/// What [`reconstruct`] checks of its inputs before it needs the model: the options, the frames
/// (listed, and each image's header), the prior files of every frame and the focals. A CLI runs
/// it before opening the device, so bad input fails at once. A video input is only checked to
/// be a file (its frames exist once it is decoded).
pub fn preflight(opts: &ReconstructOptions) -> Result<()> {
    check_options(opts)?;
    if opts.frames.is_file() && opts.frame_list.is_none() {
        return Ok(());
    }
    let frames = select_frames(opts, &opts.frames)?;
    if let Some(plan) = window_plan(opts.windowing, frames.len())? {
        let graph = PairGraph::parse(&opts.graph)?;
        for w in 0..plan.windows.len() {
            plan.pairs(w, &graph).map_err(bad_flag)?;
        }
    }
    for f in &frames {
        crate::decode::probe_image(f)?;
    }
    if let Some(fp) = &opts.priors {
        resolve_prior_files(fp, &frames, false)?;
    }
    Ok(())
}

/// The frames of the run: the explicit list or the folder's, strided and capped; two frames
/// whose names differ only in the extension are refused (their priors would be one file).
fn select_frames(opts: &ReconstructOptions, frame_dir: &Path) -> Result<Vec<PathBuf>> {
    let frames: Vec<PathBuf> = match &opts.frame_list {
        Some(list) if list.len() >= 2 => list
            .iter()
            .step_by(opts.stride.max(1))
            .take(opts.max_frames.unwrap_or(usize::MAX))
            .cloned()
            .collect(),
        Some(list) => {
            return Err(Error::Input {
                name: frame_dir.display().to_string(),
                msg: format!("{} frame(s) given; reconstruction needs at least 2", list.len()),
            })
        }
        None => list_frames(frame_dir, opts.stride, opts.max_frames)?,
    };
    if frames.len() < 2 {
        return Err(Error::Input {
            name: frame_dir.display().to_string(),
            msg: format!(
                "{} frame(s) after stride and max-frames; reconstruction needs at least 2",
                frames.len()
            ),
        });
    }
    let mut seen = std::collections::BTreeMap::new();
    for f in &frames {
        if let Some(prev) = seen.insert(stem(f), f) {
            return Err(Error::input(
                f.display().to_string(),
                format!(
                    "frame has the same name as {} but for the extension: their priors and focals would be one entry",
                    prev.display()
                ),
            ));
        }
    }
    Ok(frames)
}

/// Each frame's prior files and focal, and whether the focal is a default: every file must
/// exist, and with a focals file every frame needs an entry unless `default_focal` is set.
/// `warn`: say which frames use a default (once per run: [`preflight`] does not).
fn resolve_prior_files(fp: &FramePriors, frames: &[PathBuf], warn: bool) -> Result<Vec<(ViewPriorFiles, bool)>> {
    let focals = fp.focals.as_deref().map(crate::validate::read_focals).transpose()?;
    if warn && focals.is_none() && fp.default_focal.is_none() {
        log::warn!(
            "no --focals file: every frame's SMPL focal is {} px (Align3R's default)",
            crate::DEFAULT_FOCAL
        );
    }
    let mut out = Vec::with_capacity(frames.len());
    for f in frames {
        let s = stem(f);
        let (focal, defaulted) = match (&focals, fp.default_focal) {
            (Some(map), default) => match (map.get(&s), default) {
                (Some(&v), _) => (v, false),
                (None, Some(d)) => {
                    if warn {
                        log::warn!(
                        "{}: no focal for frame `{s}`; using --default-focal {d}",
                        fp.focals.as_deref().map(|p| p.display().to_string()).unwrap_or_default()
                    );
                    }
                    (d, true)
                }
                (None, None) => {
                    return Err(Error::input(
                        fp.focals.as_deref().map(|p| p.display().to_string()).unwrap_or_default(),
                        format!(
                            "no focal for frame `{s}` ({}); give every frame a focal, or pass --default-focal F for the frames without one",
                            f.display()
                        ),
                    ))
                }
            },
            (None, Some(d)) => (d, true),
            (None, None) => (crate::DEFAULT_FOCAL, true),
        };
        out.push((
            ViewPriorFiles {
                mono: prior_file(&fp.mono_dir, f, "mono")?,
                smpl: fp.smpl_dir.as_ref().map(|d| prior_file(d, f, "SMPL")).transpose()?,
                focal: Some(focal),
            },
            defaulted,
        ));
    }
    Ok(out)
}

/// A binary little-endian PLY of coloured points (`x y z` float, `red green blue` uchar),
/// written atomically.
pub fn write_ply(path: &Path, pts: &[([f32; 3], [u8; 3])]) -> Result<()> {
    crate::outputs::write_ply(path, pts, None)
}

/// A 16-bit depth PNG of a `[H, W]` map: value = round(depth / [`DEPTH_PNG_SCALE`]), clamped to
/// 65535; non-finite and non-positive depths are 0 (no depth).
pub fn write_depth_png(p: &Path, d: &HostTensor) -> Result<()> {
    let (h, w) = match d.shape[..] {
        [h, w] if h * w == d.data.len() => (h, w),
        _ => {
            return Err(Error::output(
                p,
                format!("a depth PNG needs an [H, W] map, got {:?}", d.shape),
            ))
        }
    };
    let px: Vec<u16> = d
        .data
        .iter()
        .map(|&z| {
            if z.is_finite() && z > 0.0 {
                (z as f64 / DEPTH_PNG_SCALE).round().min(65535.0) as u16
            } else {
                0
            }
        })
        .collect();
    let img = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_raw(w as u32, h as u32, px)
        .ok_or_else(|| Error::output(p, "depth PNG buffer size mismatch"))?;
    img.save_with_format(p, image::ImageFormat::Png)
        .map_err(|e| Error::output(p, e))
}

fn colour(img: &HostTensor, k: usize) -> [u8; 3] {
    let c = |x: f32| (((x + 1.0) * 0.5) * 255.0).round().clamp(0.0, 255.0) as u8;
    [c(img.data[3 * k]), c(img.data[3 * k + 1]), c(img.data[3 * k + 2])]
}

/// An indicatif bar on stderr (hidden when `quiet`).
fn progress_bar(quiet: bool, len: usize, what: &str) -> Result<indicatif::ProgressBar> {
    if quiet {
        return Ok(indicatif::ProgressBar::hidden());
    }
    let bar = indicatif::ProgressBar::new(len as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template(&format!(
            "{what:>5} {{bar:30}} {{pos}}/{{len}} {{msg}} [{{elapsed_precise}} < {{eta}}]"
        ))
        .map_err(|e| Error::input("progress bar template", e.to_string()))?,
    );
    Ok(bar)
}

/// Runs the whole job: reads each frame once, builds the priors once per frame, runs (or reads
/// from the cache) every pair, aligns, writes the outputs into `opts.out` and returns them.
///
/// ```
/// # fn main() -> huprior3r::Result<()> {
/// use huprior3r::reconstruct::{reconstruct, ReconstructOptions};
/// use huprior3r::{Device, DeviceOptions, LoadOptions, Network};
/// let fx = std::path::Path::new("tests/fixtures/dust3r_tiny_linear");
/// let model = Network::load(&Device::new(&DeviceOptions::default())?, fx, LoadOptions::default())?;
/// let out = std::env::temp_dir().join(format!("huprior3r-doc-reconstruct-{}", std::process::id()));
/// let mut opts = ReconstructOptions::new(fx, &out).graph("complete").image_size(64).quiet(true);
/// opts.frame_list = Some(vec![fx.join("imgA.png"), fx.join("imgB.png")]);
/// opts.align.iters = 5;
/// let r = reconstruct(&model, &opts)?;
/// assert_eq!(r.depths.len(), 2);
/// assert_eq!(r.poses_c2w.len(), 2);
/// println!("{}", r.summary());
/// # std::fs::remove_dir_all(&out).ok();
/// # Ok(())
/// # }
/// ```
pub fn reconstruct(model: &Network, opts: &ReconstructOptions) -> Result<Reconstruction> {
    reconstruct_with(model, opts, &OutputOptions::default())
}

/// The TUM timestamps of the frames: their stems when every stem is a finite number and they
/// increase (TUM's own `<seconds>.png` names), else the frame index.
fn tum_stamps(frames: &[PathBuf]) -> (Vec<String>, &'static str) {
    let stems: Vec<String> = frames.iter().map(|f| stem(f)).collect();
    let nums: Option<Vec<f64>> = stems
        .iter()
        .map(|s| s.parse::<f64>().ok().filter(|v| v.is_finite()))
        .collect();
    match nums {
        Some(v) if v.windows(2).all(|p| p[0] < p[1]) => (stems, "frame stems"),
        _ => ((0..frames.len()).map(|k| k.to_string()).collect(), "frame index"),
    }
}

/// [`reconstruct`] with extra outputs and the clouds' threshold ([`OutputOptions`]).
pub fn reconstruct_with(
    model: &Network,
    opts: &ReconstructOptions,
    out_opts: &OutputOptions,
) -> Result<Reconstruction> {
    let t0 = Instant::now();
    check_options(opts)?;
    out_opts.check()?;
    let size = opts.image_size.unwrap_or(model.cfg.img_size.0);
    // A video is decoded into the output folder, so its lock comes first; a folder of frames is
    // read and checked completely before anything is written.
    let video = opts.frames.is_file();
    let mut lock = if video {
        Some(OutputLock::acquire(&opts.out)?)
    } else {
        None
    };
    let frame_dir = if video {
        extract_video(&opts.frames, &opts.out.join("video_frames"))?
    } else {
        opts.frames.clone()
    };
    let frames = select_frames(opts, &frame_dir)?;
    let n = frames.len();
    let graph = PairGraph::parse(&opts.graph)?;
    let plan = window_plan(opts.windowing, n)?;
    // Each window's pairs are the graph applied to the window alone; without windows, the video's.
    let window_pairs: Vec<Vec<(usize, usize)>> = match &plan {
        Some(p) => (0..p.windows.len())
            .map(|w| p.pairs(w, &graph).map_err(bad_flag))
            .collect::<Result<_>>()?,
        None => vec![graph.pairs(n)?],
    };
    // The distinct pairs, in the order the windows first need them.
    let pairs: Vec<(usize, usize)> = {
        let mut seen = std::collections::HashSet::new();
        window_pairs
            .iter()
            .flatten()
            .filter(|p| seen.insert(**p))
            .copied()
            .collect()
    };
    let prior_files =
        match (&opts.priors, model.prior_config()) {
            (Some(fp), Some(_)) => Some(resolve_prior_files(fp, &frames, true)?),
            (None, Some(_)) => return Err(Error::Input {
                name: "--mono-depth".into(),
                msg:
                    "this model has a depth-prior branch: give --mono-depth DIR (and --smpl-depth DIR, --focals F.json)"
                        .into(),
            }),
            (Some(_), None) => {
                return Err(Error::Input {
                    name: "--mono-depth".into(),
                    msg: "this model has no depth-prior branch; run without priors".into(),
                })
            }
            (None, None) => None,
        };
    for f in &frames {
        crate::decode::probe_image(f)?;
    }
    // A frame's priors; errors name the frame when their message does not name its files.
    let frame_prior = |k: usize, original: (usize, usize)| -> Result<Option<crate::prior_job::ViewPrior>> {
        let (Some(fp), Some(files)) = (&opts.priors, &prior_files) else {
            return Ok(None);
        };
        prepare_view(&files[k].0, original, size, &fp.opts)
            .map(Some)
            .map_err(|e| match e {
                Error::Input { name, msg } if name.starts_with("--") || name == "focal" => Error::Input {
                    name,
                    msg: format!("{msg} (frame {})", frames[k].display()),
                },
                other => other,
            })
    };
    // Every frame is decoded, checked and its priors built before the output folder is touched.
    // Without windows the network inputs are kept; with windows only each frame's digest, colours
    // and size survive this pass (a window decodes again the frames its uncached pairs need, and checks the digest).
    let t_prep = Instant::now();
    let mut slots: Vec<Option<FrameInput>> = Vec::with_capacity(n);
    let mut kept: Vec<KeptFrame> = Vec::with_capacity(n);
    let mut prior_reports = Vec::new();
    let mut focals_defaulted = 0usize;
    let mut hw: Option<(usize, usize)> = None;
    let chunk = if plan.is_some() {
        4 * std::thread::available_parallelism().map_or(1, |v| v.get())
    } else {
        n
    };
    for start in (0..n).step_by(chunk) {
        let idx: Vec<usize> = (start..(start + chunk).min(n)).collect();
        let imgs: Vec<Preprocessed> = parallel_map(idx.len(), |q| load_image(&frames[idx[q]], size))
            .into_iter()
            .collect::<Result<_>>()?;
        let (h, w) = *hw.get_or_insert(imgs[0].true_shape);
        for (&k, im) in idx.iter().zip(&imgs) {
            if im.true_shape != (h, w) {
                return Err(Error::Input {
                    name: frames[k].display().to_string(),
                    msg: format!(
                        "frame is {}×{} at network resolution, the first frame {w}×{h}: all frames must have one size",
                        im.true_shape.1, im.true_shape.0
                    ),
                });
            }
        }
        let views = parallel_map(idx.len(), |q| frame_prior(idx[q], imgs[q].original));
        for ((&k, img), vp) in idx.iter().zip(imgs).zip(views) {
            let priors = match vp? {
                Some(vp) => {
                    let defaulted = prior_files.as_ref().is_some_and(|f| f[k].1);
                    if defaulted {
                        focals_defaulted += 1;
                    }
                    prior_reports.push(
                        serde_json::json!({"frame": stem(&frames[k]), "report": report_json(&vp.report, defaulted)}),
                    );
                    Some((vp.pts_mono_net, vp.pts_smpl_net))
                }
                None => None,
            };
            kept.push(KeptFrame {
                digest: crate::pair_cache::frame_digest(&img.tensor, priors.as_ref()),
                rgb: (0..h * w).map(|px| colour(&img.tensor, px)).collect(),
                original: img.original,
            });
            slots.push(plan.is_none().then_some(FrameInput {
                tensor: img.tensor,
                priors,
            }));
        }
    }
    let (h, w) = hw.expect("at least 2 frames");
    log::info!(
        "{n} frames decoded{} in {:.2} s on {} worker thread(s)",
        if opts.priors.is_some() {
            " and their priors built"
        } else {
            ""
        },
        t_prep.elapsed().as_secs_f64(),
        std::thread::available_parallelism().map_or(1, |v| v.get()).min(n)
    );
    // Everything is read and checked: the output folder is ours from here.
    if lock.is_none() {
        lock = Some(OutputLock::acquire(&opts.out)?);
    }
    let cache = opts.out.join("cache");
    std::fs::create_dir_all(&cache).map_err(|e| Error::Io {
        path: cache.display().to_string(),
        source: e,
    })?;
    // The cache key: the model, every prediction-changing option, each frame's network input
    // and priors (the batch size changes no bit, so it is not part of it).
    let model_id = crate::pair_cache::model_identity(model, opts.model_path.as_deref())?;
    let key_opts = serde_json::json!({
        "network_hw": [h, w],
        "image_size": size,
        "dtype": model.dtype().name(),
        "refine": false,
        "priors": opts.priors.as_ref().map(|p| serde_json::json!({
            "depth_scale": p.opts.depth_scale, "resize_priors": p.opts.resize_priors,
            "ransac": {"iters": p.opts.ransac.iters, "tau": p.opts.ransac.tau, "seed": p.opts.ransac.seed},
        })),
        "engine": env!("CARGO_PKG_VERSION"),
    })
    .to_string();
    let key_of =
        |i: usize, j: usize| crate::pair_cache::pair_key(&model_id, &key_opts, &kept[i].digest, &kept[j].digest);
    let batch_size = opts.batch_size;
    let t_inf = Instant::now();
    log::info!(
        "{n} frames at {w}×{h}, pair graph {}: {} directed pairs{}, batch size {batch_size}",
        opts.graph,
        pairs.len(),
        match &plan {
            Some(p) => format!(
                " in {} windows of {} frames sharing {}",
                p.windows.len(),
                p.window,
                p.overlap
            ),
            None => String::new(),
        }
    );
    let bar = progress_bar(opts.quiet, window_pairs.iter().map(Vec::len).sum(), "pairs")?;
    let mut runner = PairRunner {
        model,
        cache: &cache,
        hw: (h, w),
        batch_size,
        key_of: &key_of,
        bar: &bar,
        counts: PairCounts::default(),
        added: 0,
    };
    let mut align_s = 0.0;
    let run_aligner = |aligner: Aligner, what: &str, align_s: &mut f64| -> Result<Alignment> {
        let t_al = Instant::now();
        let iters = if opts.align.fast_init_only { 0 } else { opts.align.iters };
        let abar = bar.suspend(|| progress_bar(opts.quiet || iters == 0, iters, "align"))?;
        let al = aligner.run_with_progress(&mut |it, loss| {
            abar.set_position(it as u64);
            abar.set_message(format!("loss {loss:.4e}"));
        })?;
        abar.finish_and_clear();
        *align_s += t_al.elapsed().as_secs_f64();
        let final_loss = al.loss_history.last().copied().unwrap_or(al.init_loss);
        bar.suspend(|| {
            log::info!(
                "alignment{what}: initialisation {:.2} s, {iters} Adam iterations {:.2} s, loss {:.4e} → {final_loss:.4e}",
                al.init_s,
                al.optimize_s,
                al.init_loss,
            )
        });
        Ok(al)
    };
    // A frame decoded again (windows drop their frames' inputs once no later window holds them),
    // checked against the digest the pair cache is keyed by.
    let load_frame = |k: usize| -> Result<FrameInput> {
        let img = load_image(&frames[k], size)?;
        let priors = frame_prior(k, img.original)?.map(|vp| (vp.pts_mono_net, vp.pts_smpl_net));
        if crate::pair_cache::frame_digest(&img.tensor, priors.as_ref()) != kept[k].digest {
            return Err(Error::input(
                frames[k].display().to_string(),
                "the frame or its priors changed while the video was being reconstructed",
            ));
        }
        Ok(FrameInput {
            tensor: img.tensor,
            priors,
        })
    };
    let (mut windows_cached, mut windows_recomputed) = (0usize, 0usize);
    let mut chain_report = None;
    let al = match &plan {
        None => {
            let mut aligner = Aligner::new(n, h, w, opts.align.clone())?;
            runner.run(&pairs, &mut slots, &load_frame, &mut |i, j, [p1, c1, p2, c2]| {
                Ok(aligner.add_pair(&prediction(i, j, &p1, c1.data, &p2, c2.data))?)
            })?;
            bar.finish_and_clear();
            run_aligner(aligner, "", &mut align_s)?
        }
        Some(plan) => {
            let mut chain = WindowChain::new(
                plan.clone(),
                h,
                w,
                opts.align.min_conf_thr,
                (h * w / CHAIN_PIXELS).max(4),
            );
            for (wi, r) in plan.windows.iter().enumerate() {
                let keys: Vec<String> = window_pairs[wi].iter().map(|&(i, j)| key_of(i, j)).collect();
                let wkey = crate::window_cache::key(&keys, &opts.align, r.clone());
                let wpath = crate::window_cache::path(&cache, wi);
                let found = match crate::window_cache::read(&wpath, &wkey, r.len(), (h, w)) {
                    crate::window_cache::Lookup::Hit(a) => Some(*a),
                    crate::window_cache::Lookup::Missing => None,
                    crate::window_cache::Lookup::Stale => {
                        windows_recomputed += 1;
                        bar.suspend(|| {
                            log::info!(
                                "{}: made from other pairs or options; aligning window {wi} again",
                                wpath.display()
                            )
                        });
                        None
                    }
                    crate::window_cache::Lookup::Damaged(why) => {
                        windows_recomputed += 1;
                        bar.suspend(|| log::warn!("{}: damaged ({why}); aligning window {wi} again", wpath.display()));
                        None
                    }
                };
                let al = match found {
                    Some(al) => {
                        windows_cached += 1;
                        bar.inc(window_pairs[wi].len() as u64);
                        al
                    }
                    None => {
                        let mut aligner = Aligner::new(r.len(), h, w, opts.align.clone())?;
                        runner.run(
                            &window_pairs[wi],
                            &mut slots,
                            &load_frame,
                            &mut |i, j, [p1, c1, p2, c2]| {
                                Ok(aligner.add_pair(&prediction(
                                    i - r.start,
                                    j - r.start,
                                    &p1,
                                    c1.data,
                                    &p2,
                                    c2.data,
                                ))?)
                            },
                        )?;
                        let al = run_aligner(
                            aligner,
                            &format!(" of window {wi} (frames {}..{})", r.start, r.end - 1),
                            &mut align_s,
                        )?;
                        let final_loss = al.loss_history.last().copied().unwrap_or(al.init_loss);
                        if let Some(d) = divergence(al.init_loss, final_loss, &al.depths) {
                            bar.suspend(|| log::warn!("window {wi} (frames {}..{}) diverged: {d}", r.start, r.end - 1));
                        }
                        crate::window_cache::write(&wpath, &wkey, wi, &al)?;
                        crate::out_dir::pause_point(&format!("window-{wi}"));
                        al
                    }
                };
                chain.add(&al)?;
                // the frames no later window holds
                let next = plan.windows.get(wi + 1).map_or(n, |r| r.start);
                slots.iter_mut().take(next).for_each(|s| *s = None);
            }
            bar.finish_and_clear();
            let t_chain = Instant::now();
            let (al, report) = chain.finish(POSE_GRAPH_SWEEPS)?;
            align_s += t_chain.elapsed().as_secs_f64();
            log::info!(
                "{} windows chained: disagreement on the shared frames {:.4e} (RMS, world units) after chaining, {:.4e} after {} pose-graph sweeps",
                plan.windows.len(),
                report.rms_chain,
                report.rms_refined,
                report.sweeps
            );
            chain_report = Some(report);
            al
        }
    };
    drop(slots);
    let PairCounts {
        cached,
        computed,
        stale,
        damaged,
    } = runner.counts;
    let inference_s = t_inf.elapsed().as_secs_f64() - align_s;
    log::info!("pairs: {computed} computed, {cached} read from the cache, {inference_s:.1} s");
    if stale + damaged > 0 {
        log::warn!(
            "{}: {stale} cached pair(s) were made from other inputs or options and {damaged} were damaged; all {} recomputed",
            cache.display(),
            stale + damaged
        );
    }
    let final_loss = al.loss_history.last().copied().unwrap_or(al.init_loss);
    let divergence = divergence(al.init_loss, final_loss, &al.depths);
    if let Some(d) = &divergence {
        log::warn!(
            "the global alignment diverged: {d}; the depths and poses are not usable (fewer --align-iters, --fast, or check the inputs)"
        );
    }
    // Outputs. Clouds are computed frame by frame inside their writers (from the depth, pose and
    // intrinsics), so a long video's points are never all held at once.
    let t_io = Instant::now();
    let mut al = al;
    let depths: Vec<HostTensor> = std::mem::take(&mut al.depths)
        .into_iter()
        .map(|d| HostTensor::new(&[h, w], d))
        .collect::<std::result::Result<_, _>>()?;
    let confs: Vec<HostTensor> = std::mem::take(&mut al.conf)
        .into_iter()
        .map(|c| HostTensor::new(&[h, w], c))
        .collect::<std::result::Result<_, _>>()?;
    let intrinsics: Vec<[[f64; 3]; 3]> = (0..n).map(|k| al.intrinsics(k)).collect();
    let mut tum = String::new();
    let mut intr = Vec::new();
    let min_conf = out_opts.min_conf.unwrap_or(al.min_conf_thr);
    let (stamps, stamp_source) = tum_stamps(&frames);
    for k in 0..n {
        let p = &al.poses_c2w[k];
        let r = [
            [p[0][0], p[0][1], p[0][2]],
            [p[1][0], p[1][1], p[1][2]],
            [p[2][0], p[2][1], p[2][2]],
        ];
        let q = rot_to_quat(&r);
        tum.push_str(&format!(
            "{} {:.9} {:.9} {:.9} {:.9} {:.9} {:.9} {:.9}\n",
            stamps[k], p[0][3], p[1][3], p[2][3], q[0], q[1], q[2], q[3]
        ));
        let kk = intrinsics[k];
        let map = InputMapping::of(kept[k].original, size);
        let (sx, sy) = map.scale();
        intr.push(serde_json::json!({"frame": stem(&frames[k]), "fx": kk[0][0], "fy": kk[1][1], "cx": kk[0][2], "cy": kk[1][2], "K": kk,
            "width": w, "height": h, "original_width": map.original.0, "original_height": map.original.1,
            "resized_width": map.resized.0, "resized_height": map.resized.1, "scale": [sx, sy],
            "crop_offset": [map.crop_offset.0, map.crop_offset.1], "K_original": map.k_original(&kk)}));
    }
    let originals: Vec<(usize, usize)> = kept.iter().map(|f| f.original).collect();
    let rgbs: Vec<Vec<[u8; 3]>> = kept.into_iter().map(|f| f.rgb).collect();
    let frame_samples = |k: usize| -> Vec<CloudSample> {
        cloud_samples(
            &depths[k].data,
            &confs[k].data,
            &rgbs[k],
            &al.poses_c2w[k],
            &intrinsics[k],
            w,
            min_conf,
        )
    };
    // The exports read every frame's cloud at once; they are only built when asked for.
    let samples: Vec<Vec<CloudSample>> = if out_opts.formats.is_empty() {
        Vec::new()
    } else {
        (0..n).map(frame_samples).collect()
    };
    // Otherwise each cloud is computed when its file is written; `fused.ply` needs the total count
    // in its header first, which the per-frame writers (run before it) leave here.
    let cloud_sizes: Vec<std::cell::Cell<Option<usize>>> = vec![std::cell::Cell::new(None); n];
    let cloud_of = |k: usize| -> std::borrow::Cow<'_, [CloudSample]> {
        let s = match samples.get(k) {
            Some(s) => std::borrow::Cow::Borrowed(&s[..]),
            None => std::borrow::Cow::Owned(frame_samples(k)),
        };
        cloud_sizes[k].set(Some(s.len()));
        s
    };
    let samples_of = &cloud_of;
    let sizes = &cloud_sizes;
    let eframes: Vec<ExportFrame> = samples
        .iter()
        .enumerate()
        .map(|(k, s)| ExportFrame {
            stem: stem(&frames[k]),
            image: format!("rgb_{k:04}.png"),
            c2w: al.poses_c2w[k],
            k: intrinsics[k],
            samples: s,
        })
        .collect();
    let mut files: Vec<(String, FileWriter)> = Vec::new();
    for k in 0..n {
        let (d, c) = (&depths[k], &confs[k]);
        files.push((format!("depth_{k:04}.npy"), Box::new(move |p: &Path| write_npy(p, d))));
        files.push((
            format!("depth_{k:04}.png"),
            Box::new(move |p: &Path| write_depth_png(p, d)),
        ));
        files.push((
            format!("depth_{k:04}_preview.png"),
            Box::new(move |p: &Path| depth_preview_png(p, d)),
        ));
        files.push((format!("conf_{k:04}.npy"), Box::new(move |p: &Path| write_npy(p, c))));
        files.push((
            format!("conf_{k:04}_preview.png"),
            Box::new(move |p: &Path| conf_preview_png(p, c)),
        ));
        files.push((
            format!("cloud_{k:04}.ply"),
            Box::new(move |p: &Path| {
                let s = samples_of(k);
                let pts: Vec<CloudPoint> = s.iter().map(|x| (x.pos, x.rgb)).collect();
                let conf: Vec<f32> = s.iter().map(|x| x.conf).collect();
                write_ply_with_confidence(p, &pts, &conf)
            }),
        ));
        let rgb = &rgbs[k];
        files.push((
            format!("rgb_{k:04}.png"),
            Box::new(move |p: &Path| write_rgb_png(p, w, h, rgb.iter().flatten().copied().collect())),
        ));
        if out_opts.depth_at_input_res {
            let full = InputMapping::of(originals[k], size).resample_to_original(d)?;
            let full2 = full.clone();
            files.push((
                format!("depth_{k:04}_input.npy"),
                Box::new(move |p: &Path| write_npy(p, &full)),
            ));
            files.push((
                format!("depth_{k:04}_input.png"),
                Box::new(move |p: &Path| write_depth_png(p, &full2)),
            ));
        }
    }
    let text = |s: String| -> FileWriter {
        Box::new(move |p: &Path| {
            std::fs::write(p, s.as_bytes()).map_err(|e| Error::Io {
                path: p.display().to_string(),
                source: e,
            })
        })
    };
    files.push(("poses_tum.txt".into(), text(tum)));
    files.push(("intrinsics.json".into(), text(to_json("intrinsics.json", &intr)?)));
    files.push((
        "fused.ply".into(),
        Box::new(move |p: &Path| {
            let count = (0..n)
                .map(|k| sizes[k].get().unwrap_or_else(|| samples_of(k).len()))
                .sum();
            crate::outputs::write_ply_parts(p, count, n, |k| {
                let s = samples_of(k);
                (
                    s.iter().map(|x| (x.pos, x.rgb)).collect(),
                    s.iter().map(|x| x.conf).collect(),
                )
            })
        }),
    ));
    crate::export::add_writers(&mut files, &eframes, (w, h), &depths, out_opts)?;
    let summary = serde_json::json!({
        "model": {"head_type": model.cfg.head_type.name(), "enc_embed_dim": model.cfg.enc_embed_dim,
                  "dec_embed_dim": model.cfg.dec_embed_dim, "dec_depth": model.cfg.dec_depth,
                  "prior": model.prior_config().map(|p| format!("{} (pm_depth {})", p.fusion.name(), p.pm_depth)),
                  "weights": model.dtype().name()},
        "frames": frames.iter().map(|f| f.display().to_string()).collect::<Vec<_>>(),
        "network_hw": [h, w],
        "pair_graph": opts.graph,
        "config": {"batch_size": batch_size, "stride": opts.stride, "max_frames": opts.max_frames,
                   "image_size": opts.image_size, "default_focal": opts.priors.as_ref().and_then(|p| p.default_focal),
                   "ransac": opts.priors.as_ref().map(|p| serde_json::json!({"iters": p.opts.ransac.iters, "tau": p.opts.ransac.tau, "seed": p.opts.ransac.seed})),
                   "depth_scale": opts.priors.as_ref().and_then(|p| p.opts.depth_scale),
                   "min_conf": min_conf, "exports": out_opts.formats.iter().map(|f| f.name()).collect::<Vec<_>>(),
                   "depth_at_input_res": out_opts.depth_at_input_res},
        "tum_timestamps": stamp_source,
        "pairs": pairs.len(),
        "windows": plan.as_ref().map(|p| serde_json::json!({
            "window": p.window, "overlap": p.overlap,
            "frames": p.windows.iter().map(|r| [r.start, r.end - 1]).collect::<Vec<_>>(),
            "aligned": p.windows.len() - windows_cached, "read_from_cache": windows_cached,
            "recomputed_stale_or_damaged": windows_recomputed,
            "chain": chain_report.as_ref().map(|c| serde_json::json!({
                "rms_after_chaining": c.rms_chain, "rms_after_pose_graph": c.rms_refined, "sweeps": c.sweeps,
                "scale_after_chaining": c.chain_scale, "scale_after_pose_graph": c.refined_scale})),
        })),
        "pairs_computed": computed,
        "pairs_cached": cached,
        "cache": {"key_mismatch_recomputed": stale, "damaged_recomputed": damaged},
        "focals_defaulted": focals_defaulted,
        "divergence": divergence,
        "align": {"iters": opts.align.iters, "fast_init_only": opts.align.fast_init_only,
                   "lr": opts.align.lr, "lr_min": opts.align.lr_min, "schedule": format!("{:?}", opts.align.schedule),
                   "shared_focal": opts.align.shared_focal, "temporal_smoothing": opts.align.temporal_smoothing,
                   "store": format!("{:?}", opts.align.store), "init_loss": al.init_loss,
                   "final_loss": al.loss_history.last(), "pnp_frames": al.pnp_frames, "pnp_failed": al.pnp_failed,
                   "init_s": al.init_s, "optimize_s": al.optimize_s},
        "depth_png_scale": DEPTH_PNG_SCALE,
        "timings_s": {"inference": inference_s, "alignment": align_s},
        "peak_rss_mb": crate::pair::peak_rss_bytes() as f64 / 1e6,
        "priors": prior_reports,
    });
    let mut names: Vec<PathBuf> = files.iter().map(|(name, _)| opts.out.join(name)).collect();
    names.push(opts.out.join(crate::out_dir::COMMIT_NAME));
    crate::out_dir::publish(
        &opts.out,
        files,
        |manifest| {
            let mut summary = summary;
            summary["files"] = manifest
                .iter()
                .map(|(n, d)| (n.clone(), serde_json::json!(d)))
                .collect::<serde_json::Map<_, _>>()
                .into();
            to_json("summary.json", &summary)
        },
        is_output_name,
    )?;
    drop(lock);
    let io_s = t_io.elapsed().as_secs_f64();
    let total = t0.elapsed().as_secs_f64();
    drop(eframes);
    drop(samples);
    let poses_c2w = al.poses_c2w.clone();
    Ok(Reconstruction {
        frames,
        network_hw: (h, w),
        pairs: pairs.len(),
        pairs_computed: computed,
        pairs_cached: cached,
        cache_stale: stale,
        cache_damaged: damaged,
        divergence,
        depths,
        confidences: confs,
        poses_c2w,
        intrinsics,
        colours: rgbs,
        min_conf,
        loss: (al.init_loss, final_loss),
        timings: ReconstructTimings {
            inference_s,
            alignment_s: align_s,
            output_s: io_s,
            total_s: total,
        },
        peak_rss_bytes: crate::pair::peak_rss_bytes(),
        out: opts.out.clone(),
        files: names,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn divergence_is_told_from_a_sane_alignment() {
        let sane = vec![vec![0.5f32, 1.0, 2.0]; 3];
        assert_eq!(divergence(845.8, 821.1, &sane), None);
        // the issue's 300-frame demo: loss 2.3e29, depths 1.9e28
        let e = divergence(1.0, 2.3e29, &sane).unwrap();
        assert!(e.contains("2.3000e29"), "{e}");
        let e = divergence(1.0, f64::NAN, &sane).unwrap();
        assert!(e.contains("NaN"), "{e}");
        let far = vec![vec![1.0f32, 1.9e28]];
        assert!(divergence(1.0, 0.9, &far).unwrap().contains("1.900e28"));
        let bad = vec![vec![1.0f32, f32::NAN, -1.0]];
        assert!(divergence(1.0, 0.9, &bad).unwrap().contains("2 depth value(s)"));
        // a loss that grows but stays within 100× is a slow start, not a divergence
        assert_eq!(divergence(1.0, 99.0, &sane), None);
    }

    #[test]
    fn output_names_are_ours_and_nothing_else() {
        for n in [
            "depth_0007.npy",
            "depth_0012.png",
            "depth_0001_preview.png",
            "conf_0003.npy",
            "conf_0000_preview.png",
            "cloud_0100.ply",
            "fused.ply",
            "poses_tum.txt",
            "intrinsics.json",
            "summary.json",
            "scene.glb",
            "rgb_0004.png",
            "depth_0002_input.npy",
            "depth_0002_input.png",
        ] {
            assert!(is_output_name(n), "{n}");
        }
        for n in [
            "notes.txt",
            "depth_.npy",
            "depth_00a1.npy",
            "cloud_0001.ply.bak",
            ".lock",
            "cache",
            "video_frames",
            "depth_0001.tiff",
            "cameras.txt",
            "rgb_.png",
        ] {
            assert!(!is_output_name(n), "{n}");
        }
    }
}
