"""bench/spin_to_go.py on a tiny spin recording: every row it promises, the privileged rows at
their floor, and pose-nn scored with and without the post's term."""

import re

from holodex_cli.io.ingest import IngestConfig, ingest
from tests.bench_scripts import load_bench


ROW = re.compile(r"\s+angle\s+([\d.]+) deg, to go\s+([\d.]+) deg, other way\s+([\d.]+)%$")


def _rows(lines: list[str]) -> dict[str, tuple[float, ...]]:
    out = {}
    for line in lines:
        m = ROW.search(line)
        assert m, line
        out[line[:m.start()].strip()] = tuple(float(v) for v in m.groups())
    return out


def test_offline_and_closed_loop_rows(tmp_path, capsys):
    from holodex_cli.models.train_config import TrainConfig
    from holodex_cli.models.trainer import train_encoder
    from holodex_cli.sim.recorder import RecordConfig, record

    record(RecordConfig(task="spin", episodes=3, seed=4, image_size=32, cameras=("cam_2",),
                        depth_cameras=()), tmp_path / "rec")
    ingest([tmp_path / "rec"], tmp_path / "ds", IngestConfig())
    train_encoder(TrainConfig(dataset=str(tmp_path / "ds"), out=str(tmp_path / "enc"), algo="random",
                              backbone="small-spatial", image_size=32))
    bench = load_bench("spin_to_go")
    assert bench.main(["offline", str(tmp_path / "ds"), "--encoder", str(tmp_path / "enc"),
                       "--queries", "15"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert "3 demos" in out[0]
    rows = _rows(out[1:])
    assert len(rows) == 3 + 1 + 1 + 3 + 1 + 3  # 3 state terms, crop, grid, 3 + 1 demo limits, 3 references
    assert rows["privileged: handle angle only"][0] <= min(r[0] for r in rows.values()) + 1e-9
    assert rows["privileged: to go only"][1] <= min(r[1] for r in rows.values()) + 1e-9
    assert all(0.0 <= r[2] <= 100.0 for r in rows.values())

    assert bench.main(["closed-loop", str(tmp_path / "ds"), "--seed", "2000", "--episodes", "1"]) == 0
    lines = [line for line in capsys.readouterr().out.splitlines() if "failures" in line]
    assert [line.split(":")[0] for line in lines] == ["pose-nn, drop none", "pose-nn, drop goal"]
    assert all(line.split(": ")[1].split(" ")[0] in ("0/1", "1/1") for line in lines)
