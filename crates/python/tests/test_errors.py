"""Every bad argument is one `huprior3r.Error` (of the subclass that says which kind) whose message
names the argument or file at fault and what is wrong with it."""

import numpy as np
import pytest

import huprior3r

from conftest import FIXTURES

GOLDEN = FIXTURES / "dust3r_tiny_linear"
IMG = GOLDEN / "imgA.png"
MAP = np.ones((48, 64), np.float32)  # a depth map of imgA's size


def test_the_classes_form_one_hierarchy():
    for cls in (huprior3r.InputError, huprior3r.FileError, huprior3r.FormatError, huprior3r.OutputError,
                huprior3r.EngineError, huprior3r.ModelError, huprior3r.GeometryError):
        assert issubclass(cls, huprior3r.Error) and cls.__module__ == "huprior3r"
    assert issubclass(huprior3r.Error, Exception)


@pytest.mark.parametrize("img, cls, words", [
    (FIXTURES / "no_such_image.png", huprior3r.FileError, ["no_such_image.png", "No such file"]),
    (GOLDEN / "config.json", huprior3r.InputError, ["config.json"]),
    (np.zeros((48, 64, 3), np.float32), huprior3r.InputError, ["img2", "uint8", "float32", "(48, 64, 3)"]),
    (np.zeros((48, 64), np.uint8), huprior3r.InputError, ["img2", "H×W×3", "(48, 64)"]),
    (np.zeros((48, 64, 4), np.uint8), huprior3r.InputError, ["img2", "(48, 64, 4)"]),
    (np.zeros((0, 64, 3), np.uint8), huprior3r.InputError, ["img2", "non-empty"]),
    (42, huprior3r.InputError, ["img2", "int"]),
])
def test_bad_images_name_the_argument(dust3r_tiny, img, cls, words):
    with pytest.raises(cls) as e:
        dust3r_tiny.pair(IMG, img)
    for w in words:
        assert w in str(e.value), (w, str(e.value))


@pytest.mark.parametrize("kwargs, words", [
    (dict(mono_depth=(np.ones((40, 64)), MAP)), ["mono_depth[0]", "64×40", "64×48"]),
    (dict(mono_depth=(MAP, np.zeros((48, 64)))), ["mono_depth[1]", "no finite positive value"]),
    (dict(mono_depth=(MAP, np.ones((48, 64), bool))), ["mono_depth[1]", "bool"]),
    (dict(mono_depth=(MAP, np.ones((48, 64, 2)))), ["mono_depth[1]", "(48, 64, 2)"]),
    (dict(mono_depth=MAP), ["mono_depth", "one per view"]),
    (dict(mono_depth=(MAP,)), ["mono_depth", "got 1"]),
    (dict(mono_depth=(MAP, FIXTURES / "no_such.npy")), ["no_such.npy"]),
    (dict(mono_depth=(MAP, MAP), smpl_depth=(MAP, np.ones((48, 60)))), ["smpl_depth[1]", "60×48"]),
    (dict(mono_depth=(MAP, MAP), focal=-3.0), ["focal[0]", "-3"]),
    (dict(mono_depth=(MAP, MAP), focal=(100.0, "wide")), ["focal[1]", "number"]),
    (dict(smpl_depth=(MAP, MAP)), ["need mono_depth"]),
    (dict(mono_depth=(MAP, MAP), refine="sometimes"), ["refine", "sometimes"]),
    (dict(mono_depth=(MAP, MAP), depth_scale=0.0), ["depth"]),
])
def test_bad_priors_name_the_argument(huprior3r_tiny, kwargs, words):
    with pytest.raises(huprior3r.Error) as e:
        huprior3r_tiny.pair(IMG, IMG, **kwargs)
    assert isinstance(e.value, (huprior3r.InputError, huprior3r.FileError)), type(e.value)
    for w in words:
        assert w in str(e.value), (w, str(e.value))


def test_priors_must_match_the_model(dust3r_tiny, huprior3r_tiny):
    with pytest.raises(huprior3r.ModelError, match="no depth-prior branch"):
        dust3r_tiny.pair(IMG, IMG, mono_depth=(MAP, MAP))
    with pytest.raises(huprior3r.ModelError, match="needs its priors"):
        huprior3r_tiny.pair(IMG, IMG)


def test_bad_models_and_devices_name_what_is_wrong(device, tmp_path):
    with pytest.raises(huprior3r.InputError, match="no_such_model"):
        huprior3r.Model.load(tmp_path / "no_such_model", device=device)
    with pytest.raises(huprior3r.InputError, match="dtype.*bf16"):
        huprior3r.Model.load(GOLDEN, dtype="bf16", device=device)
    (tmp_path / "broken").mkdir()
    (tmp_path / "broken" / "config.json").write_text("{ not json")
    (tmp_path / "broken" / "model.safetensors").write_bytes(b"\0" * 16)
    with pytest.raises(huprior3r.Error, match="broken"):
        huprior3r.Model.load(tmp_path / "broken", device=device)
    with pytest.raises(huprior3r.EngineError, match="no-such-adapter"):
        huprior3r.Device("no-such-adapter")
    with pytest.raises(huprior3r.EngineError, match="backend.*dx13"):
        huprior3r.Device(backend="dx13")


def test_bad_reconstructions_fail_before_any_work(huprior3r_tiny, tmp_path):
    out = tmp_path / "out"
    with pytest.raises(huprior3r.InputError, match="no_such_frames"):
        huprior3r.reconstruct(tmp_path / "no_such_frames", out, model=huprior3r_tiny)
    with pytest.raises(huprior3r.InputError, match="1 frame"):
        huprior3r.reconstruct([IMG], out, model=huprior3r_tiny)
    with pytest.raises(huprior3r.InputError, match="align_store"):
        huprior3r.reconstruct([IMG, IMG], out, model=huprior3r_tiny, align_store="f64")
    with pytest.raises(huprior3r.InputError, match="need mono_depth"):
        huprior3r.reconstruct([IMG, IMG], out, model=huprior3r_tiny, focals=tmp_path / "f.json")
    with pytest.raises(huprior3r.InputError, match="frames"):
        huprior3r.reconstruct(12, out, model=huprior3r_tiny)
    with pytest.raises(huprior3r.InputError, match="model"):
        huprior3r.reconstruct([IMG, GOLDEN / "imgB.png"], out, model=3)
    assert not out.exists(), "a refused reconstruction wrote nothing"
