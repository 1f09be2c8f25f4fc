"""Offscreen rendering of the rig's fixed cameras: RGB and metric depth from one pass.

Each camera may be rendered at its own size (a viewport inside the model's offscreen
framebuffer). Depth comes from the same render as the colour image, so a depth frame costs only
the read-back.
"""

from __future__ import annotations

import atexit

import cv2
import numpy as np

from holodex_cli.errors import UsageError
from holodex_cli.sim import gl

mujoco = gl.import_mujoco()

# OpenGL contexts are costly to make (~0.2-0.5 s on CPU) and independent of the model, so one
# per framebuffer size is kept for the life of the process; each model gets its own MjrContext.
_GL_CONTEXTS: dict[tuple[int, int], object] = {}
_shutting_down = False


def _gl_context(width: int, height: int):
    key = (int(width), int(height))
    if key not in _GL_CONTEXTS:
        _GL_CONTEXTS[key] = mujoco.GLContext(*key)
    return _GL_CONTEXTS[key]


@atexit.register
def _free_gl_contexts() -> None:
    global _shutting_down
    _shutting_down = True  # renderers collected after this must not touch the freed contexts
    while _GL_CONTEXTS:
        _, ctx = _GL_CONTEXTS.popitem()
        try:
            ctx.free()
        except Exception:  # noqa: BLE001 - best effort at exit
            pass


class CameraRenderer:
    """Renders named model cameras to ``(H, W, 3)`` uint8 RGB and ``(H, W)`` float32 metres."""

    MAX_RANGE_M = 3.0  # beyond this a depth camera reports 0 (no return), like a RealSense

    def __init__(self, model, max_height: int, max_width: int):
        self.model = model
        buf_w, buf_h = model.vis.global_.offwidth, model.vis.global_.offheight
        if max_width > buf_w or max_height > buf_h:
            raise UsageError(f"image size {max_height}x{max_width} exceeds the sim's framebuffer "
                             f"{buf_h}x{buf_w}")
        self._gl = None
        self._ctx = None
        try:
            self._gl = _gl_context(buf_w, buf_h)
            self._gl.make_current()
            self._ctx = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_100.value)
        except Exception as e:  # noqa: BLE001 - every backend fails in its own way
            self.close()
            raise gl.renderer_error(e) from None
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, self._ctx)
        self._ctx.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR  # reverse Z, as mujoco.Renderer
        self._scene = mujoco.MjvScene(model, maxgeom=max(200, 2 * model.ngeom))
        self._option = mujoco.MjvOption()
        self._camera = mujoco.MjvCamera()
        self._camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
        extent = model.stat.extent
        self._near = np.float32(model.vis.map.znear * extent)
        self._far = np.float32(model.vis.map.zfar * extent)

    def camera_id(self, name: str) -> int:
        cid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, name)
        if cid < 0:
            raise UsageError(f"the sim has no camera {name!r}")
        return cid

    def render(self, data, camera: str, height: int, width: int,
               depth: bool = False) -> tuple[np.ndarray, np.ndarray | None]:
        """RGB image (and depth in metres, 0 where nothing was hit) of ``camera``."""
        if self._ctx is None:
            raise RuntimeError("renderer is closed")
        self._gl.make_current()
        # the OpenGL context is shared by every model's renderer of this framebuffer size: bind
        # this one's offscreen buffer again, or a frame is drawn into (and read from) another's
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, self._ctx)
        self._camera.fixedcamid = self.camera_id(camera)
        mujoco.mjv_updateScene(self.model, data, self._option, None, self._camera,
                               mujoco.mjtCatBit.mjCAT_ALL.value, self._scene)
        rect = mujoco.MjrRect(0, 0, int(width), int(height))
        mujoco.mjr_render(rect, self._scene, self._ctx)
        rgb = np.empty((height, width, 3), np.uint8)
        z = np.empty((height, width), np.float32) if depth else None
        mujoco.mjr_readPixels(rgb, z, rect, self._ctx)
        rgb = cv2.flip(rgb, 0)  # OpenGL rows run bottom-up
        if z is None:
            return rgb, None
        return rgb, self._metric_depth(cv2.flip(z, 0))

    def _metric_depth(self, z: np.ndarray) -> np.ndarray:
        """Reverse-Z depth buffer values -> distance along the optical axis in metres."""
        far, near = self._far, self._near
        c = -(far + near) / (far - near)
        d = -(np.float32(2) * far * near) / (far - near)
        c = np.float32(-0.5) * c - np.float32(0.5)
        d = np.float32(-0.5) * d
        metres = (d / (z.astype(np.float64) + c)).astype(np.float32)
        metres[(z <= 0) | ~np.isfinite(metres) | (metres > self.MAX_RANGE_M)] = 0.0
        return np.ascontiguousarray(metres)

    def close(self) -> None:
        """Free this model's render context (the shared OpenGL context stays)."""
        if self._ctx is not None and self._gl is not None and not _shutting_down:
            self._gl.make_current()
            self._ctx.free()
        self._ctx = None
        self._gl = None

    def __enter__(self) -> "CameraRenderer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self) -> None:  # best effort; callers should close()
        try:
            self.close()
        except Exception:  # noqa: BLE001 - interpreter shutdown
            pass
