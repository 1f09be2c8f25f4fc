import numpy as np
import pytest

from holodex_cli.errors import InputError
from holodex_cli.io.frames import RowAssembler


def _collect():
    got = []
    return got, lambda rows, stacks: got.append((rows.tolist(), {k: v.copy() for k, v in stacks.items()}))


@pytest.mark.parametrize("limit", [1 << 30, 100])  # in memory, or spilled to disk after 100 bytes
def test_rows_leave_complete_and_in_order(tmp_path, limit):
    got, flush = _collect()
    a = RowAssembler(4, ["image:a", "image:b"], flush, tmp_path, memory_limit=limit)
    frame = lambda v: np.full((3, 4, 3), v, np.uint8)  # noqa: E731
    a.put("image:b", [2, 3], frame(23))  # one message used by two rows, arriving first
    a.put("image:a", [1], frame(11))
    assert got == []  # row 0 is not complete yet
    a.put("image:a", [0], frame(10))
    assert got == []
    a.put("image:b", [0, 1], frame(20))
    assert [r for r, _ in got] == [[0], [1]]
    a.put("image:a", [3], frame(13))
    a.fail([2])  # e.g. a corrupt frame: row 2 is left out
    a.finish()
    assert [r for r, _ in got] == [[0], [1], [3]]
    assert [int(s["image:a"][0, 0, 0, 0]) for _, s in got] == [10, 11, 13]
    assert [int(s["image:b"][0, 0, 0, 0]) for _, s in got] == [20, 20, 23]
    assert (a.spilled_bytes > 0) == (limit == 100)
    assert list(tmp_path.iterdir()) == []  # the scratch file is gone


def test_missing_frame_is_an_error(tmp_path):
    got, flush = _collect()
    a = RowAssembler(2, ["image:a"], flush, tmp_path)
    a.put("image:a", [0], np.zeros((1, 1, 3), np.uint8))
    with pytest.raises(InputError, match=r"frame for row 1 \(image:a\) was not found on the second read"):
        a.finish()
