"""The yardstick per task (issue 9), over 50 episodes on fixed seeds: teacher >= 90%, random
<= 5%, replay <= 35%, state-nn <= 35%. Demos: 30 teacher episodes recorded on seed 5150 (one
16 px camera: the references never look), scored on eval seed 7000, training objects.

These are the issue's acceptance bounds, not tuned to pass: a task that fails one is a task
that does not yet measure what it should (e.g. one a blind replay solves), and the test stays
red until the task is fixed. A run stops as soon as the remaining seeded episodes cannot change
the verdict (``verdict_decided``), so each case gives the 50-episode run's pass or fail in less time.
"""

import pytest

from holodex_cli.io.ingest import ingest
from holodex_cli.sim.evaluate import evaluate
from holodex_cli.sim.recorder import RecordConfig, record
from holodex_cli.sim.references import reference_policy
from holodex_cli.sim.tasks import task_names
from tests.sim.verdicts import passes, verdict_decided

EPISODES = 50
EVAL_SEED = 7000
RECORD_SEED = 5150
DEMOS = 30
REFERENCES = ("teacher", "random", "replay", "state-nn")
BOUNDS = {"teacher": (0.90, 1.0), "random": (0.0, 0.05), "replay": (0.0, 0.35),
          "state-nn": (0.0, 0.35)}


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    cache = {}

    def get(task):
        if task not in cache:
            root = tmp_path_factory.mktemp(f"{task}_demos")
            record(RecordConfig(task=task, episodes=DEMOS, seed=RECORD_SEED, image_size=16,
                                cameras=("cam_1",), depth_cameras=()), root / "rec")
            ingest([str(root / "rec")], root / "ds")
            cache[task] = root / "ds"
        return cache[task]

    return get


def test_the_early_verdict_is_the_full_runs():
    import itertools
    from types import SimpleNamespace

    for lo, hi, n in ((0.9, 1.0, 6), (0.0, 0.35, 6), (0.0, 0.05, 5)):
        for results in itertools.product((False, True), repeat=n):
            outcomes = [SimpleNamespace(success=r) for r in results]
            stop, run = verdict_decided(lo, hi, n), n
            for i in range(1, n):
                if stop(outcomes[:i]):
                    run = i
                    break
            full = lo * n - 1e-9 <= sum(results) <= hi * n + 1e-9
            assert passes(sum(results[:run]), run, lo, hi, n) == full, (lo, hi, results, run)


def _check(task, name, demos):
    policy = reference_policy(name, demos=demos(task) if name in ("replay", "state-nn") else None)
    lo, hi = BOUNDS[name]
    result = evaluate(policy, task, episodes=EPISODES, seed=EVAL_SEED, objects="train",
                      stop=verdict_decided(lo, hi, EPISODES))
    assert passes(result.successes, result.episodes, lo, hi, EPISODES), (
        f"{name} on {task}: {result.successes} of the first {result.episodes} of {EPISODES} "
        f"episodes succeeded, outside the yardstick's {lo:.0%}..{hi:.0%} whatever the rest do")


# Measured failures of the yardstick, kept visible: strict, so a fix that brings one inside its
# bound fails here until the mark is removed. None at present: spin's blind references met
# their bounds once spin asked for a held turn to a post either way (docs/results.md; they
# succeeded 19-41/50 when turning 90 degrees counter-clockwise was enough).
KNOWN_FAILURES: dict[tuple[str, str], str] = {}


def _cases():
    for task in task_names():  # every registered task, new ones included
        for name in REFERENCES:
            reason = KNOWN_FAILURES.get((task, name))
            marks = [pytest.mark.xfail(strict=True, reason=reason)] if reason else []
            yield pytest.param(task, name, marks=marks, id=f"{task}/{name}")  # split per task


@pytest.mark.slow
@pytest.mark.parametrize("task, name", list(_cases()))
def test_reference_bounds(demos, task, name):
    _check(task, name, demos)
