"""HuPrior3R / DUSt3R-family reconstruction on the huprior3r wgpu engine, from numpy.

Open a :class:`Device`, load a :class:`Model`, then run one image pair with
:meth:`Model.pair` or a whole video with :func:`reconstruct`. Images are ``H×W×3``
uint8 arrays or PNG/JPEG paths; depth maps are ``H×W`` real arrays or ``.npy`` /
16-bit PNG paths. Results are numpy arrays. Every engine error is an
:class:`Error` (a subclass says which kind) whose message names the thing at fault.

A dataset of videos runs with :mod:`huprior3r.dataset` (in this process, or over Ray: one
worker per device; docs/datasets.md). It is not imported here, so ``import huprior3r`` never
imports Ray.
"""

# The engine is the compiled extension `_native` (src/lib.rs); this package re-exports it so that
# pure-Python modules (the dataset runner) can ship beside it in one wheel.
from ._native import (
    Device,
    EngineError,
    Error,
    FileError,
    FormatError,
    GeometryError,
    InputError,
    Model,
    ModelError,
    OutputError,
    __version__,
    demo_scene,
    reconstruct,
)

__all__ = [
    "Error", "InputError", "FileError", "FormatError", "OutputError", "EngineError", "ModelError",
    "GeometryError", "Device", "Model", "reconstruct", "demo_scene", "__version__",
]
