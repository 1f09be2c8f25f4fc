"""Pick a headless OpenGL backend for MuJoCo before ``mujoco`` is imported.

MuJoCo reads ``MUJOCO_GL`` once, when ``mujoco`` is first imported, and PyOpenGL fixes its
platform at the same moment, so a failed backend cannot be swapped for another in the same
process. We therefore respect an existing ``MUJOCO_GL``; otherwise we probe ``egl`` and then
``osmesa`` in a short child process and set the first that renders. Every sim module that
renders imports mujoco through :func:`import_mujoco`.
"""

from __future__ import annotations

import importlib
import logging
import os
import subprocess
import sys

from holodex_cli.errors import UsageError
from holodex_cli.extras import install_hint

log = logging.getLogger(__name__)

CANDIDATES = ("egl", "osmesa")
DEBIAN_PACKAGES = "libegl1 libgl1 libgl1-mesa-dri libosmesa6"
_HINT = (f"install the Debian packages {DEBIAN_PACKAGES} (apt-get install -y {DEBIAN_PACKAGES}) "
         "or set MUJOCO_GL to a backend that works on this machine")

_PROBE = """
import mujoco
m = mujoco.MjModel.from_xml_string('<mujoco><worldbody><geom size=".1"/></worldbody></mujoco>')
r = mujoco.Renderer(m, 8, 8)
d = mujoco.MjData(m)
r.update_scene(d)
r.render()
r.close()
"""

_chosen: str | None = None


def _probe(backend: str) -> tuple[bool, str]:
    env = dict(os.environ, MUJOCO_GL=backend)
    env.pop("PYOPENGL_PLATFORM", None)
    try:
        proc = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True,
                              text=True, timeout=60)
    except (OSError, subprocess.TimeoutExpired) as e:
        return False, str(e)
    lines = (proc.stderr or "").strip().splitlines()
    return proc.returncode == 0, (lines[-1] if lines else f"exit code {proc.returncode}")


def choose_backend(existing: str, probe=_probe, candidates=CANDIDATES) -> str:
    """``existing`` (the user's MUJOCO_GL) if set, else the first candidate that renders."""
    existing = existing.strip().lower()
    if existing:
        return existing
    reasons = []
    for backend in candidates:
        ok, why = probe(backend)
        if ok:
            return backend
        reasons.append(f"{backend}: {why}")
    raise UsageError("no headless OpenGL backend works for MuJoCo rendering ("
                     + "; ".join(reasons) + f"); {_HINT}")


def select_backend() -> str:
    """Set ``MUJOCO_GL`` (if unset) to a backend that renders here and return its name."""
    global _chosen
    if _chosen is None:
        if "mujoco" in sys.modules:  # too late to choose: mujoco has read MUJOCO_GL already
            _chosen = os.environ.get("MUJOCO_GL", "").strip().lower() or "default"
        else:
            _chosen = choose_backend(os.environ.get("MUJOCO_GL", ""))
            os.environ["MUJOCO_GL"] = _chosen
            log.debug("MuJoCo rendering backend: %s", _chosen)
    return _chosen


def _load_triton_first() -> None:
    """Load triton's native library (shipped with CUDA builds of torch) before Mesa's.

    Both bundle LLVM: when Mesa's GL driver is loaded first, the first later import of
    ``triton._C.libtriton`` (which ``torch.optim`` triggers through ``torch._dynamo``) crashes
    the process with a segmentation fault. Loaded in this order both work.
    """
    try:
        importlib.import_module("triton._C.libtriton")
    except Exception:  # noqa: BLE001 - no triton (CPU torch) or an unusable one: nothing to order
        pass


def import_mujoco():
    """``import mujoco`` with a working rendering backend selected first."""
    select_backend()
    _load_triton_first()
    try:
        import mujoco
    except ImportError as e:
        raise UsageError(f"the simulator needs MuJoCo ({e}); install the extra: "
                         f"{install_hint('sim')}") from None
    except RuntimeError as e:  # mujoco rejects an unknown MUJOCO_GL value at import
        raise UsageError(f"{e}; set MUJOCO_GL to egl or osmesa (or unset it to choose "
                         "automatically)") from None
    return mujoco


def renderer_error(error: BaseException) -> UsageError:
    """A one-line error for a rendering context that could not be made."""
    backend = os.environ.get("MUJOCO_GL", "(unset)")
    return UsageError(f"MuJoCo could not open an offscreen OpenGL context with MUJOCO_GL={backend} "
                      f"({type(error).__name__}: {error}); {_HINT}")
