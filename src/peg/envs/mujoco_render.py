"""Headless offscreen rendering for peg's MuJoCo environments.

Importing this module selects EGL (``MUJOCO_GL=egl``; on a machine without a GPU Mesa's llvmpipe
provides it) unless the user chose a backend, so it must be imported before ``mujoco`` or
``dm_control``. Shadows and reflections are switched off: they cost about 5x per frame on the CPU
and add nothing a 64x64 observation needs.

`StateRenderer` draws arbitrary states (figures: goals, final states) in a scratch ``MjData`` of
its own, so the environment's simulation is never touched; `Marker` geoms (goal markers) exist
only in the drawn frame.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # the backend is chosen above
import numpy as np

IDENTITY_MAT = np.eye(3).ravel()


@dataclass(frozen=True)
class Marker:
    """A geom added to one frame only (no physics, no collisions), e.g. a goal marker.

    ``shape`` is an MJCF geom type (``"sphere"``, ``"box"``, ``"cylinder"``, ...); ``pos`` and
    ``size`` are in metres as in MJCF; ``rgba`` in [0, 1] (alpha below 1: translucent)."""

    shape: str
    pos: Sequence[float]
    size: Sequence[float]
    rgba: Sequence[float]


def add_markers(scene: mujoco.MjvScene, markers: Sequence[Marker]) -> None:
    """Append ``markers`` to a scene after ``update_scene`` (up to the scene's geom capacity)."""
    for marker in markers:
        geom = getattr(mujoco.mjtGeom, f"mjGEOM_{marker.shape.upper()}", None)
        if geom is None:
            raise ValueError(f"unknown marker shape {marker.shape!r}")
        if scene.ngeom >= scene.maxgeom:
            raise ValueError(f"scene is full ({scene.maxgeom} geoms); cannot add {marker!r}")
        mujoco.mjv_initGeom(
            scene.geoms[scene.ngeom],
            int(geom),
            np.asarray(marker.size, np.float64),
            np.asarray(marker.pos, np.float64),
            IDENTITY_MAT,
            np.asarray(marker.rgba, np.float32),
        )
        scene.ngeom += 1


class OffscreenRenderer:
    """Renders ``size`` x ``size`` RGB frames of a MuJoCo model from one camera; the GL context
    is created on the first frame, so environments that never render never open one."""

    def __init__(self, model: mujoco.MjModel, size: int, camera: int | str = -1) -> None:
        self.model = model
        self.size = size
        self.camera = camera
        self._renderer: mujoco.Renderer | None = None

    def render(self, data: mujoco.MjData, markers: Sequence[Marker] = ()) -> np.ndarray:
        """The current frame of ``data`` as uint8 (size, size, 3), with ``markers`` drawn in."""
        if self._renderer is None:
            self._renderer = mujoco.Renderer(self.model, self.size, self.size)
        self._renderer.update_scene(data, camera=self.camera)
        add_markers(self._renderer.scene, markers)
        flags = self._renderer.scene.flags
        flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
        flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
        return self._renderer.render().copy()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


class StateRenderer:
    """Frames of arbitrary states for figures: each state is written into a scratch ``MjData``
    (never the environment's), forwarded, and drawn from one camera at any size up to the model's
    offscreen buffer; one GL context per size, opened on first use."""

    def __init__(self, model: mujoco.MjModel, camera: int | str = -1) -> None:
        self.model = model
        self.camera = camera
        self.data = mujoco.MjData(model)
        self._renderers: dict[int, OffscreenRenderer] = {}

    @property
    def max_size(self) -> int:
        """The largest square frame the model's offscreen buffer holds."""
        return int(min(self.model.vis.global_.offwidth, self.model.vis.global_.offheight))

    def render(
        self,
        write: Callable[[mujoco.MjData], None],
        size: int,
        markers: Sequence[Marker] = (),
    ) -> np.ndarray:
        """``write(data)`` puts a state into the reset scratch data; returns its frame, uint8
        (size, size, 3), with ``markers`` drawn in."""
        size = int(size)
        if not 1 <= size <= self.max_size:
            raise ValueError(f"image size must be in 1..{self.max_size}, got {size}")
        mujoco.mj_resetData(self.model, self.data)
        write(self.data)
        mujoco.mj_forward(self.model, self.data)
        if size not in self._renderers:
            self._renderers[size] = OffscreenRenderer(self.model, size, self.camera)
        return self._renderers[size].render(self.data, markers)

    def close(self) -> None:
        for renderer in self._renderers.values():
            renderer.close()
        self._renderers.clear()
