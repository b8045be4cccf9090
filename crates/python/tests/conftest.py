"""Shared fixtures of the Python package's tests: the repository's fixtures, the CLI binary the
results are compared with, one device for the whole session and a scratch tuning cache.

The device is opened with autotuning off and an empty tuning cache of its own, and the CLI is run
with the same settings, so both pick every kernel's default variant: the same engine on the same
inputs must then give the same bits. No test skips: without a GPU adapter (lavapipe in CI) the
device fixture raises and every test that needs it fails.
"""

import os
import subprocess
from pathlib import Path

import pytest

import huprior3r

REPO = Path(__file__).resolve().parents[3]
FIXTURES = REPO / "tests" / "fixtures"


def cli_binary() -> Path:
    """$HUPRIOR3R_BIN, else the dev build of the CLI, built (or found up to date) by cargo."""
    given = os.environ.get("HUPRIOR3R_BIN")
    if given:
        path = Path(given)
        if not path.is_file():
            raise FileNotFoundError(f"HUPRIOR3R_BIN={given}: no such file")
        return path
    subprocess.run(["cargo", "build", "--locked", "--quiet", "--bin", "huprior3r"], cwd=REPO, check=True)
    target = Path(os.environ.get("CARGO_TARGET_DIR", REPO / "target"))
    return target / "debug" / "huprior3r"


@pytest.fixture(scope="session")
def tuning_cache(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("tuning-cache")


@pytest.fixture(scope="session")
def cli(tuning_cache):
    """Runs the CLI with the test device's settings; returns its stdout, fails with its stderr."""
    binary = cli_binary()
    env = dict(os.environ, HUPRIOR3R_NO_AUTOTUNE="1", HUPRIOR3R_TUNING_CACHE=str(tuning_cache))

    def run(*args) -> str:
        p = subprocess.run([str(binary), *map(str, args)], env=env, capture_output=True, text=True)
        assert p.returncode == 0, f"huprior3r {' '.join(map(str, args))} failed:\n{p.stderr}"
        return p.stdout

    return run


@pytest.fixture(scope="session")
def device(tuning_cache) -> huprior3r.Device:
    return huprior3r.Device(tuning_cache=tuning_cache, autotune=False)


@pytest.fixture(scope="session")
def dust3r_tiny(device) -> huprior3r.Model:
    return huprior3r.Model.load(FIXTURES / "dust3r_tiny_linear", device=device)


@pytest.fixture(scope="session")
def huprior3r_tiny(device) -> huprior3r.Model:
    return huprior3r.Model.load(FIXTURES / "huprior3r_tiny_ffm", device=device)


@pytest.fixture(scope="session")
def video_dataset(cli, huprior3r_tiny, tmp_path_factory) -> dict:
    """The dataset tests' videos (three synthetic ones and a broken one) and each good video's
    reference outputs from a plain in-process `huprior3r.reconstruct` (dataset_common.py): made
    once for test_dataset.py and test_dataset_ray.py."""
    from dataset_common import make_dataset, reference

    root = tmp_path_factory.mktemp("dataset")
    names = make_dataset(cli, root, scenes=3, seed=11)
    ref = reference(huprior3r_tiny, root, names, tmp_path_factory.mktemp("ref"))
    return dict(root=root, names=names, ref=ref)
