"""`huprior3r.dataset` without Ray: which folders are videos, the arguments it refuses before any
work, the in-process engine against plain `huprior3r.reconstruct` calls (a broken video fails
naming itself, the others finish), and the plain path for clusters without Ray: the Slurm array
script (tools/slurm/reconstruct_array.sh, one CLI call per video) run as its array tasks, with
`collect` building the report from the folders it wrote."""

import json
import os
import subprocess
import sys

import pytest

import huprior3r
from huprior3r import dataset

from conftest import REPO, cli_binary
from dataset_common import BROKEN, BROKEN_FILE, CLI_FLAGS, MODEL, OPTIONS, assert_same_outputs

SLURM_SCRIPT = REPO / "tools" / "slurm" / "reconstruct_array.sh"


@pytest.fixture(scope="module")
def data(video_dataset):
    return video_dataset


def test_discover_reads_the_synth_layout_frame_folders_and_video_files(data, tmp_path):
    videos = dataset.discover(data["root"])
    assert [v.name for v in videos] == [BROKEN] + data["names"]
    v = videos[1]
    d = data["root"] / v.name
    assert (v.frames, v.mono_depth, v.smpl_depth, v.focals) == (
        str(d / "rgb"), str(d / "mono"), str(d / "smpl"), str(d / "focals.json"))
    # a folder of frames (no priors), a video file, and entries that are neither
    (tmp_path / "plain").mkdir()
    (tmp_path / "plain" / "0001.png").write_bytes(b"")
    (tmp_path / "clip.mp4").write_bytes(b"")
    (tmp_path / "notes.txt").write_text("")
    (tmp_path / "empty").mkdir()
    assert dataset.discover(tmp_path) == [
        dataset.Video("clip", str(tmp_path / "clip.mp4")), dataset.Video("plain", str(tmp_path / "plain"))]
    # `list` prints the same, one tab-separated line per video (empty fields kept)
    p = subprocess.run([sys.executable, "-m", "huprior3r.dataset", "list", str(tmp_path)],
                       capture_output=True, text=True, check=True)
    assert p.stdout.splitlines() == [f"clip\t{tmp_path / 'clip.mp4'}\t\t\t", f"plain\t{tmp_path / 'plain'}\t\t\t"]


@pytest.mark.parametrize("kwargs, message", [
    (dict(options={"grpah": "swin-3"}), "options: 'grpah' not a dataset-wide reconstruct option"),
    (dict(options={"frames": "x"}), "options: 'frames' not a dataset-wide"),
    (dict(device={"adaptor": "0"}), "device: 'adaptor' not a huprior3r.Device keyword"),
    (dict(engine="dask"), "engine 'dask': expected"),
    (dict(max_attempts=0), "max_attempts 0: expected an integer ≥ 1"),
    (dict(workers=0, engine="ray"), "workers 0: expected an integer ≥ 1"),
    (dict(workers=2), "workers 2: the local engine runs one worker"),
    (dict(model="no/such/model"), "model no/such/model: no such folder or file"),
    (dict(videos=[]), "videos: the dataset is empty"),
    (dict(videos=[dataset.Video("a", "x"), dataset.Video("a", "y")]), "video name 'a': two videos have it"),
    (dict(videos=[dataset.Video("a/b", "x")]), "video name 'a/b': not usable"),
    (dict(videos=[dataset.Video("report.json", "x")]), "video name 'report.json': not usable"),
    (dict(videos="no/such/dataset"), "no/such/dataset: not a folder of videos"),
    (dict(model=None, engine="ray"), "model: a loaded huprior3r.Model stays in this process"),
])
def test_bad_arguments_fail_naming_the_one_at_fault_before_any_work(kwargs, message, huprior3r_tiny, tmp_path):
    out = tmp_path / "out"
    args = dict(videos=[dataset.Video("v", "frames")], model=MODEL)
    args.update(kwargs)
    if args["model"] is None:
        args["model"] = huprior3r_tiny
    with pytest.raises(dataset.DatasetError) as e:
        dataset.run(args.pop("videos"), out, **args)
    assert message in str(e.value)
    assert not out.exists()


def test_a_model_that_does_not_load_is_an_error_naming_it_and_nothing_is_written(data, tmp_path):
    model = tmp_path / "not_a_model"
    model.mkdir()
    (model / "config.json").write_text("{")
    out = tmp_path / "out"
    with pytest.raises(dataset.DatasetError) as e:
        dataset.run(data["root"], out, model=model)
    assert str(e.value).startswith(f"model {model}: InputError: ") and "no model.safetensors" in str(e.value)
    assert not out.exists()


def test_a_folder_without_videos_is_an_error(tmp_path):
    (tmp_path / "notes.txt").write_text("")
    with pytest.raises(dataset.DatasetError, match="no videos"):
        dataset.discover(tmp_path)


def test_local_engine_writes_the_single_process_outputs_and_reports_the_broken_video(data, huprior3r_tiny, tmp_path):
    out = tmp_path / "out"
    events = []
    # the session's loaded model: the local engine runs on its device as it is
    doc = dataset.run(data["root"], out, model=huprior3r_tiny, options=OPTIONS, progress=events.append)
    assert doc["counts"] == {"done": 3, "failed": 1, "running": 0, "pending": 0}
    assert doc["model"] == str(MODEL) and doc["engine"] == "local" and doc["workers"] == 1
    videos = {v["name"]: v for v in doc["videos"]}
    for name in data["names"]:
        assert videos[name]["status"] == "done" and videos[name]["attempts"] == 1
        assert_same_outputs(out / name, data["ref"] / name)
    bad = videos[BROKEN]
    assert bad["status"] == "failed" and bad["attempts"] == 1 and bad["errors"] == [bad["error"]]
    assert bad["error"].startswith(f"video {BROKEN}: InputError: ") and BROKEN_FILE in bad["error"]
    assert json.loads((out / "report.json").read_text())["videos"] == doc["videos"]
    assert [e["status"] for e in events] == ["running", "failed"] + ["running", "done"] * 3
    assert [e["counts"]["done"] for e in events if e["status"] == "done"] == [1, 2, 3]
    # a second run skips the videos the report lists as done with these settings; the broken one
    # runs again; other options or a missing summary.json run a video again
    (out / data["names"][1] / "summary.json").unlink()
    events = []
    again = dataset.run(data["root"], out, model=huprior3r_tiny, options=OPTIONS, progress=events.append)
    assert [(e["name"], e["status"]) for e in events] == [
        (BROKEN, "running"), (BROKEN, "failed"), (data["names"][1], "running"), (data["names"][1], "done")]
    skipped = {v["name"]: v for v in again["videos"] if v.get("skipped")}
    assert sorted(skipped) == [data["names"][0], data["names"][2]]
    assert all(skipped[n] == dict(videos[n], skipped=True) for n in skipped)
    assert_same_outputs(out / data["names"][1], data["ref"] / data["names"][1])
    other = dataset.run(data["root"], out, model=huprior3r_tiny, options=dict(OPTIONS, align_iters=19), progress=None)
    assert not any(v.get("skipped") for v in other["videos"]) and other["counts"]["done"] == 3


def test_the_slurm_array_script_runs_one_video_per_task_and_collect_reports_them(data, tuning_cache, tmp_path):
    videos = tmp_path / "videos.tsv"
    p = subprocess.run([sys.executable, "-m", "huprior3r.dataset", "list", str(data["root"])],
                       capture_output=True, text=True, check=True)
    videos.write_text(p.stdout)
    out = tmp_path / "out"
    env = dict(os.environ, VIDEOS=str(videos), OUT=str(out), MODEL=str(MODEL), HUPRIOR3R_BIN=str(cli_binary()),
               HUPRIOR3R_NO_AUTOTUNE="1", HUPRIOR3R_TUNING_CACHE=str(tuning_cache))
    # task 0 is the broken video (names sort `broken` first), task 1 the first good one
    codes = [subprocess.run(["bash", str(SLURM_SCRIPT), *CLI_FLAGS], env=dict(env, SLURM_ARRAY_TASK_ID=str(k)),
                            capture_output=True, text=True).returncode for k in (0, 1)]
    assert codes[0] != 0 and codes[1] == 0
    good = data["names"][0]
    assert_same_outputs(out / good, data["ref"] / good)
    # a task id past the list is an error naming the list
    p = subprocess.run(["bash", str(SLURM_SCRIPT)], env=dict(env, SLURM_ARRAY_TASK_ID="9"), capture_output=True,
                       text=True)
    assert p.returncode == 2 and f"{videos}: no line 10 for array task 9 (4 videos)" in p.stderr
    doc = dataset.collect(data["root"], out)
    assert doc["counts"] == {"done": 1, "failed": 1, "running": 0, "pending": 2}
    videos_ = {v["name"]: v for v in doc["videos"]}
    assert videos_[good]["status"] == "done" and videos_[good]["frames"] == 4 and videos_[good]["pairs"] == 8
    assert videos_[BROKEN]["status"] == "failed" and BROKEN_FILE in videos_[BROKEN]["error"]
    assert videos_[data["names"][1]]["status"] == "pending"
    assert json.loads((out / "report.json").read_text())["counts"] == doc["counts"]


def test_the_command_line_refuses_bad_arguments_with_exit_status_2(data, tmp_path, capsys):
    out = tmp_path / "out"
    base = ["run", str(data["root"]), "-o", str(out), "--model", str(MODEL)]
    assert dataset.main(base + ["--set", "graph"]) == 2
    assert "error: --set 'graph': expected KEY=VALUE" in capsys.readouterr().err
    assert dataset.main(base + ["--set", "align_iters=20", "--set", "grpah=swin-3"]) == 2
    assert "error: options: 'grpah' not a dataset-wide reconstruct option" in capsys.readouterr().err
    assert dataset.main(["run", str(data["root"]), "-o", str(out), "--model", "no/such/model"]) == 2
    assert "error: model no/such/model: no such folder or file" in capsys.readouterr().err
    assert not out.exists()
    # --set values are JSON where they parse as JSON, else strings
    assert dataset._parse_set(["align_iters=20", "graph=swin-3", "fast=true", "default_focal=50.5"]) == {
        "align_iters": 20, "graph": "swin-3", "fast": True, "default_focal": 50.5}


def test_a_ray_gpu_id_picks_the_gpu_adapter_of_that_rank():
    adapters = ["[0] llvmpipe (LLVM 15.0.6, 256 bits) (Cpu, Vulkan, driver Mesa 23.2)",
                "[1] NVIDIA H100 80GB HBM3 (DiscreteGpu, Vulkan, driver 550.54)",
                "[2] NVIDIA H100 80GB HBM3 (DiscreteGpu, Vulkan, driver 550.54)",
                "[3] AMD Radeon Graphics (IntegratedGpu, Vulkan, driver radv)"]
    assert [dataset._gpu_adapter(r, adapters) for r in range(3)] == ["1", "2", "3"]
    with pytest.raises(huprior3r.EngineError, match="Ray assigned GPU 3 but wgpu lists 3 GPU adapter"):
        dataset._gpu_adapter(3, adapters)
    # this box: lavapipe only, and the real list has the same layout
    real = huprior3r.Device.adapters()
    assert real and all(a.startswith(f"[{i}] ") and a.endswith(")") for i, a in enumerate(real))
