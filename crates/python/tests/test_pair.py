"""`Model.pair` against the CLI's `huprior3r pair` (same engine, same inputs: the same bits), against
the official PyTorch forward of the golden fixture, from arrays as from files, and with the GIL
released while the device works."""

import json
import threading
import time

import numpy as np
from PIL import Image
from safetensors.numpy import load_file

import huprior3r

from conftest import FIXTURES

GOLDEN = FIXTURES / "dust3r_tiny_linear"
IMG_A, IMG_B = GOLDEN / "imgA.png", GOLDEN / "imgB.png"
RESULT_NAMES = ["view1.pts3d", "view1.conf", "view2.pts3d_in_other_view", "view2.conf"]


def assert_same_bits(got: dict, want: dict):
    assert list(got) == list(want) or sorted(got) == sorted(want), (sorted(got), sorted(want))
    for name, w in want.items():
        g = got[name]
        assert g.dtype == w.dtype and g.shape == w.shape, (name, g.dtype, g.shape, w.dtype, w.shape)
        assert g.tobytes() == w.tobytes(), f"{name}: max |Δ| {np.abs(g - w).max()}"


def test_pair_matches_the_cli_bit_for_bit(cli, dust3r_tiny, tmp_path):
    out = tmp_path / "pair_out"
    cli("pair", "--model", GOLDEN, IMG_A, IMG_B, "-o", out)
    want = load_file(str(out / "pair.safetensors"))
    got = dust3r_tiny.pair(IMG_A, IMG_B)
    assert list(got) == RESULT_NAMES
    assert_same_bits(got, want)
    assert got["view1.pts3d"].shape == (48, 64, 3) and got["view1.conf"].shape == (48, 64)
    assert (got["view1.conf"] >= 1).all() and (got["view2.conf"] >= 1).all()


def test_pair_matches_the_official_pytorch_forward(dust3r_tiny):
    # outputs.safetensors is the official DUSt3R forward (PyTorch, float32) on the same images.
    want = load_file(str(GOLDEN / "outputs.safetensors"))
    got = dust3r_tiny.pair(IMG_A, IMG_B)
    for name in RESULT_NAMES:
        g, w = got[name], want[name]
        assert g.shape == w.shape
        err = np.abs(g - w).max() / np.abs(w).max()
        assert err <= 1e-4, f"{name}: max|Δ|/max|ref| = {err:.3e}"


def golden_pixels(view: str) -> np.ndarray:
    """The golden network input `[1, 3, H, W]` (x = (p/255 − 0.5)/0.5) back to H×W×3 uint8."""
    x = load_file(str(GOLDEN / "inputs.safetensors"))[f"{view}.img"][0]
    return np.rint((x.transpose(1, 2, 0) * 0.5 + 0.5) * 255).astype(np.uint8)


def test_pair_from_arrays_equals_pair_from_files(dust3r_tiny):
    a = np.asarray(Image.open(IMG_A).convert("RGB"))
    b = np.asarray(Image.open(IMG_B).convert("RGB"))
    # the images are the golden inputs (64×48, not resized), so Pillow and the golden data agree
    assert np.array_equal(a, golden_pixels("view1")) and np.array_equal(b, golden_pixels("view2"))
    from_files = dust3r_tiny.pair(IMG_A, IMG_B)
    assert_same_bits(dust3r_tiny.pair(a, b), from_files)
    # any memory layout: a Fortran-ordered copy and a strided view of a bigger buffer
    wide = np.zeros((a.shape[0], a.shape[1] * 2, 3), np.uint8)
    wide[:, ::2] = b
    assert_same_bits(dust3r_tiny.pair(np.asfortranarray(a), wide[:, ::2]), from_files)


def test_results_are_the_readback_buffers_themselves(dust3r_tiny):
    got = dust3r_tiny.pair(IMG_A, IMG_B)
    for name, a in got.items():
        # numpy views of the engine's own buffers (no copy after the readback), writable, C order
        assert type(a.base).__name__ == "PySliceContainer", (name, type(a.base))
        assert a.flags.c_contiguous and a.flags.writeable and a.dtype == np.float32


def write_demo_inputs(dir, scene, k):
    """Frame k of a demo scene as the CLI reads it: PNG image, `.npy` mono and SMPL depths."""
    img = dir / f"frame{k}.png"
    Image.fromarray(scene["rgb"][k]).save(img)
    mono, smpl = dir / f"mono{k}.npy", dir / f"smpl{k}.npy"
    np.save(mono, scene["mono"][k])
    np.save(smpl, scene["smpl"][k])
    return img, mono, smpl


def test_pair_with_priors_matches_the_cli(cli, huprior3r_tiny, tmp_path):
    scene = huprior3r.demo_scene(3, 128, 96)
    (img1, mono1, smpl1), (img2, mono2, smpl2) = (write_demo_inputs(tmp_path, scene, k) for k in (0, 2))
    f = scene["focal"]
    out = tmp_path / "pair_out"
    cli("pair", "--model", FIXTURES / "huprior3r_tiny_ffm", img1, img2, "-o", out,
        "--mono-depth", mono1, mono2, "--smpl-depth", smpl1, smpl2, "--focal", f, f)
    want = load_file(str(out / "pair.safetensors"))
    from_files = huprior3r_tiny.pair(img1, img2, mono_depth=(mono1, mono2), smpl_depth=(smpl1, smpl2), focal=(f, f))
    assert_same_bits(from_files, want)
    # the same maps as arrays (float64 here: converted to float32 as the .npy reader converts)
    from_arrays = huprior3r_tiny.pair(
        scene["rgb"][0], scene["rgb"][2],
        mono_depth=(scene["mono"][0].astype(np.float64), scene["mono"][2]),
        smpl_depth=[scene["smpl"][0], scene["smpl"][2]],
        focal=f,
    )
    assert_same_bits(from_arrays, want)
    # the priors changed the result: without the SMPL depth the network sees other inputs
    no_smpl = huprior3r_tiny.pair(img1, img2, mono_depth=(mono1, mono2), focal=f)
    assert not np.array_equal(no_smpl["view1.pts3d"], want["view1.pts3d"])


def test_device_work_runs_without_the_gil(dust3r_tiny):
    # The main thread keeps running Python while another thread is inside one model.pair call: it
    # ticks about once a millisecond, and can only while the call has released the GIL. (Held, a
    # few ticks still slip in while the worker runs Python around the call: up to the 5 ms switch
    # interval at each end, so the call is made long, ~1 s, at 256 px.)
    dust3r_tiny.pair(IMG_A, IMG_B, image_size=256)  # graph compiled and cached: the timed call is the forward
    window = {}

    def work():
        window["start"] = time.perf_counter()
        dust3r_tiny.pair(IMG_A, IMG_B, image_size=256)
        window["end"] = time.perf_counter()

    ticks, last = [], time.perf_counter()
    t = threading.Thread(target=work)
    t.start()
    while t.is_alive():
        now = time.perf_counter()
        if now - last >= 0.001:
            ticks.append(now)
            last = now
    t.join()
    start, end = window["start"], window["end"]
    inside = sum(start < x < end for x in ticks)
    ms = (end - start) * 1e3
    assert ms > 100, f"the call took {ms:.1f} ms, too short to tell"
    assert inside >= 0.1 * ms, f"{inside} ticks in {ms:.0f} ms: the GIL was held during device work"


def test_device_and_model_report_what_they_are(device, dust3r_tiny, huprior3r_tiny):
    assert device.name and device.backend == "Vulkan" and device.tuning in ("gpu", "lavapipe")
    assert any(device.name in a for a in huprior3r.Device.adapters())
    assert device.name in device.report()
    assert dust3r_tiny.image_size == json.loads((GOLDEN / "config.json").read_text())["img_size"][0] == 64
    assert dust3r_tiny.image_size == 64 and dust3r_tiny.dtype == "f32"
    assert not dust3r_tiny.has_prior and huprior3r_tiny.has_prior
    assert dust3r_tiny.path.name == "dust3r_tiny_linear"
    f16 = huprior3r.Model.load(GOLDEN, dtype="f16", device=device)
    assert f16.dtype == "f16"
    got = f16.pair(IMG_A, IMG_B)["view1.pts3d"]
    want = load_file(str(GOLDEN / "outputs.safetensors"))["view1.pts3d"]
    assert np.abs(got - want).max() / np.abs(want).max() <= 1e-3
