import json

import numpy as np
import pytest

from holodex_cli.errors import FormatVersionError, InputError, OutputExistsError, UsageError
from holodex_cli.io.dataset import Dataset, EpisodeInfo, next_indices
from holodex_cli.vinn_core.retrieval import next_rows
from tests.synthetic import make_dataset


def test_round_trip(tmp_path):
    ds = make_dataset(tmp_path / "ds", episodes=3, frames=10, cameras=("a", "b"), depth=True)
    assert ds.num_frames == 30 and len(ds.episodes) == 3
    assert ds.cameras == ["a", "b"]
    assert ds.images("a").shape == (30, 32, 32, 3) and ds.images("a").dtype == np.uint8
    assert ds.depth("b").dtype == np.uint16
    assert ds.states.shape == (30, 16)
    assert list(ds.episode_index[9:11]) == [0, 1]
    assert ds.images("a")[0, 0, 0].tolist() == [255, 0, 0]
    np.testing.assert_array_equal(ds.rows([2]), np.arange(20, 30))


def test_next_indices_clamp_within_episode(tmp_path):
    ds = make_dataset(tmp_path / "ds", episodes=2, frames=4, skip=2)
    assert ds.next_indices().tolist() == [2, 3, 3, 3, 6, 7, 7, 7]
    assert ds.next_indices(1).tolist() == [1, 2, 3, 3, 5, 6, 7, 7]
    with pytest.raises(UsageError):
        next_indices(ds.episodes, -1)



def test_the_dataset_and_the_vinn_tables_share_one_k_ahead_function(tmp_path):
    lengths = [1, 4, 2, 7, 3]  # uneven episodes, one of a single frame
    starts = np.cumsum([0] + lengths[:-1])
    eps = [EpisodeInfo(index=i, name=f"e{i}", start=int(a), stop=int(a + n))
           for i, (a, n) in enumerate(zip(starts, lengths))]
    episode = np.repeat(np.arange(len(lengths)), lengths)
    for k in range(9):
        want = [min(r + k, int(starts[e] + lengths[e] - 1)) for r, e in enumerate(episode)]
        assert next_indices(eps, k).tolist() == want
        assert next_rows(episode, k).tolist() == want
    # rows past the last episode map to themselves
    assert next_indices(eps, 3, n=19).tolist()[-2:] == [17, 18]
    ds = make_dataset(tmp_path / "ds", episodes=3, frames=6, skip=2)
    for k in (None, 0, 1, 2, 5):
        np.testing.assert_array_equal(ds.next_indices(k),
                                      next_rows(ds.episode_index, ds.skip if k is None else k))

def test_refuses_existing_output(tmp_path):
    make_dataset(tmp_path / "ds")
    with pytest.raises(OutputExistsError, match="`overwrite`"):
        make_dataset(tmp_path / "ds")


def test_failed_write_leaves_nothing(tmp_path):
    from holodex_cli.artifacts import atomic_directory

    with pytest.raises(RuntimeError):
        with atomic_directory(tmp_path / "out") as tmp:
            (tmp / "x").write_text("half")
            raise RuntimeError("killed")
    assert list(tmp_path.iterdir()) == []


def test_wrong_version_and_damage(tmp_path):
    ds = make_dataset(tmp_path / "ds")
    m = json.loads((ds.path / "manifest.json").read_text())
    (ds.path / "states.bin").write_bytes(b"\0" * 10)
    with pytest.raises(InputError, match="damaged"):
        Dataset.open(ds.path)
    m["format_version"] = 99
    (ds.path / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(FormatVersionError, match="format version 99"):
        Dataset.open(ds.path)
    with pytest.raises(InputError, match="no such dataset"):
        Dataset.open(tmp_path / "nope")


def test_unknown_camera_and_episode(tmp_path):
    ds = make_dataset(tmp_path / "ds")
    with pytest.raises(UsageError, match="cameras: cam_1"):
        ds.images("cam_9")
    with pytest.raises(UsageError, match="no episode"):
        ds.rows([7])


def _write_episode(w, name, states, *, value, times=1):
    w.begin_episode(name, source=f"synthetic://{name}")
    for _ in range(times):
        _append(w, states, value=value)
    return w


def _append(w, states, *, value):
    n = len(states)
    w.append(images={"a": np.full((n, 4, 4, 3), value, np.uint8)}, states=states,
             timestamps=np.arange(n) + 1000 * value, tick_index=np.arange(n), commands=states + 0.5,
             depth={"a": np.full((n, 4, 4), value, np.uint16)})


def test_a_discarded_episode_leaves_no_rows_and_the_dataset_stays_valid(tmp_path):
    from holodex_cli.artifacts import atomic_directory
    from holodex_cli.io.dataset import CameraSpec, DatasetWriter

    cams = [CameraSpec(name="a", topic="/a", height=4, width=4, depth_topic="/a/depth")]
    s = np.arange(12, dtype=np.float32).reshape(6, 2)
    for name, discard in (("with", True), ("without", False)):
        with atomic_directory(tmp_path / name) as tmp:
            w = DatasetWriter(tmp, cams, ["j0", "j1"], skip=2, has_commands=True)
            _write_episode(w, "first", s[:3], value=1).end_episode()
            if discard:
                _write_episode(w, "bad", s, value=9, times=2)  # 12 rows, taken back
                w.discard_episode()
                w.discard_episode()  # outside an episode: nothing happens
            _write_episode(w, "second", s[3:], value=2).end_episode()
            w.close()
    got, want = Dataset.open(tmp_path / "with"), Dataset.open(tmp_path / "without")
    assert [(e.index, e.name, e.start, e.stop) for e in got.episodes] == [(0, "first", 0, 3),
                                                                        (1, "second", 3, 6)]
    assert got.episode_index.tolist() == [0, 0, 0, 1, 1, 1]
    assert got.next_indices().tolist() == [2, 2, 2, 5, 5, 5]
    np.testing.assert_array_equal(got.states, s)
    assert got.images("a")[:, 0, 0, 0].tolist() == [1, 1, 1, 2, 2, 2]
    assert 9 not in got.depth("a") and got.commands.tolist() == (s + 0.5).tolist()
    for spec in got.manifest["arrays"].values():  # byte for byte the dataset never given "bad"
        assert (got.path / spec["file"]).read_bytes() == (want.path / spec["file"]).read_bytes()
