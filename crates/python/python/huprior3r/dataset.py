"""Reconstruct a dataset of videos: every video into its own output folder, with a JSON report of
the whole run (per video: status, error text, attempts, seconds), in this process or spread over
a Ray cluster (one worker per device, each holding the loaded model; videos are its tasks; a video
whose worker died is retried on another). docs/datasets.md describes the design and the plain
alternative for clusters without Ray (one CLI call per video, tools/slurm).

    python -m huprior3r.dataset run ROOT -o OUT --model MODEL [--engine ray --workers 2]
    python -m huprior3r.dataset list ROOT        # the videos, one tab-separated line each
    python -m huprior3r.dataset collect ROOT -o OUT   # the report of a run made without this runner

Each attempt at a video is one `huprior3r.reconstruct` into OUT/<name>, which is already a
transaction: it holds OUT/<name>/.lock (a dead holder's lock is taken over), keeps every pair's
prediction in OUT/<name>/cache as it goes, and commits its outputs with summary.json renamed in
last. A retry after a killed attempt therefore resumes from the cached pairs and writes the bytes an
uninterrupted run writes; a folder without summary.json holds no finished result.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
import traceback
from collections import deque
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Callable, Dict, Iterable, List, Optional, Sequence, Union

import huprior3r

REPORT_FORMAT = "huprior3r-dataset-report/1"
REPORT_NAME = "report.json"
VIDEO_SUFFIXES = (".mp4", ".mov", ".mkv", ".avi", ".webm", ".m4v")
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")

# `huprior3r.reconstruct` keywords a dataset run may set for all its videos; the per-video inputs
# (frames, mono_depth, smpl_depth, focals) come from each Video, the model from the run.
OPTION_NAMES = frozenset({
    "graph", "stride", "max_frames", "image_size", "default_focal", "depth_scale", "resize_priors",
    "ransac_iters", "ransac_tau", "ransac_seed", "align_iters", "fast", "align_store", "batch_size",
    "window", "overlap",
})
DEVICE_NAMES = frozenset({"adapter", "backend", "tuning", "tuning_cache", "autotune"})

# Errors about a video's own inputs give the same error on every attempt: they are not retried.
# Everything else (a worker that died, a lost device, a full disk, an unexpected exception) is.
FINAL_ERRORS = (huprior3r.InputError, huprior3r.FormatError, huprior3r.GeometryError, huprior3r.ModelError)

PathLike = Union[str, os.PathLike]


class DatasetError(ValueError):
    """A dataset run's own arguments are unusable (the message names the one at fault); raised
    before any video is started."""


@dataclass(frozen=True)
class Video:
    """One video of a dataset: its frames (a folder of frames or a video file) and, for Align3R /
    HuPrior3R models, its prior folders and focals file, as `huprior3r.reconstruct` takes them.
    `name` is unique in the dataset and names its output folder OUT/<name>."""

    name: str
    frames: str
    mono_depth: Optional[str] = None
    smpl_depth: Optional[str] = None
    focals: Optional[str] = None


def discover(root: PathLike) -> List[Video]:
    """The videos under `root`, sorted by name: a subfolder with `rgb/` or `frames/` (the layout
    `huprior3r synth` writes) is a video with the `mono/`, `smpl/` and `focals.json` beside them
    when present; a subfolder holding frames is a video without priors; a video file is one too."""
    root = Path(root)
    if not root.is_dir():
        raise DatasetError(f"{root}: not a folder of videos")
    videos = []
    for entry in sorted(root.iterdir(), key=lambda p: p.name):
        if entry.name.startswith("."):
            continue
        if entry.is_file() and entry.suffix.lower() in VIDEO_SUFFIXES:
            videos.append(Video(entry.stem, str(entry)))
            continue
        if not entry.is_dir():
            continue
        frames = next((entry / d for d in ("rgb", "frames") if (entry / d).is_dir()), None)
        if frames is None:
            if any(f.suffix.lower() in IMAGE_SUFFIXES for f in entry.iterdir()):
                videos.append(Video(entry.name, str(entry)))
            continue
        opt = lambda p: str(p) if p.exists() else None  # noqa: E731
        videos.append(Video(entry.name, str(frames), opt(entry / "mono"), opt(entry / "smpl"),
                            opt(entry / "focals.json")))
    if not videos:
        raise DatasetError(f"{root}: no videos (expected subfolders with rgb/ or frames/, folders "
                           f"of frames, or video files {', '.join(VIDEO_SUFFIXES)})")
    _check_names(videos)
    return videos


def _check_names(videos: Sequence[Video]) -> None:
    seen = set()
    for v in videos:
        if not isinstance(v, Video):
            raise DatasetError(f"videos: expected huprior3r.dataset.Video items, got {type(v).__name__}")
        if not v.name or v.name in (".", "..") or "/" in v.name or "\\" in v.name or v.name == REPORT_NAME:
            raise DatasetError(f"video name {v.name!r}: not usable as an output folder name")
        if v.name in seen:
            raise DatasetError(f"video name {v.name!r}: two videos have it (each needs its own output folder)")
        seen.add(v.name)


class Worker:
    """What one worker holds: its device and the model loaded on it, and the one call that runs a
    video. Ray runs it as an actor (`ray.remote(Worker)`); the in-process runner uses it as is.

    `threads` cores of this machine are the worker's: `start(share)` pins the worker's thread to
    the share-th group of `threads` cores and sets lavapipe's LP_NUM_THREADS before the device is
    opened, so the engine's CPU threads (which follow the affinity) and lavapipe's stay within it
    (docs/datasets.md §3)."""

    def __init__(self, model: str, dtype: str, device: Dict[str, Any], threads: Optional[int]):
        self.model_path, self.dtype, self.device_opts, self.threads = model, dtype, dict(device), threads
        self.model = None
        self.cores: Optional[List[int]] = None

    def node(self) -> Optional[str]:
        """The Ray node this worker runs on (shares of cores are counted per node); None
        outside Ray."""
        try:
            import ray

            return ray.get_runtime_context().get_node_id() if ray.is_initialized() else None
        except ImportError:
            return None

    def start(self, share: Optional[int] = None, ray_gpu: bool = False) -> Dict[str, Any]:
        if self.threads and share is not None and hasattr(os, "sched_setaffinity"):
            avail = sorted(os.sched_getaffinity(0))
            group = avail[share * self.threads:(share + 1) * self.threads]
            if len(group) == self.threads:
                # This thread runs the device and the videos, and the threads the engine and
                # lavapipe start inherit its affinity. Ray's own threads stay unpinned: pinned
                # onto the worker's cores too, they slowed its first video from 5 s to 28 s.
                os.sched_setaffinity(0, group)
                self.cores = group
        if self.threads:
            os.environ.setdefault("LP_NUM_THREADS", str(self.threads))
        opts = dict(self.device_opts)
        if ray_gpu and not opts.get("adapter"):
            # Ray hands each GPU worker one GPU id (and sets CUDA_VISIBLE_DEVICES, which wgpu
            # ignores): the adapter is the GPU of that rank.
            import ray

            opts["adapter"] = _gpu_adapter(int(ray.get_gpu_ids()[0]))
        dev = huprior3r.Device(**opts)
        self.model = huprior3r.Model.load(self.model_path, dtype=self.dtype, device=dev)
        return {"pid": os.getpid(), "device": dev.name, "cores": self.cores}

    def run(self, video: Dict[str, Any], out_dir: str, options: Dict[str, Any],
            pause: Optional[List[str]] = None, dead: Optional[List[Any]] = None) -> Dict[str, Any]:
        """One attempt at one video; never raises: the outcome is the returned record. `dead` =
        (node, pid) of the worker that died running this video before."""
        if pause is not None:
            huprior3r._native._pause_at(pause[0], pause[1])
        if dead is not None and dead[0] == self.node():
            _wait_until_gone(dead[1])
        t0 = time.monotonic()
        try:
            r = huprior3r.reconstruct(
                video["frames"], out_dir, model=self.model, mono_depth=video["mono_depth"],
                smpl_depth=video["smpl_depth"], focals=video["focals"], quiet=True, **options)
        except Exception as e:  # noqa: BLE001 - every failure belongs in the report
            return {"ok": False, "seconds": time.monotonic() - t0, "pid": os.getpid(),
                    "error": f"{type(e).__name__}: {e}", "final": isinstance(e, FINAL_ERRORS),
                    **({} if isinstance(e, huprior3r.Error) else {"traceback": traceback.format_exc()})}
        cores = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None
        return {"ok": True, "seconds": time.monotonic() - t0, "pid": os.getpid(), "cores": cores,
                "frames": len(r["frames"]), "pairs": r["pairs"], "pairs_computed": r["pairs_computed"],
                "pairs_cached": r["pairs_cached"], "divergence": r["divergence"]}


def _carry_over(rep: "_Report", v: Video, report_path: Path, model: Path, dtype: str, options: Dict[str, Any],
                out: Path) -> bool:
    """Whether the previous run's report says `v` is done with the same model, dtype, options and
    inputs, and its folder still holds the result (the engine's summary.json); if so its old entry
    is taken over."""
    try:
        old = json.loads(report_path.read_text())
    except (OSError, ValueError):
        return False
    if (old.get("format") != REPORT_FORMAT or old.get("model") != str(model) or old.get("dtype") != dtype
            or old.get("options") != options):
        return False
    entry = next((e for e in old.get("videos", []) if isinstance(e, dict) and e.get("name") == v.name), None)
    if (entry is None or entry.get("status") != "done" or entry.get("inputs") != asdict(v)
            or not (out / v.name / "summary.json").is_file()):
        return False
    rep.videos[v.name] = dict(entry, skipped=True)
    return True


def _wait_until_gone(pid: int, timeout: float = 60.0) -> None:
    """Waits for a killed worker's process to be gone. Ray reports the death as soon as the
    worker's socket closes, while the kernel is still tearing the process down and before Ray
    reaps it; until then /proc still shows it, and the engine takes its output folder's lock to be
    held by a live run (docs/datasets.md §4)."""
    deadline = time.monotonic() + timeout
    while os.path.exists(f"/proc/{pid}") and time.monotonic() < deadline:
        time.sleep(0.02)


def _gpu_adapter(rank: int, adapters: Optional[List[str]] = None) -> str:
    """The adapter index of the rank-th GPU in `huprior3r info`'s order (`Device.adapters()`
    lines, `[i] name (type, backend, driver)`): Ray's GPU ids count GPUs only, so lavapipe and
    other CPU adapters are skipped."""
    listed = huprior3r.Device.adapters() if adapters is None else adapters
    gpus = [a.split("]", 1)[0].lstrip("[") for a in listed if "(DiscreteGpu," in a or "(IntegratedGpu," in a]
    if rank >= len(gpus):
        raise huprior3r.EngineError(f"Ray assigned GPU {rank} but wgpu lists {len(gpus)} GPU adapter(s)")
    return gpus[rank]


class _Report:
    """The dataset's report, rewritten (temp name + rename) after every change, so that it is
    always a whole JSON document and shows the run's progress while it goes."""

    def __init__(self, path: Path, head: Dict[str, Any], videos: Sequence[Video], out: Path):
        self.path, self.head, self.t0 = path, head, time.monotonic()
        self.videos = {v.name: {"name": v.name, "inputs": asdict(v), "out_dir": str(out / v.name),
                                "status": "pending", "attempts": 0, "seconds": None, "error": None,
                                "errors": []} for v in videos}

    def doc(self) -> Dict[str, Any]:
        counts = {s: 0 for s in ("done", "failed", "running", "pending")}
        for v in self.videos.values():
            counts[v["status"]] += 1
        return {"format": REPORT_FORMAT, **self.head, "seconds": time.monotonic() - self.t0,
                "counts": counts, "videos": list(self.videos.values())}

    def write(self) -> None:
        tmp = self.path.with_name(f".{self.path.name}.tmp-{os.getpid()}")
        tmp.write_text(json.dumps(self.doc(), indent=1) + "\n")
        os.replace(tmp, self.path)


def _stderr_progress(event: Dict[str, Any]) -> None:
    c = event["counts"]
    line = f"[{c['done'] + c['failed']}/{sum(c.values())}] {event['name']}: {event['status']}"
    if event.get("seconds") is not None:
        line += f" in {event['seconds']:.2f} s"
    if event.get("attempt", 1) > 1:
        line += f" (attempt {event['attempt']})"
    if event.get("error"):
        line += f": {event['error']}"
    print(line, file=sys.stderr, flush=True)


def run(videos: Union[PathLike, Iterable[Video]], out: PathLike, *, model: Union[PathLike, "huprior3r.Model"],
        options: Optional[Dict[str, Any]] = None, engine: str = "local", workers: Optional[int] = None,
        threads: Optional[int] = None, dtype: str = "f32", device: Optional[Dict[str, Any]] = None,
        max_attempts: int = 3, ray_address: Optional[str] = None, report: Optional[PathLike] = None,
        skip_done: bool = True,
        progress: Optional[Callable[[Dict[str, Any]], None]] = _stderr_progress,
        _pause: Optional[Sequence[str]] = None) -> Dict[str, Any]:
    """Reconstructs every video (a list of `Video`, or a folder `discover` reads) into OUT/<name>
    and returns the report, also written to `report` (default OUT/report.json).

    engine="local": one worker in this process, the videos in order. engine="ray": `workers`
    Ray actors (default: one per GPU in the cluster, else one per node), each with `threads` CPUs
    (default: this machine's cores / the workers per node) and, on a GPU cluster, one GPU; the
    videos are handed to whichever actor is free. `ray_address` connects to a running cluster
    ("auto", "ray://…"); without it (and without RAY_ADDRESS) a local instance is started and
    stopped again.

    A failed attempt is retried up to `max_attempts` in all, except errors about the video's own
    inputs (InputError, FormatError, GeometryError, ModelError), which are final. A video that
    fails keeps its error (naming the video, then the engine's message) in the report; the
    others go on. `model` is a path (each worker loads it with `dtype`), or for the local engine
    a loaded `huprior3r.Model`, used on its own device. `device` holds `huprior3r.Device`
    keywords for every worker; `options` the `huprior3r.reconstruct` keywords for every video.
    `progress` gets an event per change (None: silent). `_pause` = (video name, engine pause
    point, marker file) is the tests' hook: the first attempt at that video pauses there
    (docs/datasets.md §5).

    With `skip_done`, a video that the previous run's report (at the same report path) lists as
    done with this model, dtype, options and inputs, and whose folder still has its summary.json,
    is not run again: it keeps its entry, marked `"skipped": true`. Everything else runs.

    Nothing is written before the workers have loaded the model: a model that does not load is a
    DatasetError naming it, with no output folder made."""
    options = dict(options or {})
    device = dict(device or {})
    bad = sorted(set(options) - OPTION_NAMES)
    if bad:
        raise DatasetError(f"options: {', '.join(map(repr, bad))} not a dataset-wide reconstruct option "
                           f"(expected some of {', '.join(sorted(OPTION_NAMES))})")
    bad = sorted(set(device) - DEVICE_NAMES)
    if bad:
        raise DatasetError(f"device: {', '.join(map(repr, bad))} not a huprior3r.Device keyword "
                           f"(expected some of {', '.join(sorted(DEVICE_NAMES))})")
    if engine not in ("local", "ray"):
        raise DatasetError(f"engine {engine!r}: expected \"local\" or \"ray\"")
    if not isinstance(max_attempts, int) or max_attempts < 1:
        raise DatasetError(f"max_attempts {max_attempts!r}: expected an integer ≥ 1")
    for name, value in (("workers", workers), ("threads", threads)):
        if value is not None and (not isinstance(value, int) or value < 1):
            raise DatasetError(f"{name} {value!r}: expected an integer ≥ 1")
    if engine == "local" and workers not in (None, 1):
        raise DatasetError(f"workers {workers}: the local engine runs one worker (use engine=\"ray\")")
    loaded = model if isinstance(model, huprior3r.Model) else None
    if loaded is not None and engine != "local":
        raise DatasetError("model: a loaded huprior3r.Model stays in this process; engine \"ray\" needs its path")
    model_path = Path(loaded.path if loaded is not None else model)
    if loaded is None and not model_path.exists():
        raise DatasetError(f"model {model_path}: no such folder or file")
    if isinstance(videos, (str, os.PathLike)):
        videos = discover(videos)
    videos = list(videos)
    if not videos:
        raise DatasetError("videos: the dataset is empty")
    _check_names(videos)
    out = Path(out)
    report_path = Path(report) if report is not None else out / REPORT_NAME
    head = {"model": str(model_path), "dtype": dtype, "options": options, "engine": engine,
            "max_attempts": max_attempts, "out": str(out)}
    rep = _Report(report_path, head, videos, out)
    by_name = {v.name: v for v in videos}
    todo = [v for v in videos if not (skip_done and _carry_over(rep, v, report_path, model_path, dtype, options, out))]

    def event(name: str, **extra) -> None:
        rep.write()
        if progress is not None:
            progress({"name": name, "status": rep.videos[name]["status"], "counts": rep.doc()["counts"], **extra})

    def settle(name: str, result: Dict[str, Any]) -> bool:
        """Records one attempt's outcome; True when the video should be tried again."""
        v = rep.videos[name]
        v["seconds"] = result["seconds"]
        v["pid"] = result.get("pid")
        if result.get("cores") is not None:
            v["cores"] = result["cores"]
        if result["ok"]:
            v.update(status="done", error=None,
                     **{k: result[k] for k in ("frames", "pairs", "pairs_computed", "pairs_cached", "divergence")})
            event(name, seconds=result["seconds"], attempt=v["attempts"])
            return False
        err = f"video {name}: {result['error']}"
        v["errors"].append(err)
        again = not result.get("final") and v["attempts"] < max_attempts
        v.update(status="pending" if again else "failed", error=err)
        if "traceback" in result:
            v["traceback"] = result["traceback"]
        event(name, seconds=result["seconds"], attempt=v["attempts"], error=err)
        return again

    def begin() -> None:
        """The workers are up: the output folder and the first report."""
        out.mkdir(parents=True, exist_ok=True)
        report_path.parent.mkdir(parents=True, exist_ok=True)
        rep.write()

    if not todo:  # every video is done already: no worker needed
        begin()
        return rep.doc()

    fields = lambda v: {k: getattr(v, k) for k in ("frames", "mono_depth", "smpl_depth", "focals")}  # noqa: E731
    if engine == "local":
        if threads:
            rep.head["threads"] = threads
        w = Worker(str(model_path), dtype, device, threads)
        if loaded is not None:
            w.model = loaded
            rep.head["dtype"] = loaded.dtype
        else:
            try:
                w.start()
            except huprior3r.Error as e:
                raise DatasetError(f"model {model_path}: {type(e).__name__}: {e}") from None
        rep.head["workers"] = 1
        begin()
        for v in todo:
            again = True
            while again:
                rep.videos[v.name].update(status="running", attempts=rep.videos[v.name]["attempts"] + 1)
                event(v.name)
                pause = list(_pause[1:]) if _pause and _pause[0] == v.name and rep.videos[v.name]["attempts"] == 1 else None
                result = w.run(fields(v), str(out / v.name), options, pause)
                again = settle(v.name, result)
                if again and loaded is None and result["error"].startswith("EngineError"):
                    # a device error (a lost device) would repeat on the same device: open anew
                    w = Worker(str(model_path), dtype, device, threads)
                    w.start()
    else:
        _run_ray(todo, out, rep, begin, event, settle, fields, by_name, str(model_path), dtype, device,
                 options, workers, threads, ray_address, _pause)
    doc = rep.doc()
    rep.write()
    return doc


def _run_ray(videos, out, rep, begin, event, settle, fields, by_name, model, dtype, device, options, workers,
             threads, ray_address, pause_spec):
    try:
        import ray
    except ImportError as e:
        raise DatasetError(f"engine \"ray\": Ray is not installed ({e}); pip install 'huprior3r[ray]'") from e
    started_here = False
    if not ray.is_initialized():
        address = ray_address or os.environ.get("RAY_ADDRESS")
        if address:
            ray.init(address=address, log_to_driver=False)
        else:
            cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
            ray.init(num_cpus=cores, include_dashboard=False, log_to_driver=False)
            started_here = True
    try:
        res = ray.cluster_resources()
        nodes = [n for n in ray.nodes() if n.get("Alive")]
        n_gpus = int(res.get("GPU", 0))
        if workers is None:
            workers = n_gpus or len(nodes)
        per_node = max(1, math.ceil(workers / max(1, len(nodes))))
        if threads is None:
            threads = max(1, int(min(n["Resources"].get("CPU", 1) for n in nodes)) // per_node)
        gpus = 1 if n_gpus else 0
        rep.head.update(workers=workers, threads=threads, gpus_per_worker=gpus)
        actor_cls = ray.remote(Worker)
        shares: Dict[str, set] = {}  # node id → the core shares its live workers hold

        # A slot is one worker's place: its actor goes from "locating" (which node did Ray put it
        # on?) to "starting" (pinning, device, model) to idle / busy with one video. A worker that
        # dies is replaced in its slot without holding up the others.
        def spawn(slot):
            a = actor_cls.options(num_cpus=threads, num_gpus=gpus, max_restarts=0).remote(
                model, dtype, device, threads)
            slot.update(actor=a, node=None, share=None, pid=None, state="locating", ref=a.node.remote(), task=None)

        def place(slot, node):
            """Gives a located actor the lowest free share of its node's cores, then starts it."""
            used = shares.setdefault(node, set())
            share = next(i for i in range(len(used) + 1) if i not in used)
            used.add(share)
            slot.update(node=node, share=share, state="starting", ref=slot["actor"].start.remote(share, bool(gpus)))

        def retire(slot):
            if slot["share"] is not None:
                shares.get(slot["node"], set()).discard(slot["share"])
                slot["share"] = None
            ray.kill(slot["actor"], no_restart=True)

        slots = [{} for _ in range(workers)]
        for s in slots:
            spawn(s)
        for s, node in zip(slots, ray.get([s["ref"] for s in slots])):
            place(s, node)
        # A model that cannot be loaded is the run's bad input: every worker would fail alike.
        try:
            rep.head["worker_info"] = ray.get([s["ref"] for s in slots])
        except ray.exceptions.RayTaskError as e:
            for s in slots:
                ray.kill(s["actor"], no_restart=True)
            raise DatasetError(f"model {model}: the workers could not load it: {e.cause}") from None
        for s, info in zip(slots, rep.head["worker_info"]):
            s.update(state="idle", ref=None, pid=info["pid"])
        begin()
        restarts_left = workers * 3  # replacements that fail to start do not loop forever
        dead_holder: Dict[str, List[Any]] = {}  # video → (node, pid) of the worker that died on it
        queue = deque(v.name for v in videos)
        while queue or any(s["state"] == "busy" for s in slots):
            for s in slots:
                if s["state"] == "idle" and queue:
                    name = queue.popleft()
                    v = rep.videos[name]
                    v.update(status="running", attempts=v["attempts"] + 1)
                    pause = list(pause_spec[1:]) if pause_spec and pause_spec[0] == name and v["attempts"] == 1 else None
                    s.update(state="busy", task=name, ref=s["actor"].run.remote(
                        fields(by_name[name]), str(out / name), options, pause, dead_holder.pop(name, None)))
                    event(name)
            pending = [s["ref"] for s in slots if s["state"] in ("busy", "locating", "starting")]
            if not pending:  # every worker is gone and none can be started
                for name in queue:
                    v = rep.videos[name]
                    v.update(status="failed", error=f"video {name}: no worker left to run it")
                    v["errors"].append(v["error"])
                    event(name)
                break
            ready, _ = ray.wait(pending, num_returns=1)
            for s in slots:
                if s.get("ref") is None or s["ref"] not in ready:
                    continue
                state, ref = s["state"], s["ref"]
                s["ref"] = None
                try:
                    value = ray.get(ref)
                except ray.exceptions.RayError as e:
                    # The worker process died (killed, out of memory, its node lost: ActorDiedError,
                    # OutOfMemoryError, NodeDiedError, …) or a replacement could not start: a new
                    # worker takes the slot, and the video it was running goes back to the front
                    # of the queue.
                    name = s.pop("task", None)
                    if name is not None and s.get("pid") is not None:
                        dead_holder[name] = [s["node"], s["pid"]]
                    retire(s)
                    if restarts_left > 0:
                        restarts_left -= 1
                        spawn(s)
                    else:
                        s["state"] = "gone"
                    if state == "busy":
                        result = {"ok": False, "seconds": None, "final": False,
                                  "error": f"worker died ({type(e).__name__}): {str(e).splitlines()[0]}"}
                        if settle(name, result):
                            queue.appendleft(name)
                    continue
                if state == "locating":
                    place(s, value)
                elif state == "starting":
                    rep.head["worker_info"].append(value)
                    s.update(state="idle", pid=value["pid"])
                else:
                    name = s.pop("task")
                    s["state"] = "idle"
                    if settle(name, value):
                        queue.appendleft(name)
        for s in slots:
            if s["state"] != "gone":
                retire(s)
    finally:
        if started_here:
            ray.shutdown()


def collect(videos: Union[PathLike, Iterable[Video]], out: PathLike, report: Optional[PathLike] = None,
            logs: Optional[PathLike] = None) -> Dict[str, Any]:
    """The report of a dataset reconstructed without this runner (one `huprior3r reconstruct` per
    video, e.g. tools/slurm/reconstruct_array.sh): OUT/<name>/summary.json (the engine's commit
    marker) → done; else a non-empty log `logs/<name>.err` (default OUT/logs) → failed, with its
    last lines as the error; else pending. Written to `report` (default OUT/report.json)."""
    if isinstance(videos, (str, os.PathLike)):
        videos = discover(videos)
    videos = list(videos)
    _check_names(videos)
    out = Path(out)
    logs = Path(logs) if logs is not None else out / "logs"
    rep = _Report(Path(report) if report is not None else out / REPORT_NAME,
                  {"engine": "cli", "out": str(out)}, videos, out)
    for v in videos:
        r = rep.videos[v.name]
        summary = out / v.name / "summary.json"
        log = logs / f"{v.name}.err"
        if summary.is_file():
            s = json.loads(summary.read_text())
            t = s.get("timings_s", {})
            r.update(status="done", seconds=(t.get("inference") or 0) + (t.get("alignment") or 0),
                     frames=len(s.get("frames", [])), pairs=s.get("pairs"), pairs_computed=s.get("pairs_computed"),
                     pairs_cached=s.get("pairs_cached"), divergence=s.get("divergence"))
        elif log.is_file() and log.stat().st_size > 0:
            tail = log.read_text(errors="replace").strip().splitlines()[-3:]
            r.update(status="failed", error=f"video {v.name}: " + " / ".join(tail))
            r["errors"].append(r["error"])
    rep.write()
    return rep.doc()


def _parse_set(items: Sequence[str]) -> Dict[str, Any]:
    opts = {}
    for item in items:
        key, eq, value = item.partition("=")
        if not eq:
            raise DatasetError(f"--set {item!r}: expected KEY=VALUE")
        try:
            opts[key] = json.loads(value)
        except json.JSONDecodeError:
            opts[key] = value
    return opts


def main(argv: Optional[Sequence[str]] = None) -> int:
    p = argparse.ArgumentParser(prog="python -m huprior3r.dataset", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="reconstruct every video of ROOT into OUT/<name>, report in OUT/report.json")
    r.add_argument("root", help="the dataset's folder (see `list`)")
    r.add_argument("-o", "--out", required=True)
    r.add_argument("--model", required=True)
    r.add_argument("--dtype", default="f32", choices=("f32", "f16"))
    r.add_argument("--engine", default="local", choices=("local", "ray"))
    r.add_argument("--workers", type=int)
    r.add_argument("--threads", type=int, help="CPU cores per worker")
    r.add_argument("--max-attempts", type=int, default=3)
    r.add_argument("--ray-address")
    r.add_argument("--rerun", action="store_true",
                   help="run every video, also those the last report lists as done with these settings")
    r.add_argument("--adapter")
    r.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="a huprior3r.reconstruct keyword for every video (JSON value), e.g. graph=swin-3")
    ls = sub.add_parser("list", help="the videos of ROOT: name, frames, mono, smpl, focals (tab-separated)")
    ls.add_argument("root")
    c = sub.add_parser("collect", help="the report of a dataset reconstructed with one CLI call per video")
    c.add_argument("root")
    c.add_argument("-o", "--out", required=True)
    c.add_argument("--logs", help="the per-video stderr logs (default OUT/logs)")
    a = p.parse_args(argv)
    try:
        if a.cmd == "list":
            for v in discover(a.root):
                print("\t".join([v.name, v.frames, v.mono_depth or "", v.smpl_depth or "", v.focals or ""]))
            return 0
        if a.cmd == "collect":
            doc = collect(a.root, a.out, logs=a.logs)
        else:
            doc = run(a.root, a.out, model=a.model, options=_parse_set(a.set), engine=a.engine, workers=a.workers,
                      threads=a.threads, dtype=a.dtype, device={"adapter": a.adapter} if a.adapter else None,
                      max_attempts=a.max_attempts, ray_address=a.ray_address, skip_done=not a.rerun)
    except DatasetError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    c = doc["counts"]
    print(f"{c['done']} done, {c['failed']} failed, {c['pending']} pending; report {Path(a.out) / REPORT_NAME}",
          file=sys.stderr)
    return 0 if c["done"] == len(doc["videos"]) else 1


if __name__ == "__main__":
    sys.exit(main())
