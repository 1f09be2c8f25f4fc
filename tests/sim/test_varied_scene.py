"""``--scene clean|varied`` (sim.variation): clean is the rig as it always was, varied draws its
lights, textures, camera poses, distractors and sensor per episode, from separate streams for
recording and scoring, and from separate colours for unseen objects."""

import colorsys
import hashlib
import json
import math

import numpy as np
import pytest

from holodex_cli.errors import UsageError
from holodex_cli.sim import variation as V
from holodex_cli.sim.episodes import start_episode
from holodex_cli.sim.evaluate import evaluate
from holodex_cli.sim.objects import select_objects
from holodex_cli.sim.recorder import METADATA_NAME, RecordConfig, record
from holodex_cli.sim.references import RandomPolicy
from holodex_cli.sim.scene import CAMERAS
from holodex_cli.sim.tasks import get_task, task_names
from holodex_cli.sim.teacher import sample_params
from holodex_cli.sim.world import JOINT_LIMITS, SimWorld, mujoco

# sha256 (first 16 hex) of each task's MJCF for its first object at max_image_size 64, taken
# before the scene setting existed: the clean scene is that document, byte for byte
CLEAN_XML = {"can-spin": "8be94860805dafdd", "rotate": "57121d0a207080c2",
             "spin": "7bb9c9f97b7a3df7", "touch": "6c65eca2fc652285"}


def _start(task_name, scene, seed=3, episode=0, purpose="record", objects="train", size=32):
    task = get_task(task_name)
    objs = select_objects(task.catalogue, objects, task.name)
    return task, start_episode(task, objs, seed, episode, size, scene=scene, purpose=purpose)


def test_every_task_is_pinned():
    assert set(CLEAN_XML) == set(task_names())


@pytest.mark.parametrize("task_name", sorted(CLEAN_XML))
def test_clean_scene_is_the_old_document_and_pixels(task_name):
    task, start = _start(task_name, "clean", size=64)
    try:
        assert start.variation is None and start.world.variation is None
        assert hashlib.sha256(start.world.xml.encode()).hexdigest()[:16] == CLEAN_XML[task_name]
        # no sensor stage: the frame is the renderer's own, the same every time
        with SimWorld(task, start.world.object, max_image_size=64) as plain:
            task.reset(plain, start.setup)
            for cam in CAMERAS:
                a = start.world.render(cam, 40, 40)[0]
                np.testing.assert_array_equal(a, plain.render(cam, 40, 40)[0])
                np.testing.assert_array_equal(a, start.world.render(cam, 40, 40)[0])
    finally:
        start.world.close()


def test_varied_is_reproducible_per_seed_and_differs_between_episodes():
    frames = {}
    for episode in (0, 0, 1):
        _, start = _start("rotate", "varied", episode=episode)
        try:
            frames.setdefault(episode, []).append(
                (start.variation.to_json(), start.world.render("cam_1", 48, 48)[0]))
        finally:
            start.world.close()
    (j0, f0), (j0b, f0b) = frames[0]
    assert j0 == j0b
    np.testing.assert_array_equal(f0, f0b)  # the same scene and the same sensor noise
    j1, f1 = frames[1][0]
    assert j1 != j0 and np.abs(f1.astype(int) - f0.astype(int)).mean() > 5
    _, clean = _start("rotate", "clean", size=48)
    try:
        clean_frame = clean.world.render("cam_1", 48, 48)[0]
    finally:
        clean.world.close()
    assert np.abs(clean_frame.astype(int) - f0.astype(int)).mean() > 5
    # the start state (and so the physics) is the clean episode's: only the look changes
    _, varied = _start("rotate", "varied", size=48)
    try:
        assert varied.setup.object_pose == clean.setup.object_pose
        np.testing.assert_array_equal(varied.setup.hand_q, clean.setup.hand_q)
    finally:
        varied.world.close()


def test_record_and_eval_draw_disjoint_scenes():
    rig = get_task("rotate").rig
    seen = {purpose: {V.draw_variation(rig, s, e, purpose, False).table.rgb1
                      for s in range(3) for e in range(15)} for purpose in V.PURPOSE_KEYS}
    assert len(seen["record"]) == 45 and len(seen["eval"]) == 45
    assert not seen["record"] & seen["eval"]  # not one scene in common, same seeds or not
    same = [V.draw_variation(rig, 7, 0, p, False) for p in ("record", "eval")]
    assert same[0].purpose == "record" and same[1].purpose == "eval"
    assert same[0].to_dict() | {"purpose": "eval"} != same[1].to_dict()


def _hues(v: V.SceneVariation):
    colours = [v.table.rgb1, v.table.rgb2] + [c for w in v.walls for c in (w.rgb1, w.rgb2)]
    colours += [d.rgba[:3] for d in v.distractors] + [li.diffuse for li in v.lights]
    return [colorsys.rgb_to_hsv(*c)[0] for c in colours]


def test_unseen_objects_get_colours_no_demo_had():
    for task_name in task_names():
        rig = get_task(task_name).rig
        for episode in range(12):
            for unseen, (lo, hi) in ((False, V.SEEN_HUES), (True, V.UNSEEN_HUES)):
                v = V.draw_variation(rig, 5, episode, "record", unseen)
                assert v.unseen is unseen
                hues = _hues(v)
                assert all(lo - 0.015 <= h <= hi + 0.015 for h in hues), (task_name, unseen, hues)
    assert V.SEEN_HUES[1] + 0.03 < V.UNSEEN_HUES[0]
    # an unseen object's episode is drawn from the unseen hues (the object decides, per episode)
    _, start = _start("spin", "varied", objects="all", episode=3)
    try:
        assert start.setup.object.split == "unseen" and start.variation.unseen
    finally:
        start.world.close()


def test_camera_jitter_stays_within_its_bounds_and_fills_them():
    task = get_task("spin")
    with SimWorld(task, task.catalogue[0], max_image_size=32) as clean:
        mujoco.mj_forward(clean.model, clean.data)
        shifts, turns, fovys = [], [], []
        for episode in range(25):
            v = V.draw_variation(task.rig, 11, episode, "eval", False)
            with SimWorld(task, task.catalogue[0], max_image_size=32, variation=v) as w:
                mujoco.mj_forward(w.model, w.data)
                for cam in CAMERAS:
                    a = mujoco.mj_name2id(w.model, mujoco.mjtObj.mjOBJ_CAMERA, cam)
                    b = mujoco.mj_name2id(clean.model, mujoco.mjtObj.mjOBJ_CAMERA, cam)
                    shift = w.data.cam_xpos[a] - clean.data.cam_xpos[b]
                    rel = w.data.cam_xmat[a].reshape(3, 3).T @ clean.data.cam_xmat[b].reshape(3, 3)
                    angle = math.degrees(math.acos(np.clip((np.trace(rel) - 1) / 2, -1, 1)))
                    fovy = w.model.cam_fovy[a] - clean.model.cam_fovy[b]
                    assert np.abs(shift).max() <= V.CAMERA_SHIFT_M + 1e-4
                    assert angle <= math.sqrt(3) * V.CAMERA_TURN_DEG + 0.01
                    assert abs(fovy) <= V.FOVY_DEG + 1e-3
                    np.testing.assert_allclose(shift, v.camera(cam).shift_m, atol=2e-5)
                    shifts.append(np.abs(shift).max())
                    turns.append(angle)
                    fovys.append(abs(fovy))
    assert max(shifts) >= 0.01 and max(turns) >= 2.0 and max(fovys) >= 2.0  # at least +-1 cm, 2 deg
    assert min(shifts) > 0 and min(turns) > 0


def _distractor_gaps(world) -> float:
    """The least distance (m) from a distractor to any geom of a body other than the world's."""
    m, d = world.model, world.data
    geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] != 0]
    extras = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, x.name)
              for x in world.variation.distractors]
    assert extras and min(extras) >= 0
    for c in d.contact[:d.ncon]:
        assert c.geom1 not in extras and c.geom2 not in extras
    return min(mujoco.mj_geomDistance(m, d, a, b, 1.0, None) for a in extras for b in geoms)


@pytest.mark.parametrize("task_name", task_names())
def test_distractors_never_touch_the_hand_or_the_object(task_name):
    rng = np.random.default_rng(0)
    for episode in range(2):
        task, start = _start(task_name, "varied", episode=episode, purpose="eval", size=16)
        world = start.world
        try:
            # the hand's whole reach: joint positions drawn over the limits
            for _ in range(60):
                q = rng.uniform(JOINT_LIMITS[:, 0], JOINT_LIMITS[:, 1])
                world.data.qpos[world.qpos_adr] = q
                mujoco.mj_kinematics(world.model, world.data)
                assert _distractor_gaps(world) > V.CLEARANCE_M / 2
            # the teacher's episode: the object as it is moved
            task.reset(world, start.setup)
            teacher = task.teacher(world, sample_params(start.teacher_rng), start.teacher_rng)
            while world.time < min(task.time_limit_s, 12.0):
                world.set_target(teacher.command(world.time))
                world.step(50)
                assert _distractor_gaps(world) > V.CLEARANCE_M / 2, world.time
        finally:
            world.close()


class _Spy(RandomPolicy):
    """Random actions, looking at cam_1 (the random reference itself renders nothing)."""

    def __init__(self):
        super().__init__()
        self.cameras, self.camera_shapes = ["cam_1"], {"cam_1": (40, 40)}
        self.first = []

    def reset(self):
        super().reset()
        self.first.append(None)

    def act(self, images, state):
        if self.first[-1] is None:
            self.first[-1] = images["cam_1"].copy()
        return super().act(images, state)


def test_eval_scores_on_its_own_compressed_scenes():
    spy = _Spy()
    result = evaluate(spy, "touch", episodes=1, seed=21, scene="varied", retrieval=False)
    assert result.scene == "varied" and result.to_dict()["scene"] == "varied"
    _, start = _start("touch", "varied", seed=21, purpose="eval", size=128)
    try:
        want = start.variation.compress(start.world.render("cam_1", 40, 40)[0])
    finally:
        start.world.close()
    np.testing.assert_array_equal(spy.first[0], want)  # noise, then the recorder's JPEG
    assert evaluate("random", "touch", episodes=1, seed=21).scene == "clean"


def test_a_varied_recording_saves_its_scene(tmp_path):
    manifest = record(RecordConfig(task="touch", episodes=1, seed=4, image_size=16,
                                   cameras=("cam_1",), depth_cameras=(), scene="varied"),
                      tmp_path / "rec")
    assert manifest["config"]["scene"] == "varied"
    from mcap.reader import make_reader

    with open(tmp_path / "rec" / manifest["episodes"][0]["file"], "rb") as f:
        meta = {m.name: dict(m.metadata) for m in make_reader(f).iter_metadata()}[METADATA_NAME]
    assert meta["scene"] == "varied"
    saved = json.loads(meta["scene_variation"])
    task = get_task("touch")
    drawn = V.draw_variation(task.rig, 4, 0, "record", unseen=False)
    assert saved == json.loads(drawn.to_json()) and saved["purpose"] == "record"
    assert V.JPEG_QUALITY[0] <= saved["jpeg_quality"] <= V.JPEG_QUALITY[1]


def test_clean_recordings_say_so(touch_recording):
    out, manifest = touch_recording
    assert manifest["config"]["scene"] == "clean"
    from mcap.reader import make_reader

    with open(out / manifest["episodes"][0]["file"], "rb") as f:
        meta = {m.name: dict(m.metadata) for m in make_reader(f).iter_metadata()}[METADATA_NAME]
    assert meta["scene"] == "clean" and "scene_variation" not in meta


def test_an_unknown_scene_is_refused():
    with pytest.raises(UsageError, match="`scene` must be one of clean, varied, got 'foggy'"):
        RecordConfig(task="touch", episodes=1, scene="foggy").validate()
    with pytest.raises(UsageError, match="`scene` must be one of"):
        evaluate("random", "touch", episodes=1, scene="foggy")


def test_sensor_noise_and_jpeg_change_the_frame_by_a_little():
    v = V.draw_variation(get_task("touch").rig, 0, 0, "eval", False)
    rng = np.random.default_rng(0)
    flat = np.full((32, 32, 3), 128, np.uint8)
    noisy = v.sensor(flat, rng)
    diff = noisy.astype(float) - 128 * np.asarray(v.gain)
    assert abs(diff.std() - v.noise_std) < 0.6
    out = v.compress(noisy)
    assert out.shape == flat.shape and out.dtype == np.uint8
    assert 0 < np.abs(out.astype(int) - noisy.astype(int)).mean() < 8


@pytest.mark.parametrize("task_name", task_names())
def test_the_yardstick_holds_on_varied_scenes_because_only_the_pixels_differ(task_name, tmp_path):
    """The references (teacher, random, blind replay, ``state-nn``) never look at an image, so on
    varied scenes they score what they score on clean ones if the physics and the recorded
    states are the clean scene's: shown here on an episode of each, the bounds themselves are
    measured over 50 in ``test_references_bounds.py`` (running those again on varied scenes
    would double the suite's slowest file for the same numbers)."""
    from holodex_cli.io.dataset import Dataset
    from holodex_cli.io.ingest import ingest

    for name in ("teacher", "random"):
        clean, varied = (evaluate(name, task_name, episodes=1, seed=7000, objects="train",
                                  scene=s, retrieval=False) for s in ("clean", "varied"))
        assert [(o.success, o.duration_s, o.progress, o.failure) for o in varied.outcomes] == \
            [(o.success, o.duration_s, o.progress, o.failure) for o in clean.outcomes], name
    datasets = {}
    for scene in ("clean", "varied"):
        record(RecordConfig(task=task_name, episodes=1, seed=5150, image_size=16,
                            cameras=("cam_1",), depth_cameras=(), scene=scene), tmp_path / scene)
        ingest([str(tmp_path / scene)], tmp_path / f"ds_{scene}")
        datasets[scene] = Dataset.open(tmp_path / f"ds_{scene}")
    clean, varied = datasets["clean"], datasets["varied"]
    np.testing.assert_array_equal(varied.states, clean.states)  # what replay and state-nn use
    np.testing.assert_array_equal(varied.timestamps, clean.timestamps)
    assert not np.array_equal(varied.images("cam_1"), clean.images("cam_1"))  # but not what they see
