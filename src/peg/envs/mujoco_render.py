"""Headless offscreen rendering for peg's MuJoCo environments.

Importing this module selects EGL (``MUJOCO_GL=egl``; on a machine without a GPU Mesa's llvmpipe
provides it) unless the user chose a backend, so it must be imported before ``mujoco`` or
``dm_control``. Shadows and reflections are switched off: they cost about 5x per frame on the CPU
and add nothing a 64x64 observation needs.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # the backend is chosen above
import numpy as np


class OffscreenRenderer:
    """Renders ``size`` x ``size`` RGB frames of a MuJoCo model from one camera; the GL context
    is created on the first frame, so environments that never render never open one."""

    def __init__(self, model: mujoco.MjModel, size: int, camera: int | str = -1) -> None:
        self.model = model
        self.size = size
        self.camera = camera
        self._renderer: mujoco.Renderer | None = None

    def render(self, data: mujoco.MjData) -> np.ndarray:
        """The current frame of ``data`` as uint8 (size, size, 3)."""
        if self._renderer is None:
            self._renderer = mujoco.Renderer(self.model, self.size, self.size)
        self._renderer.update_scene(data, camera=self.camera)
        flags = self._renderer.scene.flags
        flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
        flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
        return self._renderer.render().copy()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
