"""`huprior3r.reconstruct` on the demo scene, against the CLI's `huprior3r reconstruct` on the same
files, and `demo_scene` against the scene src/demo.rs renders."""

import json

import numpy as np
import pytest
from PIL import Image

import huprior3r

from conftest import FIXTURES

N_FRAMES = 3
MODEL = FIXTURES / "huprior3r_tiny_ffm"
# The demo's reconstruction settings (src/demo.rs), fewer Adam iterations.
OPTIONS = dict(graph="swinstride-3-noncyclic", ransac_tau=0.01, align_iters=20)


@pytest.fixture(scope="module")
def scene_dir(tmp_path_factory):
    """The demo scene as a folder of frames, per-frame mono and SMPL depths and a focals file."""
    scene = huprior3r.demo_scene(N_FRAMES, 128, 96)
    root = tmp_path_factory.mktemp("scene")
    for d in ("frames", "mono", "smpl"):
        (root / d).mkdir()
    for k in range(N_FRAMES):
        Image.fromarray(scene["rgb"][k]).save(root / "frames" / f"frame_{k:04}.png")
        np.save(root / "mono" / f"frame_{k:04}.npy", scene["mono"][k])
        np.save(root / "smpl" / f"frame_{k:04}.npy", scene["smpl"][k])
    focals = {f"frame_{k:04}": scene["focal"] for k in range(N_FRAMES)}
    (root / "focals.json").write_text(json.dumps(focals))
    return root


@pytest.fixture(scope="module")
def cli_out(cli, scene_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("cli") / "rec"
    cli("reconstruct", "--model", MODEL, "--frames", scene_dir / "frames", "-o", out, "--quiet",
        "--mono-depth", scene_dir / "mono", "--smpl-depth", scene_dir / "smpl",
        "--focals", scene_dir / "focals.json", "--graph", OPTIONS["graph"],
        "--ransac-tau", OPTIONS["ransac_tau"], "--align-iters", OPTIONS["align_iters"])
    return out


@pytest.fixture(scope="module")
def py_result(huprior3r_tiny, scene_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("py") / "rec"
    return huprior3r.reconstruct(
        scene_dir / "frames", out, model=huprior3r_tiny,
        mono_depth=scene_dir / "mono", smpl_depth=scene_dir / "smpl", focals=scene_dir / "focals.json",
        **OPTIONS,
    )


def read_tum(path):
    """TUM trajectory lines `t tx ty tz qx qy qz qw` → (timestamps, [N, 4, 4] camera-to-world)."""
    rows = [list(map(float, line.split())) for line in path.read_text().splitlines()
            if line.strip() and not line.startswith("#")]
    poses = []
    for _, tx, ty, tz, qx, qy, qz, qw in rows:
        r = np.array([
            [1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qz * qw), 2 * (qx * qz + qy * qw)],
            [2 * (qx * qy + qz * qw), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qx * qw)],
            [2 * (qx * qz - qy * qw), 2 * (qy * qz + qx * qw), 1 - 2 * (qx * qx + qy * qy)],
        ])
        m = np.eye(4)
        m[:3, :3], m[:3, 3] = r, (tx, ty, tz)
        poses.append(m)
    return [r[0] for r in rows], np.array(poses)


def intrinsics_of(path):
    """The per-frame K matrices of intrinsics.json (a list of frames, or an object holding one)."""
    doc = json.loads(path.read_text())
    frames = doc if isinstance(doc, list) else next(v for v in doc.values() if isinstance(v, list))
    return np.array([f["K"] for f in frames], dtype=np.float64)


def test_results_have_the_shapes_and_values_of_a_reconstruction(py_result):
    r = py_result
    h, w = 48, 64  # the frames are 128×96 and the model's size is 64
    assert r["depth"].shape == (N_FRAMES, h, w) and r["depth"].dtype == np.float32
    assert r["conf"].shape == (N_FRAMES, h, w) and r["conf"].dtype == np.float32
    assert r["poses_c2w"].shape == (N_FRAMES, 4, 4) and r["poses_c2w"].dtype == np.float64
    assert r["intrinsics"].shape == (N_FRAMES, 3, 3)
    assert np.isfinite(r["depth"]).all() and (r["depth"] > 0).all()
    assert np.isfinite(r["conf"]).all() and np.isfinite(r["poses_c2w"]).all()
    rot = r["poses_c2w"][:, :3, :3]
    assert np.allclose(rot @ rot.transpose(0, 2, 1), np.eye(3), atol=1e-6)
    assert np.allclose(r["poses_c2w"][:, 3], [0, 0, 0, 1])
    k = r["intrinsics"]
    assert (k[:, 0, 0] > 0).all() and np.allclose(k[:, 2], [0, 0, 1]) and np.allclose(k[:, 1, 0], 0)
    assert [p.rsplit("/", 1)[-1] for p in r["frames"]] == [f"frame_{k:04}.png" for k in range(N_FRAMES)]
    assert r["pairs"] == r["pairs_computed"] > 0 and r["pairs_cached"] == 0
    assert r["divergence"] is None and all(np.isfinite(r["loss"]))


def test_results_equal_the_files_it_wrote(py_result):
    out = py_result["out_dir"]
    for k in range(N_FRAMES):
        assert np.load(f"{out}/depth_{k:04}.npy").tobytes() == py_result["depth"][k].tobytes()
        assert np.load(f"{out}/conf_{k:04}.npy").tobytes() == py_result["conf"][k].tobytes()


def test_reconstruction_agrees_with_the_cli(py_result, cli_out):
    r = py_result
    for k in range(N_FRAMES):
        want = np.load(cli_out / f"depth_{k:04}.npy")
        assert want.tobytes() == r["depth"][k].tobytes(), f"depth {k}: max |Δ| {np.abs(want - r['depth'][k]).max()}"
        assert np.load(cli_out / f"conf_{k:04}.npy").tobytes() == r["conf"][k].tobytes()
    stamps, poses = read_tum(cli_out / "poses_tum.txt")
    assert len(stamps) == N_FRAMES
    # poses_tum.txt keeps 9 decimals: equal up to that rounding
    assert np.abs(poses - r["poses_c2w"]).max() < 1e-7
    assert np.abs(intrinsics_of(cli_out / "intrinsics.json") - r["intrinsics"]).max() < 1e-9


def test_a_second_run_reads_the_pair_cache(huprior3r_tiny, py_result, scene_dir):
    again = huprior3r.reconstruct(
        scene_dir / "frames", py_result["out_dir"], model=huprior3r_tiny,
        mono_depth=scene_dir / "mono", smpl_depth=scene_dir / "smpl", focals=scene_dir / "focals.json",
        **OPTIONS,
    )
    assert again["pairs_cached"] == again["pairs"] and again["pairs_computed"] == 0
    assert again["depth"].tobytes() == py_result["depth"].tobytes()


def test_demo_scene_is_the_scene_src_demo_rs_describes():
    scene = huprior3r.demo_scene(3, 128, 96, seed=7)
    assert scene["rgb"].shape == (3, 96, 128, 3) and scene["rgb"].dtype == np.uint8
    assert scene["focal"] == pytest.approx(0.9 * 128)
    depth, mono, smpl = scene["depth"], scene["mono"], scene["smpl"]
    assert np.isfinite(depth).all() and (depth > 0).all()
    # the mono depth is 0.45·z + 0.3 plus noise in ±0.01; the SMPL depth is the true depth on the
    # body (a minority of the pixels) and 0 elsewhere
    assert np.abs(mono - (0.45 * depth + 0.3)).max() <= 0.01 + 1e-6
    body = smpl > 0
    assert 0 < body.mean() < 0.5 and np.array_equal(smpl[body], depth[body])
    # the camera moves: frames and poses differ; the same seed renders the same bytes
    assert not np.array_equal(scene["rgb"][0], scene["rgb"][2])
    assert np.abs(scene["c2w"][0] - scene["c2w"][2]).max() > 0.1
    again = huprior3r.demo_scene(3, 128, 96, seed=7)
    assert all(np.array_equal(again[k], scene[k]) for k in ("rgb", "depth", "mono", "smpl", "c2w"))


def test_windowed_alignment_agrees_with_the_cli(huprior3r_tiny, cli, scene_dir, tmp_path_factory):
    """window / overlap are the CLI's --window / --overlap (docs/pipeline.md §10)."""
    base = tmp_path_factory.mktemp("windowed")
    cli("reconstruct", "--model", MODEL, "--frames", scene_dir / "frames", "-o", base / "cli", "--quiet",
        "--mono-depth", scene_dir / "mono", "--smpl-depth", scene_dir / "smpl",
        "--focals", scene_dir / "focals.json", "--graph", OPTIONS["graph"],
        "--ransac-tau", OPTIONS["ransac_tau"], "--align-iters", OPTIONS["align_iters"],
        "--window", "2", "--overlap", "1")
    r = huprior3r.reconstruct(
        scene_dir / "frames", base / "py", model=huprior3r_tiny,
        mono_depth=scene_dir / "mono", smpl_depth=scene_dir / "smpl", focals=scene_dir / "focals.json",
        window=2, overlap=1, **OPTIONS,
    )
    summary = json.loads((base / "py" / "summary.json").read_text())
    assert summary["windows"]["frames"] == [[0, 1], [1, 2]]
    for k in range(N_FRAMES):
        assert np.load(base / "cli" / f"depth_{k:04}.npy").tobytes() == r["depth"][k].tobytes()


@pytest.mark.parametrize("kwargs, name", [
    (dict(window="sometimes"), "window"),
    (dict(window="auto", overlap=3), "overlap"),
    (dict(window=4, overlap=4), "--overlap"),
])
def test_bad_window_arguments_name_the_argument(huprior3r_tiny, scene_dir, tmp_path, kwargs, name):
    with pytest.raises(huprior3r.InputError, match=name):
        huprior3r.reconstruct(scene_dir / "frames", tmp_path / "out", model=huprior3r_tiny,
                              mono_depth=scene_dir / "mono", smpl_depth=scene_dir / "smpl",
                              focals=scene_dir / "focals.json", **kwargs)
    assert not (tmp_path / "out").exists()
