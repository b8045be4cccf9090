"""`huprior3r.dataset.run(engine="ray")` on a local Ray instance with two workers: three tiny-model
videos and a broken one. Every good video's outputs are the bytes a single-process run writes; the
worker running one video is SIGKILLed mid-run (after its second pair is cached) and the video is
retried on a new worker, resuming from the pair cache; the broken video's error names it and stays
in the report while the others finish.

Ray is imported at the top on purpose: where it is not installed this file fails, it never skips.
Select it alone with `pytest crates/python/tests/test_dataset_ray.py`.
"""

import json
import os
import signal
import threading
import time

os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")  # no usage report from CI
import ray  # noqa: E402
import pytest  # noqa: E402

from huprior3r import dataset  # noqa: E402

from dataset_common import BROKEN, BROKEN_FILE, MODEL, OPTIONS, assert_same_outputs  # noqa: E402

KILLED = "scene_0001"


def kill_when_paused(marker, lock, killed):
    """Waits for the paused worker's marker, then SIGKILLs the process that holds the video's lock."""
    deadline = time.monotonic() + 120
    while not marker.exists():
        if time.monotonic() > deadline:
            killed["error"] = f"{marker} never appeared"
            return
        time.sleep(0.05)
    pid = int(lock.read_text().split()[0])
    killed["pid"] = pid
    if pid == os.getpid():
        killed["error"] = "the lock is held by the test process itself"
        return
    os.kill(pid, signal.SIGKILL)


@pytest.fixture(scope="module")
def ray_run(video_dataset, tuning_cache, tmp_path_factory):
    root, names, ref = video_dataset["root"], video_dataset["names"], video_dataset["ref"]
    out = tmp_path_factory.mktemp("ray-out")
    marker = tmp_path_factory.mktemp("pause") / "paused"
    killed = {}
    killer = threading.Thread(target=kill_when_paused, args=(marker, out / KILLED / ".lock", killed))
    killer.start()
    events = []
    assert not ray.is_initialized()
    doc = dataset.run(root, out, model=MODEL, options=OPTIONS, engine="ray", workers=2,
                      device=dict(autotune=False, tuning_cache=str(tuning_cache)),
                      progress=events.append, _pause=(KILLED, "cached-2", str(marker)))
    killer.join()
    return dict(names=names, ref=ref, out=out, doc=doc, killed=killed, events=events)


def test_every_good_video_is_done_and_identical_to_a_single_process_run(ray_run):
    doc, out = ray_run["doc"], ray_run["out"]
    assert doc["counts"] == {"done": 3, "failed": 1, "running": 0, "pending": 0}
    videos = {v["name"]: v for v in doc["videos"]}
    assert sorted(videos) == sorted(ray_run["names"] + [BROKEN])
    for name in ray_run["names"]:
        assert videos[name]["status"] == "done" and videos[name]["error"] is None
        assert videos[name]["frames"] == 4 and videos[name]["seconds"] > 0
        assert_same_outputs(out / name, ray_run["ref"] / name)


def test_two_workers_ran_on_their_own_cores(ray_run):
    doc = ray_run["doc"]
    info = doc["worker_info"]
    # the two workers, then the one that replaced the killed worker on the cores it freed, if it
    # was up before the other worker had finished the videos
    assert doc["engine"] == "ray" and doc["workers"] == 2 and len(info) in (2, 3)
    assert len({w["pid"] for w in info}) == len(info) and ray_run["killed"]["pid"] in {w["pid"] for w in info[:2]}
    cores = [set(w["cores"]) for w in info[:2]]
    assert all(len(c) == doc["threads"] for c in cores) and not cores[0] & cores[1]
    killed = next(w for w in info[:2] if w["pid"] == ray_run["killed"]["pid"])
    assert all(w["cores"] == killed["cores"] for w in info[2:])
    done = [v for v in doc["videos"] if v["status"] == "done"]
    # each video ran on one worker's cores only, and both first workers took videos (the killed
    # one at least the killed attempt)
    assert all(set(v["cores"]) in cores for v in done)
    ran = {v["pid"] for v in doc["videos"]} | {ray_run["killed"]["pid"]}
    assert ran <= {w["pid"] for w in info} and {w["pid"] for w in info[:2]} <= ran


def test_a_killed_worker_is_retried_and_the_video_resumes_from_its_cache(ray_run):
    killed = ray_run["killed"]
    assert "error" not in killed, killed.get("error")
    v = next(v for v in ray_run["doc"]["videos"] if v["name"] == KILLED)
    assert v["status"] == "done" and v["attempts"] == 2, v
    assert len(v["errors"]) == 1 and v["errors"][0].startswith(f"video {KILLED}: worker died"), v["errors"]
    assert v["pid"] != killed["pid"]
    # the killed attempt had cached two pairs: the retry read them instead of computing them
    assert v["pairs_cached"] == 2 and v["pairs_computed"] == v["pairs"] - 2, v


def test_a_broken_video_fails_naming_itself_and_the_others_finish(ray_run):
    v = next(v for v in ray_run["doc"]["videos"] if v["name"] == BROKEN)
    assert v["status"] == "failed" and v["attempts"] == 1  # an input error is not retried
    assert v["error"].startswith(f"video {BROKEN}: InputError: "), v["error"]
    assert BROKEN_FILE in v["error"] and f"{BROKEN}/mono" in v["error"]
    assert not (ray_run["out"] / BROKEN / "summary.json").exists()


def test_the_report_on_disk_is_the_returned_one_and_progress_was_reported(ray_run):
    doc, out = ray_run["doc"], ray_run["out"]
    on_disk = json.loads((out / "report.json").read_text())
    assert on_disk["format"] == "huprior3r-dataset-report/1"
    assert on_disk["videos"] == doc["videos"] and on_disk["counts"] == doc["counts"]
    # one "running" event per attempt, one final event per attempt's outcome
    attempts = sum(v["attempts"] for v in doc["videos"])
    assert sum(e["status"] == "running" for e in ray_run["events"]) == attempts == 5
    last = ray_run["events"][-1]["counts"]
    assert last["done"] + last["failed"] == 4
    assert not ray.is_initialized()  # the instance the run started is stopped again
