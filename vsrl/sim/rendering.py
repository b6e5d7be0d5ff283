"""The wrist camera's off-screen renderer: one dm_control camera object, reused every frame
(building one per call costs about 2.5 ms, DESIGN.md)."""

from __future__ import annotations

import cv2
import numpy as np
from dm_control.mujoco import engine

CAMERA_NAME = "wrist_camera"


class WristCamera:
    """Renders the wrist camera as RGB (H, W, 3) or greyscale (H, W) uint8."""

    def __init__(self, physics, width: int, height: int, greyscale: bool = False):
        model = physics.model
        max_w, max_h = int(model.vis.global_.offwidth), int(model.vis.global_.offheight)
        if width > max_w or height > max_h:
            raise ValueError(f"image size {width}x{height} exceeds the off-screen buffer "
                             f"{max_w}x{max_h} of the scene")
        self.width, self.height, self.greyscale = int(width), int(height), bool(greyscale)
        self._camera = engine.Camera(physics, height=self.height, width=self.width,
                                     camera_id=CAMERA_NAME)
        self.fovy_deg = float(model.cam_fovy[model.camera(CAMERA_NAME).id])

    @property
    def shape(self) -> tuple[int, ...]:
        return (self.height, self.width) if self.greyscale else (self.height, self.width, 3)

    def render(self) -> np.ndarray:
        rgb = self._camera.render()
        if self.greyscale:
            return cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
        return rgb

    def close(self) -> None:
        self._camera = None
