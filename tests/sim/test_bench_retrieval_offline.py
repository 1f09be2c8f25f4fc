"""bench/retrieval_offline.py on a tiny sim recording: every row it promises, with sane figures."""

import importlib.util
from pathlib import Path

from holodex_cli.io.ingest import IngestConfig, ingest

BENCH = Path(__file__).resolve().parents[2] / "bench" / "retrieval_offline.py"


def _bench():
    spec = importlib.util.spec_from_file_location("retrieval_offline", BENCH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_rows_for_each_encoder_and_the_references(touch_recording, tmp_path, capsys):
    rec, _ = touch_recording
    ingest([rec], tmp_path / "ds", IngestConfig())
    assert _bench().main([str(tmp_path / "ds"), "--task", "touch", "--encoder", "random:small:32",
                          "--queries", "12"]) == 0
    out = capsys.readouterr().out
    lines = {line.split("  median")[0].strip(): line for line in out.splitlines()[1:]}
    assert set(lines) == {"random:small:32", "joint state only", "best frame, state within 0.2 rad",
                          "best frame", "random frame"} or set(lines) == {
        "random:small:32", "joint state only", "best frame", "random frame"}
    assert "(12 queries)" in lines["random:small:32"] and "2 demos" in out
    # the best frame is never worse than the encoder's pick (same queries, same candidates)
    best_mm = float(lines["best frame"].split("median")[1].split("mm")[0])
    enc_mm = float(lines["random:small:32"].split("median")[1].split("mm")[0])
    assert best_mm <= enc_mm + 1e-9
