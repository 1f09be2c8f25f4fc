"""``holodex serve`` on loopback: exact round trip, sessions, bad requests, timeout, restart.

A handful of requests against one server process (restarted once); no timings asserted.
"""

import json
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

zmq = pytest.importorskip("zmq")

from holodex_cli.runtime import Policy, PolicyClient, PolicyTimeout  # noqa: E402
from holodex_cli.runtime.protocol import encode_request  # noqa: E402
from tests.knn.helpers import make_bundle  # noqa: E402
from tests.synthetic import make_dataset  # noqa: E402

REPO = Path(__file__).resolve().parents[2]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _start(bundle: Path, port: int) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-m", "holodex_cli", "serve", str(bundle), "--port",
                             str(port), "--backend", "onnx"], cwd=REPO, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    with PolicyClient(f"tcp://127.0.0.1:{port}", timeout_s=0.5) as probe:
        while True:
            try:
                probe.info()
                return proc
            except PolicyTimeout:
                if proc.poll() is not None or time.monotonic() > deadline:
                    proc.kill()
                    raise RuntimeError(f"server did not start: {proc.stderr.read()[-2000:]}")


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    root = tmp_path_factory.mktemp("serve")
    ds = make_dataset(root / "ds", episodes=3, frames=10)
    bundle = make_bundle(root, ds, options={"k": 1, "weighting": "nearest", "buffer": 3})
    port = _free_port()
    state = {"proc": _start(bundle, port)}
    yield ds, bundle, port, state
    state["proc"].kill()
    state["proc"].wait(timeout=30)


def frame(ds, row):
    return {"cam_1": np.array(ds.images("cam_1")[row])}


def test_round_trip_equals_the_in_process_policy_exactly(served):
    ds, bundle, port, _ = served
    local = Policy.load(bundle, backend="onnx")
    with PolicyClient(f"tcp://127.0.0.1:{port}", session="round-trip", timeout_s=10) as remote:
        info = remote.info()
        assert info["cameras"] == ["cam_1"] and info["joint_names"] == ds.joint_names
        for row in (0, 4, 4, 4, 17, 29):  # repeats exercise the recency buffer on both sides
            want = local.act(frame(ds, row), ds.states[row])
            got = remote.act(frame(ds, row), ds.states[row])
            assert got.dtype == np.float64
            np.testing.assert_array_equal(got, want)
            assert remote.explain() == local.explain()
        bgr = {"cam_1": np.ascontiguousarray(frame(ds, 8)["cam_1"][..., ::-1])}
        np.testing.assert_array_equal(remote.act(bgr, ds.states[8], channel_order="BGR"),
                                      local.act(bgr, ds.states[8], channel_order="BGR"))


def test_two_clients_have_separate_recency_buffers(served):
    ds, _, port, _ = served
    address = f"tcp://127.0.0.1:{port}"
    with PolicyClient(address, timeout_s=10) as a, PolicyClient(address, timeout_s=10) as b:
        assert a.session != b.session
        picks_a = []
        for _ in range(3):
            a.act(frame(ds, 12), ds.states[12])
            picks_a.append(a.explain()[0]["row"])
        assert len(set(picks_a)) == 3  # a's buffer of 3 forbids re-picks
        b.act(frame(ds, 12), ds.states[12])
        assert b.explain()[0]["row"] == picks_a[0]  # b's buffer is its own, still empty
        a.reset()
        assert a.explain() == []
        a.act(frame(ds, 12), ds.states[12])
        assert a.explain()[0]["row"] == picks_a[0]


def _raw(port: int, parts: list[bytes]) -> dict:
    sock = zmq.Context.instance().socket(zmq.REQ)
    sock.setsockopt(zmq.LINGER, 0)
    sock.setsockopt(zmq.RCVTIMEO, 10000)
    sock.connect(f"tcp://127.0.0.1:{port}")
    try:
        sock.send_multipart(parts)
        return json.loads(sock.recv())
    finally:
        sock.close()


def test_malformed_and_oversized_requests_are_refused_and_the_server_goes_on(served):
    ds, _, port, _ = served
    good = encode_request("act", "bad-requests", frame(ds, 3), ds.states[3])
    header = json.loads(good[0])
    cases = {
        "frame 0 is not a UTF-8 JSON header": [b"\xff\xfe not json"],
        "protocol version 7": [json.dumps({**header, "v": 7}).encode(), good[1]],
        "op 'fly' is not one of act, reset, explain, info": [json.dumps({**header, "op": "fly"}).encode()],
        "session must be a string": [json.dumps({**header, "session": ""}).encode(), good[1]],
        "the header lists 1 images but 2 image frames follow": [good[0], good[1], good[1]],
        "needs 3072 bytes, the frame has 3071": [good[0], good[1][:-1]],
        "images must be HxWx3 uint8": [json.dumps({**header, "images": [
            {"camera": "cam_1", "shape": [32, 32, 3], "dtype": "float32"}]}).encode(), good[1]],
        "exceeds this server's limit": [good[0], b"\0" * (2 * 32 * 32 * 3 + 65537)],
    }
    for message, parts in cases.items():
        out = _raw(port, parts)
        assert out["ok"] is False and out["kind"] == "request" and message in out["error"], (message, out)
    nan_state = ds.states[3].astype(np.float64)
    nan_state[2] = np.nan
    out = _raw(port, encode_request("act", "bad-requests", frame(ds, 3), nan_state))
    assert out["kind"] == "input" and "state contains NaN or inf at index [2]" in out["error"]
    with PolicyClient(f"tcp://127.0.0.1:{port}", timeout_s=10) as client:
        with pytest.raises(ValueError, match=r"refused the request \(input\): camera 'cam_1': image shape"):
            client.act({"cam_1": np.zeros((5, 5, 3), np.uint8)}, ds.states[3])
        assert np.isfinite(client.act(frame(ds, 3), ds.states[3])).all()  # still serving


def test_a_killed_server_times_out_clearly_and_a_restarted_one_is_reached(served):
    ds, bundle, port, state = served
    with PolicyClient(f"tcp://127.0.0.1:{port}", session="restart", timeout_s=10) as client:
        want = client.act(frame(ds, 5), ds.states[5])
        state["proc"].kill()
        state["proc"].wait(timeout=30)
        client.timeout_s = 0.3
        with pytest.raises(PolicyTimeout, match=rf"no reply from the policy server at tcp://127.0.0.1:{port} "
                                                r"within 0.3 s; is `holodex serve` running there\?"):
            client.act(frame(ds, 5), ds.states[5])
        state["proc"] = _start(bundle, port)
        client.timeout_s = 10
        np.testing.assert_array_equal(client.act(frame(ds, 5), ds.states[5]), want)  # a fresh session


def test_a_client_process_needs_numpy_and_pyzmq_only():
    code = ("import sys; from holodex_cli.runtime import PolicyClient; PolicyClient('tcp://127.0.0.1:9')\n"
            "print(sorted({m.split('.')[0] for m in sys.modules} & {'torch', 'onnxruntime', 'faiss', 'zmq'}))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO,
                         timeout=120, check=True)
    assert out.stdout.strip() == "['zmq']"


@pytest.mark.parametrize("args, code, message", [
    (["--backend", "tensorrt"], 3, "backend must be one of auto, onnx, torch, got 'tensorrt'"),
    (["--port", "70000"], 3, "port must be 0..65535, got 70000"),
])
def test_serve_refuses_bad_options_with_one_line(served, capsys, args, code, message):
    from holodex_cli.cli import main

    _, bundle, _, _ = served
    with pytest.raises(SystemExit) as e:
        main(["serve", str(bundle), *args])
    assert e.value.code == code and message in capsys.readouterr().err


def test_serve_refuses_a_missing_bundle_and_a_busy_port(served, tmp_path, capsys):
    from holodex_cli.cli import main

    _, bundle, port, _ = served
    with pytest.raises(SystemExit) as e:
        main(["serve", str(tmp_path / "nothing")])
    assert e.value.code == 2 and "no such policy" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        main(["serve", str(bundle), "--port", str(port)])  # the fixture's server holds it
    assert e.value.code == 3 and f"cannot listen on tcp://127.0.0.1:{port}" in capsys.readouterr().err


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_ctrl_c_or_sigterm_stops_the_server_with_one_line_and_exit_0(served, signum):
    """A server's normal stop is no error (issue 29): one line naming the signal and the requests
    answered, exit 0, the port free again."""
    ds, bundle, _, _ = served
    port = _free_port()
    proc = _start(bundle, port)  # answered one info probe
    with PolicyClient(f"tcp://127.0.0.1:{port}", session="stop", timeout_s=10) as client:
        client.act(frame(ds, 2), ds.states[2])
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    lines = err.strip().splitlines()
    assert lines[-1] == f"stopped ({signal.Signals(signum).name}) after 2 requests"
    assert "error" not in err.lower() and "Traceback" not in err
    with socket.socket() as s:
        # released: no socket listens there (SO_REUSEADDR lets the bind past the closed
        # connections' TIME_WAIT, as a restarted server's would, not past a listener)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind(("127.0.0.1", port))
