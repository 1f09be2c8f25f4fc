"""VINN's target table: the commanded joint targets as s_{t*+k} (``VinnOptions.target``)."""

import numpy as np
import pytest

from holodex_cli.vinn_core.options import VinnOptions
from holodex_cli.vinn_core.tables import frame_tables
from holodex_cli.vinn_core.vinn import TABLES, next_rows, vinn_actions
from tests.synthetic import make_dataset

from bench._fixtures import COMMAND_LEAD


def test_actions_read_the_target_table_at_the_row_the_states_chose():
    # one demo moving 0.05 rad per row along joint 0; its commands lead by 1.0
    states = np.zeros((6, 2))
    states[:, 0] = 0.05 * np.arange(6)
    commands = states + np.array([1.0, 0.0])
    episode = np.zeros(6, dtype=np.int64)
    nxt, last = next_rows(episode, 1), np.full(6, 5)
    current = states[[1]]
    plain = vinn_actions(np.array([[1]]), np.ones((1, 1)), states, nxt, current)
    np.testing.assert_allclose(plain, [[0.05, 0.0]])
    commanded = vinn_actions(np.array([[1]]), np.ones((1, 1)), states, nxt, current,
                             targets=commands)
    np.testing.assert_allclose(commanded, [[1.05, 0.0]])  # c_{t*+1} - s_t
    # min_step moves the row on by the *states* (0.12 rad away: row 4), then reads its command
    moved = vinn_actions(np.array([[1]]), np.ones((1, 1)), states, nxt, current, last_row=last,
                         min_step=0.12, targets=commands)
    np.testing.assert_allclose(moved, [[commands[4, 0] - states[1, 0], 0.0]])
    relative = vinn_actions(np.array([[1]]), np.ones((1, 1)), states, nxt, mode="relative",
                            targets=commands)
    np.testing.assert_allclose(relative, [[1.05, 0.0]])  # c_{t*+1} - s_{t*}


def test_frame_tables_carry_the_commands_where_the_dataset_has_them(tmp_path):
    ds = make_dataset(tmp_path / "cmd", episodes=2, frames=6, commands=True)
    rows = ds.rows([1])
    tables = frame_tables(ds, rows)
    assert set(tables) == set(TABLES) | {"command"}
    np.testing.assert_array_equal(tables["dataset_row"], rows)
    np.testing.assert_array_equal(tables["next_row"], [1, 2, 3, 4, 5, 5])  # index-row space
    np.testing.assert_array_equal(tables["frame"], np.arange(6))
    np.testing.assert_allclose(tables["command"], np.asarray(ds.states)[rows] + COMMAND_LEAD)
    plain = make_dataset(tmp_path / "plain", episodes=2, frames=6)
    assert "command" not in frame_tables(plain, plain.rows())


def test_frame_tables_refuse_rows_that_are_not_whole_episodes(tmp_path):
    ds = make_dataset(tmp_path / "ds", episodes=2, frames=6)
    with pytest.raises(ValueError, match="not whole episodes"):
        frame_tables(ds, np.arange(4))


def test_target_option_is_checked_and_resolved():
    assert VinnOptions().target == "auto"
    assert [VinnOptions(target=t).target_source(True) for t in ("auto", "command", "state")] == [
        "command", "command", "state"]
    assert [VinnOptions(target=t).target_source(False) for t in ("auto", "state")] == ["state", "state"]
    with pytest.raises(ValueError, match="`target` command needs the commanded joint targets"):
        VinnOptions(target="command").target_source(False)
    with pytest.raises(ValueError, match="unknown `target` 'plan'; choose one of auto, command, state"):
        VinnOptions(target="plan").validate()
