//! The `huprior3r` Python module: the engine's [`huprior3r::Device`], [`huprior3r::Network`]
//! (as `Model`), one pair (`Model.pair`) and a whole reconstruction (`reconstruct`) from numpy
//! arrays or file paths, with the results as numpy arrays. Device work runs with the GIL
//! released; every engine error is raised as a `huprior3r.Error` subclass carrying its message.
//! This is the extension `huprior3r._native`; the package `huprior3r` (python/huprior3r) re-exports
//! it and adds the pure-Python dataset runner. The public surface is typed in `_native.pyi`.

mod convert;

use std::path::{Path, PathBuf};
use std::sync::Arc;

use pyo3::prelude::*;
use pyo3::types::PyDict;

use huprior3r::geometry::align::{AlignOptions, PointStore};
use huprior3r::geometry::prior::RansacParams;
use huprior3r::geometry::refine_geom::RefineParams;
use huprior3r::pair::{run_pair, View};
use huprior3r::prior_job::{prepare_view_maps, PriorOptions};
use huprior3r::reconstruct::{ReconstructOptions, Windowing};
use huprior3r::{
    DType, DeviceOptions, Error, Frame, FramePriors, LoadOptions, Network, PairOptions, RefineMode, Tuning,
};

use convert::{depth_arg, image_arg, input, DepthArg, ImageArg};

/// The exception classes: `huprior3r.Error` and one subclass per kind of engine error.
mod exc {
    use pyo3::create_exception;
    use pyo3::exceptions::PyException;

    create_exception!(
        huprior3r,
        Error,
        PyException,
        "Every error the engine raises; the message names the thing at fault."
    );
    create_exception!(
        huprior3r,
        InputError,
        Error,
        "An argument, option or input file is unusable (the message names it)."
    );
    create_exception!(
        huprior3r,
        FileError,
        Error,
        "Reading or writing a file or folder failed."
    );
    create_exception!(
        huprior3r,
        FormatError,
        Error,
        "A file's contents are not in the expected format."
    );
    create_exception!(huprior3r, OutputError, Error, "An output could not be produced.");
    create_exception!(
        huprior3r,
        EngineError,
        Error,
        "The GPU engine failed: no adapter, a device limit, a kernel, a graph."
    );
    create_exception!(
        huprior3r,
        ModelError,
        Error,
        "Loading or running a network failed (config, weights, inputs it needs)."
    );
    create_exception!(
        huprior3r,
        GeometryError,
        Error,
        "The CPU geometry rejected an input (a prior map, a pair graph, an alignment option)."
    );
}

/// The Python exception of an engine error: its class from the variant, its message the error's.
fn py_err(e: Error) -> PyErr {
    let msg = e.to_string();
    match e {
        Error::Input { .. } | Error::Usage(_) => exc::InputError::new_err(msg),
        Error::Io { .. } => exc::FileError::new_err(msg),
        Error::Format { .. } => exc::FormatError::new_err(msg),
        Error::Output { .. } => exc::OutputError::new_err(msg),
        Error::Engine(_) => exc::EngineError::new_err(msg),
        Error::Model(_) => exc::ModelError::new_err(msg),
        Error::Geometry(_) => exc::GeometryError::new_err(msg),
        _ => exc::Error::new_err(msg),
    }
}

trait OrPy<T> {
    fn or_py(self) -> PyResult<T>;
}

impl<T, E: Into<Error>> OrPy<T> for Result<T, E> {
    fn or_py(self) -> PyResult<T> {
        self.map_err(|e| py_err(e.into()))
    }
}

/// The CLI's environment variable `var`, when set and not empty.
fn env(var: &str) -> Option<String> {
    std::env::var(var).ok().filter(|v| !v.is_empty())
}

/// The CLI's default tuning cache: $XDG_CACHE_HOME/huprior3r, else $HOME/.cache/huprior3r.
fn default_tuning_cache() -> Option<PathBuf> {
    let base = env("XDG_CACHE_HOME")
        .map(PathBuf::from)
        .or_else(|| env("HOME").map(|h| PathBuf::from(h).join(".cache")))?;
    Some(base.join("huprior3r"))
}

/// A GPU device (a wgpu adapter and its queue, kernel tuning and pipeline cache).
#[pyclass(module = "huprior3r", frozen)]
#[derive(Clone)]
struct Device {
    inner: huprior3r::Device,
}

#[pymethods]
impl Device {
    /// Opens an adapter. Each argument left `None` takes what the CLI takes: its environment
    /// variable (`HUPRIOR3R_ADAPTER`, `HUPRIOR3R_BACKEND`, `HUPRIOR3R_TUNING`,
    /// `HUPRIOR3R_TUNING_CACHE`, `HUPRIOR3R_NO_AUTOTUNE`), else the default.
    #[new]
    #[pyo3(signature = (adapter=None, *, backend=None, tuning=None, tuning_cache=None, autotune=None))]
    fn new(
        py: Python<'_>,
        adapter: Option<String>,
        backend: Option<String>,
        tuning: Option<String>,
        tuning_cache: Option<PathBuf>,
        autotune: Option<bool>,
    ) -> PyResult<Device> {
        let backend = match backend.or_else(|| env("HUPRIOR3R_BACKEND")) {
            Some(b) => Some(huprior3r::engine::device::Backend::parse(&b).or_py()?),
            None => None,
        };
        let tuning = match tuning.or_else(|| env("HUPRIOR3R_TUNING")) {
            Some(t) => Some(Tuning::parse(&t).or_py()?),
            None => None,
        };
        let autotune = match autotune {
            Some(a) => a,
            None => !matches!(
                env("HUPRIOR3R_NO_AUTOTUNE").map(|v| v.to_ascii_lowercase()).as_deref(),
                Some("1" | "true" | "yes" | "on" | "y")
            ),
        };
        let opts = DeviceOptions {
            adapter: adapter.filter(|a| !a.is_empty()).or_else(|| env("HUPRIOR3R_ADAPTER")),
            tuning,
            tuning_cache: tuning_cache
                .or_else(|| env("HUPRIOR3R_TUNING_CACHE").map(PathBuf::from))
                .or_else(default_tuning_cache),
            autotune,
            backend,
            ..DeviceOptions::default()
        };
        let inner = py.detach(|| huprior3r::Device::new(&opts)).or_py()?;
        Ok(Device { inner })
    }

    /// The adapters wgpu finds, in the order `huprior3r info` lists them: `[index] name (type,
    /// backend, driver)`.
    #[staticmethod]
    fn adapters(py: Python<'_>) -> Vec<String> {
        py.detach(huprior3r::engine::device::list_adapters)
            .iter()
            .enumerate()
            .map(|(i, a)| {
                format!(
                    "[{i}] {} ({:?}, {:?}, driver {})",
                    a.name, a.device_type, a.backend, a.driver
                )
            })
            .collect()
    }

    /// The adapter's name.
    #[getter]
    fn name(&self) -> String {
        self.inner.info().name.clone()
    }

    /// The wgpu backend (`Vulkan`, …).
    #[getter]
    fn backend(&self) -> String {
        format!("{:?}", self.inner.info().backend)
    }

    /// `Cpu` (lavapipe), `DiscreteGpu`, `IntegratedGpu`, …
    #[getter]
    fn device_type(&self) -> String {
        format!("{:?}", self.inner.info().device_type)
    }

    /// The kernel tuning in use: `gpu` or `lavapipe`.
    #[getter]
    fn tuning(&self) -> &'static str {
        self.inner.tuning().name()
    }

    /// The capability report `huprior3r info` prints (features, limits, tuning).
    fn report(&self) -> String {
        self.inner.report()
    }

    fn __repr__(&self) -> String {
        format!(
            "Device({:?}, backend={:?}, tuning={:?})",
            self.name(),
            self.backend(),
            self.tuning()
        )
    }
}

/// A network loaded onto a device: DUSt3R / MonST3R, or Align3R / HuPrior3R with a prior branch.
#[pyclass(module = "huprior3r", frozen)]
struct Model {
    net: Arc<Network>,
    device: huprior3r::Device,
    path: PathBuf,
}

/// Both views' priors, from `pair`'s keyword arguments.
struct PairPriorArgs {
    mono: [DepthArg; 2],
    smpl: Option<[DepthArg; 2]>,
    focal: [Option<f64>; 2],
}

/// `refine=`: the Python spelling of `--refine`.
fn refine_mode(s: &str) -> Result<RefineMode, Error> {
    match s {
        "auto" => Ok(RefineMode::Auto),
        "on" => Ok(RefineMode::On),
        "off" => Ok(RefineMode::Off),
        o => Err(input("refine", format!("`{o}`: expected \"auto\", \"on\" or \"off\""))),
    }
}

/// A keyword argument that takes one value per view: a sequence of two.
fn two<'py>(obj: &Bound<'py, PyAny>, name: &str) -> Result<[Bound<'py, PyAny>; 2], Error> {
    let bad = || input(name, "expected a pair (one per view), e.g. a tuple (view1, view2)");
    if obj.hasattr("__fspath__").unwrap_or(false) || obj.is_instance_of::<pyo3::types::PyString>() {
        return Err(bad());
    }
    if obj.cast::<numpy::PyUntypedArray>().is_ok() {
        return Err(bad());
    }
    let items: Vec<Bound<'py, PyAny>> = obj
        .try_iter()
        .map_err(|_| bad())?
        .collect::<PyResult<_>>()
        .map_err(|_| bad())?;
    <[Bound<'py, PyAny>; 2]>::try_from(items)
        .map_err(|v| input(name, format!("expected one value per view (2), got {}", v.len())))
}

/// A depth map at the image's resolution, read from its file when it is one.
fn load_depth_arg(d: DepthArg, opts: &PriorOptions) -> Result<(huprior3r::HostTensor, Option<PathBuf>), Error> {
    Ok(match d {
        DepthArg::Path(p) => (huprior3r::depth_io::load_depth(&p, opts.depth_scale)?, Some(p)),
        DepthArg::Map(t) => (t, None),
    })
}

impl PairPriorArgs {
    fn parse(
        mono: Option<&Bound<'_, PyAny>>,
        smpl: Option<&Bound<'_, PyAny>>,
        focal: Option<&Bound<'_, PyAny>>,
        depth_scale: Option<f64>,
    ) -> Result<Option<PairPriorArgs>, Error> {
        let Some(mono) = mono else {
            if smpl.is_some() || focal.is_some() {
                return Err(Error::Usage("smpl_depth / focal need mono_depth".into()));
            }
            return Ok(None);
        };
        let [m1, m2] = two(mono, "mono_depth")?;
        let mono = [
            depth_arg(&m1, "mono_depth[0]", depth_scale)?,
            depth_arg(&m2, "mono_depth[1]", depth_scale)?,
        ];
        let smpl = match smpl {
            Some(s) => {
                let [s1, s2] = two(s, "smpl_depth")?;
                Some([
                    depth_arg(&s1, "smpl_depth[0]", depth_scale)?,
                    depth_arg(&s2, "smpl_depth[1]", depth_scale)?,
                ])
            }
            None => None,
        };
        let focal = match focal {
            None => [None, None],
            Some(f) => match f.extract::<f64>() {
                Ok(f) => [Some(f), Some(f)],
                Err(_) => {
                    let [a, b] = two(f, "focal")?;
                    let num = |x: &Bound<'_, PyAny>, n: &str| {
                        x.extract::<f64>().map_err(|_| input(n, "expected a number (pixels)"))
                    };
                    [Some(num(&a, "focal[0]")?), Some(num(&b, "focal[1]")?)]
                }
            },
        };
        for (k, f) in focal.iter().enumerate() {
            if let Some(f) = f {
                huprior3r::validate::focal(&format!("focal[{k}]"), *f)?;
            }
        }
        Ok(Some(PairPriorArgs { mono, smpl, focal }))
    }
}

/// The engine's view of one image argument (`name` in errors): decoded and preprocessed.
fn frame_of(img: ImageArg, name: &str, size: usize) -> Result<Frame, Error> {
    match img {
        ImageArg::Path(p) => {
            huprior3r::decode::probe_image(&p)?;
            Frame::open(&p, size)
        }
        ImageArg::Pixels(rgb) => Frame::from_rgb(rgb, name, size),
    }
}

/// One view: its frame and, with priors, its prior built from the depth maps.
fn view_of(
    frame: Frame,
    prior: Option<(DepthArg, Option<DepthArg>, Option<f64>)>,
    v: usize,
    size: usize,
    opts: &PriorOptions,
) -> Result<View, Error> {
    let prior = match prior {
        None => None,
        Some((mono, smpl, focal)) => {
            let (mono, mono_path) = load_depth_arg(mono, opts)?;
            let mono_name = mono_path.map_or_else(|| format!("mono_depth[{v}]"), |p| p.display().to_string());
            let smpl = match smpl {
                Some(s) => {
                    let (t, p) = load_depth_arg(s, opts)?;
                    Some((
                        t,
                        p.map_or_else(|| format!("smpl_depth[{v}]"), |p| p.display().to_string()),
                    ))
                }
                None => None,
            };
            Some(prepare_view_maps(
                (mono, &mono_name),
                smpl.as_ref().map(|(t, n)| (t.clone(), n.as_str())),
                focal,
                frame.original(),
                size,
                opts,
            )?)
        }
    };
    Ok(View { frame, prior })
}

#[pymethods]
impl Model {
    /// Loads a model folder (`config.json` + `model.safetensors`) or a single `.safetensors` file,
    /// with its weights as `dtype` (`"f32"` or `"f16"`) on `device` (default: `Device()`).
    #[staticmethod]
    #[pyo3(signature = (path, dtype="f32", device=None))]
    fn load(py: Python<'_>, path: PathBuf, dtype: &str, device: Option<&Bound<'_, Device>>) -> PyResult<Model> {
        let dtype = DType::parse(dtype).map_err(|e| py_err(input("dtype", e.to_string())))?;
        huprior3r::validate::model_path(&path).or_py()?;
        let device = match device {
            Some(d) => d.get().inner.clone(),
            None => Device::new(py, None, None, None, None, None)?.inner,
        };
        let net = py
            .detach(|| {
                Network::load(
                    &device,
                    &path,
                    LoadOptions {
                        dtype,
                        keep_host: false,
                    },
                )
            })
            .or_py()?;
        Ok(Model {
            net: Arc::new(net),
            device,
            path,
        })
    }

    /// The folder or file the model was loaded from.
    #[getter]
    fn path(&self) -> PathBuf {
        self.path.clone()
    }

    /// The device it runs on.
    #[getter]
    fn device(&self) -> Device {
        Device {
            inner: self.device.clone(),
        }
    }

    /// The weights' dtype on the device: `"f32"` or `"f16"`.
    #[getter]
    fn dtype(&self) -> &'static str {
        self.net.dtype().name()
    }

    /// The preprocessing size (long edge; 224 is the square-crop rule).
    #[getter]
    fn image_size(&self) -> usize {
        self.net.cfg.img_size.0
    }

    /// Whether the model has a depth-prior branch (Align3R / HuPrior3R): `pair` and `reconstruct`
    /// then need mono depths.
    #[getter]
    fn has_prior(&self) -> bool {
        self.net.prior_config().is_some()
    }

    /// Whether the model has the human-centric refinement network.
    #[getter]
    fn has_refine(&self) -> bool {
        self.net.has_refine()
    }

    /// Runs one image pair (the CLI's `huprior3r pair`) and returns its tensors by the names of
    /// `pair.safetensors`: `view1.pts3d` `[H, W, 3]`, `view1.conf` `[H, W]`,
    /// `view2.pts3d_in_other_view` `[H, W, 3]` (view 2's points in view 1's frame), `view2.conf`,
    /// then any intermediates, all float32.
    #[pyo3(signature = (
        img1, img2, *, mono_depth=None, smpl_depth=None, focal=None, refine="auto",
        image_size=None, depth_scale=None, resize_priors=false, ransac_iters=1000,
        ransac_tau=0.001, ransac_seed=0, refine_area_frac=0.25, refine_margin=0.1,
        refine_dilate=2, dump_intermediates=false
    ))]
    #[allow(clippy::too_many_arguments)]
    fn pair<'py>(
        &self,
        py: Python<'py>,
        img1: &Bound<'py, PyAny>,
        img2: &Bound<'py, PyAny>,
        mono_depth: Option<&Bound<'py, PyAny>>,
        smpl_depth: Option<&Bound<'py, PyAny>>,
        focal: Option<&Bound<'py, PyAny>>,
        refine: &str,
        image_size: Option<usize>,
        depth_scale: Option<f64>,
        resize_priors: bool,
        ransac_iters: usize,
        ransac_tau: f64,
        ransac_seed: u64,
        refine_area_frac: f64,
        refine_margin: f64,
        refine_dilate: usize,
        dump_intermediates: bool,
    ) -> PyResult<Bound<'py, PyDict>> {
        let prior = prior_options(depth_scale, resize_priors, ransac_iters, ransac_tau, ransac_seed);
        let mut opts = PairOptions::default()
            .dump_intermediates(dump_intermediates)
            .refine(refine_mode(refine).or_py()?)
            .refine_params(RefineParams {
                area_frac: refine_area_frac,
                margin: refine_margin,
                dilate: refine_dilate,
                ..RefineParams::default()
            })
            .prior(prior);
        opts.image_size = image_size;
        // Everything the arguments alone decide is checked before any device work.
        if let Some(s) = image_size {
            huprior3r::validate::image_size(s).or_py()?;
        }
        huprior3r::validate::refine_params(&opts.refine_params).or_py()?;
        huprior3r::validate::prior_options(depth_scale, &opts.prior.ransac).or_py()?;
        let a = image_arg(img1, "img1").or_py()?;
        let b = image_arg(img2, "img2").or_py()?;
        let priors = PairPriorArgs::parse(mono_depth, smpl_depth, focal, depth_scale).or_py()?;
        let net = Arc::clone(&self.net);
        let result = py
            .detach(move || -> Result<_, Error> {
                let size = opts.size_for(&net);
                let fa = frame_of(a, "img1", size)?;
                let fb = frame_of(b, "img2", size)?;
                let (pa, pb) = match priors {
                    None => (None, None),
                    Some(PairPriorArgs { mono, smpl, focal }) => {
                        let [m1, m2] = mono;
                        let (s1, s2) = match smpl {
                            Some([s1, s2]) => (Some(s1), Some(s2)),
                            None => (None, None),
                        };
                        (Some((m1, s1, focal[0])), Some((m2, s2, focal[1])))
                    }
                };
                let va = view_of(fa, pa, 0, size, &opts.prior)?;
                let vb = view_of(fb, pb, 1, size, &opts.prior)?;
                run_pair(&net, [&va, &vb], &opts)
            })
            .or_py()?;
        // The names and order of `huprior3r::pair::result_tensors` (pair.safetensors), moved
        // rather than cloned.
        let out = result.output;
        let mut tensors = vec![
            ("view1.pts3d".to_string(), out.pts3d),
            ("view1.conf".to_string(), out.conf),
            ("view2.pts3d_in_other_view".to_string(), out.pts3d_in_other_view),
            ("view2.conf".to_string(), out.conf2),
        ];
        tensors.extend(out.intermediates);
        convert::tensors_to_dict(py, tensors)
    }

    fn __repr__(&self) -> String {
        format!(
            "Model({:?}, dtype={:?}, image_size={}, prior={}, refine={})",
            self.path.display().to_string(),
            self.dtype(),
            self.image_size(),
            self.has_prior(),
            self.has_refine()
        )
    }
}

/// A path argument called `name` (str or os.PathLike).
fn path_arg(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<PathBuf> {
    obj.extract::<PathBuf>()
        .map_err(|_| py_err(input(name, "expected a path (str or os.PathLike)")))
}

/// Reconstructs a video (the CLI's `huprior3r reconstruct`): `frames` is a folder of PNG/JPEG
/// frames (natural sort), a video file (decoded with ffmpeg), or a list of frame files. Writes
/// everything into `out_dir` and returns the results as numpy arrays.
#[pyfunction]
#[pyo3(signature = (
    frames, out_dir, *, model, dtype="f32", graph="swinstride-5-noncyclic", stride=1,
    max_frames=None, image_size=None, mono_depth=None, smpl_depth=None, focals=None,
    default_focal=None, depth_scale=None, resize_priors=false, ransac_iters=1000,
    ransac_tau=0.001, ransac_seed=0, align_iters=300, fast=false, align_store="f16",
    batch_size=1, quiet=true, window=None, overlap=None
))]
#[allow(clippy::too_many_arguments)]
fn reconstruct<'py>(
    py: Python<'py>,
    frames: &Bound<'py, PyAny>,
    out_dir: PathBuf,
    model: &Bound<'py, PyAny>,
    dtype: &str,
    graph: &str,
    stride: usize,
    max_frames: Option<usize>,
    image_size: Option<usize>,
    mono_depth: Option<PathBuf>,
    smpl_depth: Option<PathBuf>,
    focals: Option<PathBuf>,
    default_focal: Option<f64>,
    depth_scale: Option<f64>,
    resize_priors: bool,
    ransac_iters: usize,
    ransac_tau: f64,
    ransac_seed: u64,
    align_iters: usize,
    fast: bool,
    align_store: &str,
    batch_size: usize,
    quiet: bool,
    window: Option<&Bound<'py, PyAny>>,
    overlap: Option<usize>,
) -> PyResult<Bound<'py, PyDict>> {
    let windowing = windowing_arg(window, overlap)?;
    let (frame_dir, frame_list) = if frames.is_instance_of::<pyo3::types::PyString>() || frames.hasattr("__fspath__")? {
        (path_arg(frames, "frames")?, None)
    } else {
        let list: Vec<PathBuf> = frames
            .try_iter()
            .and_then(|it| it.map(|f| f.and_then(|f| path_arg(&f, "frames"))).collect())
            .map_err(|_| {
                py_err(input(
                    "frames",
                    "expected a folder, a video file or a list of frame paths",
                ))
            })?;
        let dir = list
            .first()
            .and_then(|f| f.parent())
            .map_or_else(|| PathBuf::from("frames"), Path::to_path_buf);
        (dir, Some(list))
    };
    let mut opts = ReconstructOptions::new(frame_dir, &out_dir)
        .graph(graph)
        .align(AlignOptions {
            iters: align_iters,
            fast_init_only: fast,
            store: match align_store {
                "f16" => PointStore::F16,
                "f32" => PointStore::F32,
                o => {
                    return Err(py_err(input(
                        "align_store",
                        format!("`{o}`: expected \"f16\" or \"f32\""),
                    )))
                }
            },
            ..AlignOptions::default()
        })
        .quiet(quiet)
        .batch_size(batch_size)
        .windowing(windowing);
    opts.frame_list = frame_list;
    opts.stride = stride;
    opts.max_frames = max_frames;
    opts.image_size = image_size;
    opts.priors = match mono_depth {
        Some(d) => Some(FramePriors {
            mono_dir: d,
            smpl_dir: smpl_depth,
            focals,
            default_focal,
            opts: prior_options(depth_scale, resize_priors, ransac_iters, ransac_tau, ransac_seed),
        }),
        None if smpl_depth.is_some() || focals.is_some() || default_focal.is_some() => {
            return Err(py_err(Error::Usage(
                "smpl_depth / focals / default_focal need mono_depth".into(),
            )))
        }
        None => None,
    };
    huprior3r::reconstruct::preflight(&opts).or_py()?;
    let model: Py<Model> = match model.cast::<Model>() {
        Ok(m) => m.clone().unbind(),
        Err(_) => {
            let path = path_arg(model, "model")?;
            Py::new(py, Model::load(py, path, dtype, None)?)?
        }
    };
    let m = model.get();
    opts.model_path = Some(m.path.clone());
    let net = Arc::clone(&m.net);
    let mut r = py.detach(move || huprior3r::reconstruct(&net, &opts)).or_py()?;
    let (h, w) = r.network_hw;
    let stack = |maps: Vec<huprior3r::HostTensor>| -> PyResult<Bound<'py, PyAny>> {
        let n = maps.len();
        let mut data = Vec::with_capacity(n * h * w);
        for m in maps {
            data.extend_from_slice(&m.data);
        }
        convert::tensor_to_numpy(py, huprior3r::HostTensor::new(&[n, h, w], data).or_py()?)
    };
    let d = PyDict::new(py);
    d.set_item("depth", stack(std::mem::take(&mut r.depths))?)?;
    d.set_item("conf", stack(std::mem::take(&mut r.confidences))?)?;
    d.set_item("poses_c2w", convert::matrices_to_numpy(py, &r.poses_c2w)?)?;
    d.set_item("intrinsics", convert::matrices_to_numpy(py, &r.intrinsics)?)?;
    d.set_item(
        "frames",
        r.frames.iter().map(|f| f.display().to_string()).collect::<Vec<_>>(),
    )?;
    d.set_item("out_dir", r.out.display().to_string())?;
    d.set_item("pairs", r.pairs)?;
    d.set_item("pairs_computed", r.pairs_computed)?;
    d.set_item("pairs_cached", r.pairs_cached)?;
    d.set_item("loss", r.loss)?;
    d.set_item("divergence", r.divergence.clone())?;
    d.set_item("summary", r.summary())?;
    Ok(d)
}

/// `window` = None or "auto" (windows of 40 sharing 10 past 100 frames), "off", or a number of
/// frames per window; `overlap` only with a number (default 10). docs/pipeline.md §10.
fn windowing_arg(window: Option<&Bound<'_, PyAny>>, overlap: Option<usize>) -> PyResult<Windowing> {
    let w = match window {
        None => Windowing::Auto,
        Some(v) => {
            if let Ok(n) = v.extract::<usize>() {
                Windowing::Fixed {
                    window: n,
                    overlap: overlap.unwrap_or(huprior3r::reconstruct::AUTO_OVERLAP),
                }
            } else {
                match v.extract::<String>().as_deref() {
                    Ok("auto") => Windowing::Auto,
                    Ok("off") => Windowing::Off,
                    _ => {
                        return Err(py_err(input(
                            "window",
                            "expected a number of frames per window, \"auto\" or \"off\"",
                        )))
                    }
                }
            }
        }
    };
    if overlap.is_some() && !matches!(w, Windowing::Fixed { .. }) {
        return Err(py_err(input("overlap", "needs a numeric window")));
    }
    Ok(w)
}

/// A small ray-cast synthetic scene (`huprior3r::demo::render`; the `demo` command itself now runs a
/// `huprior3r synth` scene): `n_frames` frames of a person walking
/// in a room, seen by a moving camera, as numpy arrays.
#[pyfunction]
#[pyo3(signature = (n_frames=8, width=128, height=96, seed=7))]
fn demo_scene<'py>(
    py: Python<'py>,
    n_frames: usize,
    width: usize,
    height: usize,
    seed: u64,
) -> PyResult<Bound<'py, PyDict>> {
    if n_frames == 0
        || width == 0
        || height == 0
        || n_frames.saturating_mul(width).saturating_mul(height) > huprior3r::decode::MAX_PIXELS
    {
        return Err(py_err(input(
            "demo_scene",
            format!(
                "{n_frames} frames of {width}×{height}: each count must be ≥ 1 and all frames together at most {} pixels",
                huprior3r::decode::MAX_PIXELS
            ),
        )));
    }
    let scene = py.detach(|| huprior3r::demo::render(n_frames, width, height, seed));
    let (n, h, w) = (scene.frames.len(), scene.h, scene.w);
    let mut rgb = Vec::with_capacity(n * h * w * 3);
    let (mut depth, mut mono, mut smpl) = (Vec::new(), Vec::new(), Vec::new());
    let mut c2w = Vec::with_capacity(n);
    for f in &scene.frames {
        rgb.extend_from_slice(f.rgb.as_raw());
        depth.extend_from_slice(&f.depth);
        mono.extend_from_slice(&f.mono);
        smpl.extend_from_slice(&f.smpl);
        c2w.push(std::array::from_fn::<_, 4, _>(|i| {
            std::array::from_fn::<_, 4, _>(|j| f.c2w[(i, j)])
        }));
    }
    let maps = |v: Vec<f32>| {
        convert::tensor_to_numpy(
            py,
            huprior3r::HostTensor {
                shape: vec![n, h, w],
                data: v,
            },
        )
    };
    let d = PyDict::new(py);
    let rgb = numpy::ndarray::Array4::from_shape_vec((n, h, w, 3), rgb)
        .map_err(|e| pyo3::exceptions::PyRuntimeError::new_err(e.to_string()))?;
    d.set_item("rgb", numpy::IntoPyArray::into_pyarray(rgb, py))?;
    d.set_item("depth", maps(depth)?)?;
    d.set_item("mono", maps(mono)?)?;
    d.set_item("smpl", maps(smpl)?)?;
    d.set_item("c2w", convert::matrices_to_numpy(py, &c2w)?)?;
    d.set_item("focal", scene.focal)?;
    Ok(d)
}

/// The prior options `pair` and `reconstruct` both take as keyword arguments.
fn prior_options(depth_scale: Option<f64>, resize_priors: bool, iters: usize, tau: f64, seed: u64) -> PriorOptions {
    PriorOptions {
        depth_scale,
        resize_priors,
        ransac: RansacParams { iters, tau, seed },
    }
}

/// The crash tests' hook (the CLI's `HUPRIOR3R_PAUSE_AT` / `HUPRIOR3R_PAUSE_FILE`): from now on, at
/// the engine's named point (`cached-N`, `staged`, …) this process writes `marker` and sleeps
/// 120 s, to be killed there. Once per process; later calls do nothing.
#[pyfunction]
#[pyo3(name = "_pause_at")]
fn pause_at(point: String, marker: PathBuf) {
    huprior3r::out_dir::set_pause_point(point, marker);
}

#[pymodule]
#[pyo3(name = "_native")]
fn huprior3r_py(m: &Bound<'_, PyModule>) -> PyResult<()> {
    // The engine's warnings (a defaulted focal, a diverged alignment) go to stderr as in the CLI;
    // RUST_LOG overrides the level.
    // Mesa's device-select layer prints "XDG_RUNTIME_DIR is invalid" at every Vulkan instance
    // when that variable is unset; it only reorders adapters, which the engine ranks itself. As
    // in the CLI: off unless the user set it, before any instance exists.
    let environ = m.py().import("os")?.getattr("environ")?;
    environ.call_method1("setdefault", ("NODEVICE_SELECT", "1"))?;
    let _ = env_logger::Builder::from_env(env_logger::Env::default().default_filter_or("warn")).try_init();
    let py = m.py();
    m.add("Error", py.get_type::<exc::Error>())?;
    m.add("InputError", py.get_type::<exc::InputError>())?;
    m.add("FileError", py.get_type::<exc::FileError>())?;
    m.add("FormatError", py.get_type::<exc::FormatError>())?;
    m.add("OutputError", py.get_type::<exc::OutputError>())?;
    m.add("EngineError", py.get_type::<exc::EngineError>())?;
    m.add("ModelError", py.get_type::<exc::ModelError>())?;
    m.add("GeometryError", py.get_type::<exc::GeometryError>())?;
    m.add_class::<Device>()?;
    m.add_class::<Model>()?;
    m.add_function(wrap_pyfunction!(reconstruct, m)?)?;
    m.add_function(wrap_pyfunction!(demo_scene, m)?)?;
    m.add_function(wrap_pyfunction!(pause_at, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
