"""HuPrior3R / DUSt3R-family reconstruction on the huprior3r wgpu engine, from numpy.

Open a :class:`Device`, load a :class:`Model`, then run one image pair with
:meth:`Model.pair` or a whole video with :func:`reconstruct`. Images are ``H×W×3``
uint8 arrays or PNG/JPEG paths; depth maps are ``H×W`` real arrays or ``.npy`` /
16-bit PNG paths. Results are numpy arrays. Every engine error is an
:class:`Error` (a subclass says which kind) whose message names the thing at fault.
"""

import os
from pathlib import Path
from typing import Literal, Optional, Sequence, Tuple, TypedDict, Union, final

import numpy as np
import numpy.typing as npt

__version__: str
__all__ = [
    "Error", "InputError", "FileError", "FormatError", "OutputError", "EngineError", "ModelError",
    "GeometryError", "Device", "Model", "reconstruct", "demo_scene", "__version__",
]

_Path = Union[str, os.PathLike[str]]
_Image = Union[_Path, npt.NDArray[np.uint8]]
_Depth = Union[_Path, npt.NDArray[np.floating], npt.NDArray[np.integer]]

class Error(Exception):
    """Every error the engine raises; the message names the thing at fault."""

class InputError(Error):
    """An argument, option or input file is unusable (the message names it)."""

class FileError(Error):
    """Reading or writing a file or folder failed."""

class FormatError(Error):
    """A file's contents are not in the expected format."""

class OutputError(Error):
    """An output could not be produced."""

class EngineError(Error):
    """The GPU engine failed: no adapter, a device limit, a kernel, a graph."""

class ModelError(Error):
    """Loading or running a network failed (config, weights, inputs it needs)."""

class GeometryError(Error):
    """The CPU geometry rejected an input (a prior map, a pair graph, an alignment option)."""

@final
class Device:
    """A GPU device: a wgpu adapter, its queue, kernel tuning and pipeline cache.

    Arguments left ``None`` take what the CLI takes: ``HUPRIOR3R_ADAPTER``,
    ``HUPRIOR3R_BACKEND``, ``HUPRIOR3R_TUNING``, ``HUPRIOR3R_TUNING_CACHE``, ``HUPRIOR3R_NO_AUTOTUNE``, else the
    defaults (the first adapter, the tuning its type suggests, the cache in
    ``$XDG_CACHE_HOME/huprior3r`` or ``~/.cache/huprior3r``, autotuning on).
    Raises :class:`EngineError` when no adapter is found.
    """

    def __new__(
        cls,
        adapter: Optional[str] = None,
        *,
        backend: Optional[Literal["vulkan", "metal", "dx12", "gl"]] = None,
        tuning: Optional[Literal["gpu", "lavapipe"]] = None,
        tuning_cache: Optional[_Path] = None,
        autotune: Optional[bool] = None,
    ) -> "Device": ...
    @staticmethod
    def adapters() -> list[str]:
        """The adapters found, as ``huprior3r info`` lists them."""
    @property
    def name(self) -> str: ...
    @property
    def backend(self) -> str: ...
    @property
    def device_type(self) -> str: ...
    @property
    def tuning(self) -> Literal["gpu", "lavapipe"]: ...
    def report(self) -> str:
        """The capability report ``huprior3r info`` prints."""

_PairResult = dict[str, npt.NDArray[np.float32]]
"""``view1.pts3d`` [H, W, 3], ``view1.conf`` [H, W], ``view2.pts3d_in_other_view``
[H, W, 3] (view 2's points in view 1's frame), ``view2.conf`` [H, W], then any
intermediates: the tensors and names of the CLI's ``pair.safetensors``."""

@final
class Model:
    """A network on a device: DUSt3R / MonST3R, or Align3R / HuPrior3R (with a prior branch)."""

    @staticmethod
    def load(path: _Path, dtype: Literal["f32", "f16"] = "f32", device: Optional[Device] = None) -> "Model":
        """Loads a model folder (``config.json`` + ``model.safetensors``) or one ``.safetensors``
        file onto ``device`` (default: ``Device()``)."""
    @property
    def path(self) -> Path:
        """The folder or file it was loaded from."""
    @property
    def device(self) -> Device: ...
    @property
    def dtype(self) -> Literal["f32", "f16"]: ...
    @property
    def image_size(self) -> int: ...
    @property
    def has_prior(self) -> bool: ...
    @property
    def has_refine(self) -> bool: ...
    def pair(
        self,
        img1: _Image,
        img2: _Image,
        *,
        mono_depth: Optional[Tuple[_Depth, _Depth]] = None,
        smpl_depth: Optional[Tuple[_Depth, _Depth]] = None,
        focal: Union[None, float, Tuple[float, float]] = None,
        refine: Literal["auto", "on", "off"] = "auto",
        image_size: Optional[int] = None,
        depth_scale: Optional[float] = None,
        resize_priors: bool = False,
        ransac_iters: int = 1000,
        ransac_tau: float = 0.001,
        ransac_seed: int = 0,
        refine_area_frac: float = 0.25,
        refine_margin: float = 0.1,
        refine_dilate: int = 2,
        dump_intermediates: bool = False,
    ) -> _PairResult:
        """One image pair, as ``huprior3r pair`` runs it. Models with a prior branch need
        ``mono_depth`` (one map per view, at its image's resolution); ``smpl_depth`` and ``focal``
        (one number for both views, or one each) complete the human prior."""

class _ReconstructResult(TypedDict):
    depth: npt.NDArray[np.float32]
    """[N, H, W] per-frame depth at network resolution, alignment units."""
    conf: npt.NDArray[np.float32]
    """[N, H, W] the alignment's per-pixel confidence."""
    poses_c2w: npt.NDArray[np.float64]
    """[N, 4, 4] camera-to-world, OpenCV camera axes."""
    intrinsics: npt.NDArray[np.float64]
    """[N, 3, 3] K at network resolution."""
    frames: list[str]
    out_dir: str
    pairs: int
    pairs_computed: int
    pairs_cached: int
    loss: Tuple[float, float]
    divergence: Optional[str]
    summary: str

def reconstruct(
    frames: Union[_Path, Sequence[_Path]],
    out_dir: _Path,
    *,
    model: Union[Model, _Path],
    dtype: Literal["f32", "f16"] = "f32",
    graph: str = "swinstride-5-noncyclic",
    stride: int = 1,
    max_frames: Optional[int] = None,
    image_size: Optional[int] = None,
    mono_depth: Optional[_Path] = None,
    smpl_depth: Optional[_Path] = None,
    focals: Optional[_Path] = None,
    default_focal: Optional[float] = None,
    depth_scale: Optional[float] = None,
    resize_priors: bool = False,
    ransac_iters: int = 1000,
    ransac_tau: float = 0.001,
    ransac_seed: int = 0,
    align_iters: int = 300,
    fast: bool = False,
    align_store: Literal["f16", "f32"] = "f16",
    batch_size: int = 1,
    quiet: bool = True,
    window: Union[int, Literal["auto", "off"], None] = None,
    overlap: Optional[int] = None,
) -> _ReconstructResult:
    """A video, as ``huprior3r reconstruct`` runs it: ``frames`` is a folder of frames, a video
    file or a list of frame files; ``mono_depth`` / ``smpl_depth`` are folders of per-frame maps
    named after the frames, ``focals`` a JSON object ``{"<frame stem>": focal}``. Writes the
    CLI's outputs into ``out_dir`` (``model`` given as a path loads with ``dtype`` on
    ``Device()``). ``window`` / ``overlap`` are the CLI's ``--window`` / ``--overlap``: None or
    ``"auto"`` aligns in windows of 40 frames sharing 10 past 100 frames, ``"off"`` globally, a
    number in windows of that many frames (docs/pipeline.md §10)."""

class _DemoScene(TypedDict):
    rgb: npt.NDArray[np.uint8]
    """[N, H, W, 3]"""
    depth: npt.NDArray[np.float32]
    """[N, H, W] ground-truth depth (camera z)."""
    mono: npt.NDArray[np.float32]
    """[N, H, W] an affine, noisy copy of the depth."""
    smpl: npt.NDArray[np.float32]
    """[N, H, W] the body's depth, 0 elsewhere."""
    c2w: npt.NDArray[np.float64]
    """[N, 4, 4] camera-to-world, OpenCV axes."""
    focal: float

def demo_scene(n_frames: int = 8, width: int = 128, height: int = 96, seed: int = 7) -> _DemoScene:
    """The synthetic scene ``huprior3r demo`` reconstructs (a person walking in a room, a moving
    camera)."""

def _pause_at(point: str, marker: _Path) -> None:
    """Test hook (the CLI's ``HUPRIOR3R_PAUSE_AT``): from now on this process writes ``marker`` and
    sleeps 120 s at the engine's named point, to be killed there. Once per process."""
