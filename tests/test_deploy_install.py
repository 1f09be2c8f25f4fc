"""The robot computer's install (``pip install "holodex-vinn[deploy]"``, no torch): the runtime
loads a bundle and acts as the full install does; ``inspect``, ``act`` and ``serve`` (with
``[serve]``) work; a command that makes a policy says in one line which extra to install.

In the full suite the training libraries are hidden from a fresh process (``sys.modules[m] =
None``); CI also runs this file in a venv made with ``pip install ".[deploy,serve]" pytest``,
where they are not installed at all (``HOLODEX_DEPLOY_FIXTURE``: a fixture written by
``python -m tests.deploy_fixture`` with the full venv).
"""

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
TRAINING = ["torch", "torchvision", "cv2", "mcap", "matplotlib", "onnx", "mujoco"]
IN_DEPLOY_VENV = importlib.util.find_spec("torch") is None

ACT = """
import json, sys
import numpy as np
from holodex_cli.runtime import Policy
fx = json.load(open(sys.argv[1] + "/expected.json"))
frames = np.load(sys.argv[1] + "/frames.npz")
p = Policy.load(fx["bundle"])
actions = [p.act({"cam_1": im}, s).tolist() for im, s in zip(frames["images"], frames["states"])]
print(json.dumps({"backend": p.runtime.backend, "actions": actions, "expected": fx["actions"],
                  "torch": sys.modules.get("torch") is not None}))
"""


@pytest.fixture(scope="module")
def fixture_dir(tmp_path_factory) -> Path:
    given = os.environ.get("HOLODEX_DEPLOY_FIXTURE")
    if given:
        return Path(given)
    if IN_DEPLOY_VENV:
        pytest.skip("no torch here to make the fixture: set HOLODEX_DEPLOY_FIXTURE "
                    "(python -m tests.deploy_fixture OUT with the full install)")
    from tests.deploy_fixture import write_fixture

    return write_fixture(tmp_path_factory.mktemp("deploy"))


def _run(code: str, *args: str) -> subprocess.CompletedProcess:
    hide = "" if IN_DEPLOY_VENV else f"import sys\nfor m in {TRAINING!r}: sys.modules[m] = None\n"
    return subprocess.run([sys.executable, "-c", hide + code, *args], cwd=REPO, capture_output=True,
                          text=True, timeout=300)


def _cli(*argv: str) -> subprocess.CompletedProcess:
    return _run("import sys\nfrom holodex_cli.cli import main\nmain(sys.argv[1:])\n", *argv)


def test_the_deploy_venv_has_no_training_library():
    if not IN_DEPLOY_VENV:
        pytest.skip("the full install (CI runs this file again in the deploy venv)")
    for name in TRAINING:
        assert importlib.util.find_spec(name) is None, f"{name} is installed in the deploy venv"


def test_the_runtime_acts_as_the_full_install_does(fixture_dir):
    res = _run(ACT, str(fixture_dir))
    assert res.returncode == 0, res.stderr[-2000:]
    got = json.loads(res.stdout.strip().splitlines()[-1])
    assert got["backend"] == "onnx" and not got["torch"]
    assert got["actions"] == got["expected"]


def test_inspect_and_act_work_without_training_libraries(fixture_dir):
    fx = json.loads((fixture_dir / "expected.json").read_text())
    res = _cli("inspect", fx["bundle"])
    assert res.returncode == 0 and "a policy bundle" in res.stdout, res.stderr[-2000:]
    res = _cli("act", fx["bundle"], fx["dataset"])
    assert res.returncode == 0 and "self-retrieval passed" in res.stdout, res.stderr[-2000:]


def test_ingest_names_the_train_extra(fixture_dir, tmp_path):
    fx = json.loads((fixture_dir / "expected.json").read_text())
    res = _cli("ingest", fx["dataset"], "--out", str(tmp_path / "out"))
    assert res.returncode == 3
    assert res.stderr.strip().splitlines() == [
        'error: holodex ingest needs cv2, which is not installed: pip install "holodex-vinn[train]"']
    assert not (tmp_path / "out").exists()


SERVE = """
import json, socket, subprocess, sys, time
import numpy as np
from holodex_cli.runtime import PolicyClient
fx = json.load(open(sys.argv[1] + "/expected.json"))
frames = np.load(sys.argv[1] + "/frames.npz")
s = socket.socket(); s.bind(("127.0.0.1", 0)); port = s.getsockname()[1]; s.close()
server = subprocess.Popen([sys.executable, "-c", sys.argv[2], "serve", fx["bundle"], "--port", str(port)],
                          stderr=subprocess.PIPE, text=True)
try:
    deadline = time.time() + 120
    while True:
        try:
            with PolicyClient(f"tcp://127.0.0.1:{port}", timeout_s=1) as client:
                got = [client.act({"cam_1": im}, st).tolist() for im, st in zip(frames["images"], frames["states"])]
            break
        except Exception:
            if time.time() > deadline or server.poll() is not None:
                raise SystemExit("server did not answer: " + server.stderr.read()[-2000:])
            time.sleep(0.5)
    print(json.dumps({"actions": got, "expected": fx["actions"]}))
finally:
    server.terminate()
    server.wait(30)
"""


def test_serve_answers_as_the_full_install_acts(fixture_dir):
    pytest.importorskip("zmq")
    hide = "" if IN_DEPLOY_VENV else f"import sys\nfor m in {TRAINING!r}: sys.modules[m] = None\n"
    server_code = hide + "import sys\nfrom holodex_cli.cli import main\nmain(sys.argv[1:])\n"
    res = _run(SERVE, str(fixture_dir), server_code)
    assert res.returncode == 0, res.stderr[-2000:]
    got = json.loads(res.stdout.strip().splitlines()[-1])
    assert got["actions"] == got["expected"]
