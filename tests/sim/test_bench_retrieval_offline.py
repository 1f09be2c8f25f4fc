"""bench/retrieval_offline.py on a tiny sim recording: every row it promises, with sane figures."""

import numpy as np

from holodex_cli.io.ingest import IngestConfig, ingest
from tests.bench_scripts import load_bench

SPIN_SEED = 4


def _bench():
    return load_bench("retrieval_offline")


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
    assert "to go" not in out  # touch has no post
    # the best frame is never worse than the encoder's pick (same queries, same candidates)
    best_mm = float(lines["best frame"].split("median")[1].split("mm")[0])
    enc_mm = float(lines["random:small:32"].split("median")[1].split("mm")[0])
    assert best_mm <= enc_mm + 1e-9


def test_a_task_with_a_post_adds_the_turn_left_and_the_way(tmp_path, capsys):
    """spin's pose carries its post: each row adds how differently far the post is and how often
    the pick's demo turns the other way. With two demos every pick comes from the other one, so
    "other way" is 100% in every row when they turn opposite ways."""
    from holodex_cli.io.dataset import Dataset
    from holodex_cli.sim import privileged
    from holodex_cli.sim.recorder import RecordConfig, record

    rec = tmp_path / "spin"
    record(RecordConfig(task="spin", episodes=2, seed=SPIN_SEED, image_size=32, cameras=("cam_2",),
                        depth_cameras=()), rec)
    ingest([rec], tmp_path / "ds", IngestConfig())
    ds = Dataset.open(tmp_path / "ds")
    poses, episode = privileged.dataset_poses(ds), list(ds.episode_index)
    starts = [next(p for p, e in zip(poses, episode) if e == k) for k in (0, 1)]
    ways = {p["goal"] > p["angle"] for p in starts}
    assert _bench().main([str(tmp_path / "ds"), "--task", "spin", "--encoder", "random:small:32",
                          "--queries", "20"]) == 0
    lines = {line.split("  median")[0].strip(): line for line in capsys.readouterr().out.splitlines()[1:]}

    def figure(name, label, unit):
        return float(lines[name].split(label)[1].split(unit)[0])

    assert figure("best frame", "to go", "deg") <= figure("random:small:32", "to go", "deg") + 1e-9
    assert len(ways) == 2  # SPIN_SEED's two demos turn opposite ways
    for name in lines:
        assert figure(name, "other way", "%") == 100.0, lines[name]


def test_an_encoder_of_one_camera_embeds_only_that_camera(touch_recording, tmp_path, capsys,
                                                         monkeypatch):
    """An encoder trained on cam_2 alone is scored as build-index would use it, on cam_2's frames
    (it embedded every camera of the dataset before, with another camera's statistics)."""
    from holodex_cli.models.trainer import train_encoder
    from holodex_cli.models.train_config import TrainConfig

    rec, _ = touch_recording
    ingest([rec], tmp_path / "ds", IngestConfig())
    train_encoder(TrainConfig(dataset=str(tmp_path / "ds"), out=str(tmp_path / "enc"), algo="random",
                              backbone="small", image_size=32, cameras=["cam_2"]))
    from holodex_cli.ablation import adapters

    embedded = []
    real = adapters.embed_rows
    monkeypatch.setattr(adapters, "embed_rows", lambda b, spec, ds, cams: embedded.append(cams) or real(b, spec, ds, cams))
    assert _bench().main([str(tmp_path / "ds"), "--task", "touch", "--encoder", str(tmp_path / "enc"),
                          "--queries", "6"]) == 0
    assert embedded == [["cam_2"]] and "(6 queries)" in capsys.readouterr().out


def test_pixel_retrieval_rows_with_regions_of_interest(touch_recording, tmp_path, capsys):
    module = load_bench("pixel_retrieval")
    rec, _ = touch_recording
    ingest([rec], tmp_path / "ds", IngestConfig())
    assert module.main([str(tmp_path / "ds"), "--task", "touch", "--roi", "cam_1=4,4,16,16",
                        "--size", "8", "--queries", "10"]) == 0
    out = capsys.readouterr().out
    rows = {line.split("median")[0].strip(): float(line.split("median")[1].split("deg")[0])
            for line in out.splitlines()[1:]}
    assert set(rows) == {"every camera", "every camera, standardised", "ROIs",
                         "ROIs, gray, standardised", "cam_1 ROI, gray, standardised"}
    assert all(0.0 <= v <= 180.0 for v in rows.values())
    # a standardised image is blind to a uniform change of light: the features of x and 0.5 x agree
    frames = {"cam_1": np.full((2, 8, 8, 3), 100, np.uint8)}
    frames["cam_1"][0, :4] = 200
    frames["cam_1"][1] = frames["cam_1"][0] // 2
    f = module.features(frames, ["cam_1"], {}, 8, gray=True, standardise=True)
    np.testing.assert_allclose(f[0], f[1], atol=1e-4)
