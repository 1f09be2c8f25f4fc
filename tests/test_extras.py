"""The distribution's extras: a missing library gets one line naming what to install."""

import subprocess
import sys
from pathlib import Path

import pytest

from holodex_cli.extras import DIST, install_hint, missing_extra

REPO = Path(__file__).resolve().parents[1]


def _missing(name: str) -> ModuleNotFoundError:
    return ModuleNotFoundError(f"No module named {name!r}", name=name)


def test_install_hint_names_the_free_distribution():
    assert DIST == "holodex-vinn"
    assert install_hint("train") == 'pip install "holodex-vinn[train]"'


@pytest.mark.parametrize("module, extra", [("torch", "train"), ("cv2", "train"), ("google.protobuf", "train"),
                                           ("mujoco", "sim"), ("zmq", "serve"), ("lerobot", "lerobot"),
                                           ("onnxruntime", "deploy")])
def test_missing_extra_maps_a_module_to_its_extra(module, extra):
    top = module.split(".")[0]
    assert missing_extra(_missing(module), "holodex ingest") == (
        f'holodex ingest needs {top}, which is not installed: pip install "holodex-vinn[{extra}]"')


def test_missing_extra_leaves_other_modules_alone():
    assert missing_extra(_missing("no_such_module")) is None
    assert missing_extra(ModuleNotFoundError("no name")) is None


def _cli_without(modules: list[str], *argv: str) -> subprocess.CompletedProcess:
    """The CLI in a fresh process where ``modules`` cannot be imported (as on a robot computer)."""
    code = ("import sys\n"
            f"for m in {modules!r}: sys.modules[m] = None\n"
            "from holodex_cli.cli import main\n"
            f"main({list(argv)!r})\n")
    return subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=120)


def test_a_command_without_the_train_extra_says_what_to_install(tmp_path):
    (tmp_path / "rec").mkdir()
    res = _cli_without(["torch", "cv2", "torchvision"], "train-encoder", str(tmp_path / "rec"),
                       "--out", str(tmp_path / "enc"))
    assert res.returncode == 3, res.stderr
    lines = res.stderr.strip().splitlines()
    assert lines[-1].startswith("error: holodex train-encoder needs ")
    assert lines[-1].endswith('which is not installed: pip install "holodex-vinn[train]"')
    assert "Traceback" not in res.stderr and not (tmp_path / "enc").exists()


def test_help_needs_no_training_library():
    res = _cli_without(["torch", "cv2", "torchvision", "mcap", "matplotlib", "onnx"], "--help")
    assert res.returncode == 0 and "ingest" in res.stdout and "serve" in res.stdout


def test_every_extra_named_exists_and_installs_its_module():
    """MODULE_EXTRAS against pyproject.toml: each extra exists and (directly or through the
    extras it includes) lists a distribution for the module, so the one-line hint is true."""
    import tomllib

    from holodex_cli.extras import MODULE_EXTRAS

    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    extras = project["optional-dependencies"]
    dists = {"torch": "torch", "torchvision": "torchvision", "cv2": "opencv-python-headless",
             "mcap": "mcap", "mcap_ros2": "mcap-ros2-support", "mcap_protobuf": "mcap-protobuf-support",
             "foxglove_schemas_protobuf": "foxglove-schemas-protobuf", "google": "protobuf",
             "zstandard": "zstandard", "lz4": "lz4", "matplotlib": "matplotlib", "onnx": "onnx",
             "onnxruntime": "onnxruntime", "faiss": "faiss-cpu", "numpy": "numpy", "mujoco": "mujoco",
             "imageio": "imageio", "imageio_ffmpeg": "imageio-ffmpeg", "av": "av", "rosbags": "rosbags",
             "lerobot": "lerobot", "zmq": "pyzmq", "submitit": "submitit", "ray": "ray",
             "tensorboard": "tensorboard"}
    assert set(dists) == set(MODULE_EXTRAS)

    def names(extra: str) -> set[str]:
        out = set()
        for req in extras[extra]:
            name = req.split(";")[0].split("[")[0].split(">")[0].split("<")[0].split("=")[0].strip()
            if name == DIST:  # "holodex-vinn[train]": the extras it includes
                for inner in req.split("[", 1)[1].split("]")[0].split(","):
                    out |= names(inner.strip())
            else:
                out.add(name)
        return out

    for module, extra in MODULE_EXTRAS.items():
        assert extra in extras, f"{module}: no extra {extra!r} in pyproject.toml"
        assert dists[module] in names(extra), f"{module}: [{extra}] does not install {dists[module]}"
