import numpy as np
import pytest

from holodex_cli.sim import gl
from holodex_cli.errors import UsageError
from holodex_cli.sim.tasks import get_task
from holodex_cli.sim.world import SimWorld, mujoco


def test_rgb_and_metric_depth_from_one_render():
    task = get_task("spin")
    with SimWorld(task, task.catalogue[0], max_image_size=64) as w:
        task.reset(w, task.sample_start(w, np.random.default_rng(0)))
        rgb, depth = w.render("cam_1", 48, 64, depth=True)
        assert rgb.shape == (48, 64, 3) and rgb.dtype == np.uint8
        assert depth.shape == (48, 64) and depth.dtype == np.float32
        assert rgb.std() > 10  # a scene, not a blank frame
        m, d = w.model, w.data
        for name in ("cam_1", "cam_2", "cam_3"):
            # the centre pixel of an odd-sized image lies on the optical axis: its depth is the
            # distance to the first surface along that axis
            _, depth = w.render(name, 33, 33, depth=True)
            cam = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, name)
            forward = -d.cam_xmat[cam].reshape(3, 3)[:, 2]
            hit = mujoco.mj_ray(m, d, d.cam_xpos[cam], forward, None, 1, -1, np.zeros(1, np.int32))
            assert abs(depth[16, 16] - hit) < 0.003, name
        small, none = w.render("cam_2", 16, 16)
        assert small.shape == (16, 16, 3) and none is None


def test_backend_choice():
    assert gl.choose_backend("OSMesa", probe=lambda b: (False, "unused")) == "osmesa"
    tried = []
    assert gl.choose_backend("", probe=lambda b: (tried.append(b) or b == "osmesa", "no")) == "osmesa"
    assert tried == ["egl", "osmesa"]
    with pytest.raises(UsageError, match="libegl1 libgl1 libgl1-mesa-dri libosmesa6.*MUJOCO_GL"):
        gl.choose_backend("", probe=lambda b: (False, f"{b} is missing"))


def test_training_after_rendering_does_not_crash():
    """Mesa's and triton's LLVM clash when Mesa loads first: render, then build an Adam optimiser."""
    import subprocess
    import sys

    code = (
        "from holodex_cli.sim.gl import import_mujoco\n"
        "mujoco = import_mujoco()\n"
        "m = mujoco.MjModel.from_xml_string(\"<mujoco><worldbody><geom size='1'/></worldbody></mujoco>\")\n"
        "r = mujoco.Renderer(m, 16, 16); r.update_scene(mujoco.MjData(m)); r.render()\n"
        "import torch\n"
        "torch.optim.Adam([torch.nn.Parameter(torch.zeros(2))])\n"
        "print('ok')\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0 and done.stdout.strip() == "ok", done.stderr[-2000:]
