"""The pose-nn reference: retrieval by the object's true pose (a perfect encoder's ceiling)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from holodex_cli.errors import InputError


@pytest.fixture(scope="module")
def spin_demos(tmp_path_factory):
    from holodex_cli.io.ingest import IngestConfig, ingest
    from holodex_cli.sim.recorder import RecordConfig, record

    root = tmp_path_factory.mktemp("posenn")
    record(RecordConfig(task="spin", episodes=2, seed=21, image_size=32, cameras=("cam_2",),
                        depth_cameras=()), root / "rec")
    ingest([root / "rec"], root / "ds", IngestConfig())
    return root / "ds"


def test_pose_nn_first_pick_is_the_demo_with_the_same_start(spin_demos):
    from holodex_cli.io.dataset import Dataset
    from holodex_cli.sim.evaluate import evaluate
    from holodex_cli.sim.references import reference_policy

    from holodex_cli.policy import PolicyLike

    policy = reference_policy("pose-nn", demos=spin_demos)
    assert isinstance(policy, PolicyLike)
    ds = Dataset.open(spin_demos)
    picks = []
    act = policy.act

    def spy(images, state):
        out = act(images, state)
        picks.append(policy.explain()[0])
        return out

    policy.act = spy
    # the recorder's seed and episode give the same start: the best frame is that demo's first
    result = evaluate(policy, "spin", episodes=1, seed=21, objects="all", demos=spin_demos)
    first = picks[0]
    assert first["episode"] == 0 and first["row"] == ds.episodes[0].start
    assert result.retrieval["policy"]["first_tick"]["position_mm"] < 0.5
    assert policy.cameras == [] and np.isfinite(first["cost"])
    # the recency buffer: no row is picked twice within B ticks
    rows = [p["row"] for p in picks[:policy.options.buffer]]
    assert len(rows) == len(set(rows))


def test_pose_nn_needs_tracks_and_the_sim(spin_demos, monkeypatch):
    from holodex_cli.sim import privileged
    from holodex_cli.sim.references import reference_policy

    policy = reference_policy("pose-nn", demos=spin_demos)
    with pytest.raises(RuntimeError, match="score it with sim eval"):
        policy.act({}, np.zeros(16))
    monkeypatch.setattr(privileged, "dataset_poses", lambda ds: [None] * ds.num_frames)
    with pytest.raises(InputError, match="pose-nn needs demos recorded in this sim"):
        reference_policy("pose-nn", demos=spin_demos)


def test_pose_nn_ignores_a_buffer_that_holds_every_movable_frame(spin_demos):
    from holodex_cli.sim.evaluate import evaluate
    from holodex_cli.sim.ref_pose_nn import PoseNNPolicy
    from holodex_cli.vinn_core.retrieval import unfinished

    # every frame the movable filter keeps is in the buffer: the buffer is then ignored, as in the
    # image search, rather than leaving only passed-over frames (all at cost inf, argmin row 0)
    policy = PoseNNPolicy(spin_demos, buffer=100_000)
    # a min_step these short demos often cannot reach again, so that some frames are passed over
    policy.options = dataclasses.replace(policy.options, min_step=0.8)
    costs, passed_over = [], []
    act = policy.act

    def spy(images, state):
        alive = unfinished(policy.rows, state, policy.states, policy.next_row, policy.last_row,
                           policy.options)
        passed_over.append(int((~alive).sum()))
        policy.buffer.clear()
        policy.buffer.add(policy.rows[alive])
        out = act(images, state)
        costs.append(policy.explain()[0]["cost"])
        return out

    policy.act = spy
    evaluate(policy, "spin", episodes=1, seed=21, objects="all", demos=spin_demos)
    assert max(passed_over) > 0 and np.isfinite(costs).all()
