"""sim eval's tick-by-tick trace: one line per control tick and per episode's end."""

import json

import numpy as np
import pytest

from holodex_cli.errors import UsageError
from holodex_cli.sim.evaluate import evaluate
from holodex_cli.sim.trace import EpisodeTrace
from tests.commands.cli import run
from tests.sim.test_evaluate import ScriptedPolicy


class ExplainingPolicy(ScriptedPolicy):
    """Holds still and says it acted on demo 3's frame 7 (as a VINN policy's explain() does)."""

    def act(self, images, state):
        super().act(images, state)
        return np.full(self.action_size, 0.01)

    def explain(self):
        return [{"episode": 3, "frame": 7, "dataset_row": 42, "distance": 0.123456789}]


def test_every_tick_then_the_end_of_each_episode(tmp_path):
    path = tmp_path / "runs" / "trace.jsonl"
    result = evaluate(ExplainingPolicy(), "touch", episodes=2, seed=3, trace=path)
    assert result.trace == str(path)
    records = [json.loads(line) for line in path.read_text().splitlines()]
    ticks = [r for r in records if r["type"] == "tick"]
    ends = [r for r in records if r["type"] == "end"]
    assert len(ticks) == sum(o.policy_steps for o in result.outcomes) == 100  # 2 x 10 s at 5 Hz
    assert [e["episode"] for e in ends] == [0, 1] and records[-1]["type"] == "end"
    assert ends[0]["failure"] == "timed out" and ends[0]["success"] is False
    first = ticks[0]
    assert first["episode"] == 0 and first["t"] == 0.0
    assert first["neighbour"] == {"episode": 3, "frame": 7, "dataset_row": 42, "distance": 0.12346}
    assert first["action_max"] == 0.01 and first["action_norm"] == pytest.approx(0.04, abs=1e-4)
    assert set(first["pose"]) >= {"x", "y", "z"}  # the button's privileged position
    assert first["retrieval_error"] is None  # not built from a sim recording
    # a tick's time goes up within an episode and starts again with the next one
    times = [t["t"] for t in ticks if t["episode"] == 0]
    assert times == sorted(times) and times[1] == pytest.approx(0.2)


def test_a_trace_is_a_jsonl_file():
    with pytest.raises(UsageError, match=r"`trace` must name a .jsonl file, got out.json"):
        EpisodeTrace("out.json")


def test_cli_writes_the_trace_and_says_where(tmp_path, capsys):
    path = tmp_path / "t.jsonl"
    code, out, err = run(capsys, "sim", "eval", "random", "--task", "touch", "--episodes", "1",
                         "--seed", "5", "--trace", path, quiet=False)
    assert code == 0 and f"trace: {path}" in err
    lines = [json.loads(line) for line in path.read_text().splitlines()]
    end = [x for x in lines if x["type"] == "end"]
    assert len(end) == 1 and sum(x["type"] == "tick" for x in lines) == end[0]["policy_steps"] > 0
    code, _, err = run(capsys, "sim", "eval", "random", "--task", "touch", "--episodes", "1",
                       "--trace", tmp_path / "t.csv")
    assert code != 0 and "--trace must name a .jsonl file" in err
