"""An ASUS Xtion Pro-like RGB-D camera: pinhole intrinsics, structured-light depth noise.

Depth follows the disparity model of structured-light sensors (Khoshelham & Elberink
2012): the sensor measures disparity ``d = f * b / z`` at its native 640x480, with
f = 570 px and b = 7.5 cm, in 1/8-pixel steps, so the depth step ``z^2 / (8 f b)`` grows
with ``z^2``: 2.9 mm at 1 m, 6.6 mm at 1.5 m, 11.7 mm at 2 m. Disparity carries Gaussian
noise of 0.05 native pixels, a depth noise ``0.05 z^2 / (f b)`` of 1.2 mm at 1 m, 2.6 mm at
1.5 m and 4.7 mm at 2 m. The smaller modes (320x240, 160x120) are decimated from the native
disparity map, one native pixel kept per block, so they keep the native step and noise:
``sensor_fx`` stays at the native focal length when ``scaled`` changes the output's.
Pixels at depth discontinuities (the projector's shadow) and out of range come back as 0,
as the real sensor reports them.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class XtionCamera:
    width: int = 640
    height: int = 480
    fx: float = 570.0
    fy: float = 570.0
    sensor_fx: float = 570.0  # the focal length at which disparity is measured: the native 640x480's
    baseline_m: float = 0.075
    disparity_step_px: float = 1.0 / 8.0
    disparity_noise_px: float = 0.05
    min_range_m: float = 0.5
    max_range_m: float = 3.5
    edge_jump_m: float = 0.04  # a neighbour this much further away casts a projector shadow
    edge_dropout: float = 0.6  # probability that a shadow-edge pixel is missing
    rgb_noise: float = 1.0  # std of the RGB sensor noise, 8-bit levels
    near_plane_m: float = 0.1
    far_plane_m: float = 8.0

    def scaled(self, width: int, height: int) -> XtionCamera:
        """The same camera at another resolution (the Xtion also streams QVGA and QQVGA, decimated from VGA).

        The output's focal lengths scale with its size; the disparity's (``sensor_fx``) does not.
        """
        from dataclasses import replace

        return replace(
            self, width=width, height=height, fx=self.fx * width / self.width, fy=self.fy * height / self.height
        )

    def sense_depth(self, z_m: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """What the sensor reports for the true depth ``z_m``: uint16 millimetres, 0 = missing.

        Each output pixel is one native pixel of the decimated disparity map: disparity, its noise and
        its 1/8-pixel steps are in native pixels (``sensor_fx``), whatever the output size.
        """
        fb = self.sensor_fx * self.baseline_m
        disparity = fb / np.maximum(z_m, 1e-3)
        disparity = disparity + self.disparity_noise_px * rng.standard_normal(size=z_m.shape, dtype=np.float32)
        disparity = np.round(disparity / self.disparity_step_px) * self.disparity_step_px
        z = fb / np.maximum(disparity, 1e-6)
        valid = (z_m >= self.min_range_m) & (z_m <= self.max_range_m)
        # projector shadow: a pixel whose right neighbour is much further away (the IR
        # projector sits beside the camera) is often missing
        jump = np.zeros_like(z_m, dtype=bool)
        jump[:, :-1] = (z_m[:, 1:] - z_m[:, :-1]) > self.edge_jump_m
        jump[:, 1:] |= (z_m[:, :-1] - z_m[:, 1:]) > self.edge_jump_m
        jump = cv2.dilate(jump.astype(np.uint8), np.ones((1, 3), np.uint8)).astype(bool)
        valid &= ~(jump & (rng.random(z_m.shape, dtype=np.float32) < self.edge_dropout))
        return np.where(valid, np.round(z * 1000.0), 0).astype(np.uint16)

    def shade_rgb(
        self, rgb: np.ndarray, z_m: np.ndarray, shade_mask: np.ndarray, rng: np.random.Generator
    ) -> np.ndarray:
        """Lambertian shading from the depth map's normals on ``shade_mask`` pixels, plus sensor noise.

        The renderer draws soft bodies unlit; shading from the surface normals makes the
        folds visible in RGB as they are on a real garment.
        """
        out = rgb.astype(np.float32)
        rows, cols = np.flatnonzero(shade_mask.any(1)), np.flatnonzero(shade_mask.any(0))
        if len(rows):  # normals only where they are used: the box around the shaded pixels, plus the blur's reach
            pad = 4
            r0, r1 = max(rows[0] - pad, 0), min(rows[-1] + pad + 1, z_m.shape[0])
            c0, c1 = max(cols[0] - pad, 0), min(cols[-1] + pad + 1, z_m.shape[1])
            z = cv2.GaussianBlur(np.ascontiguousarray(z_m[r0:r1, c0:c1]), (5, 5), 0)
            dzdx = cv2.Sobel(z, cv2.CV_32F, 1, 0, ksize=3) / 8.0 * self.fx / np.maximum(z, 1e-3)
            dzdy = cv2.Sobel(z, cv2.CV_32F, 0, 1, ksize=3) / 8.0 * self.fy / np.maximum(z, 1e-3)
            normal = np.stack([-dzdx, -dzdy, np.ones_like(z)], axis=-1)
            normal /= np.linalg.norm(normal, axis=-1, keepdims=True)
            light = np.array([0.3, -0.5, 0.81], dtype=np.float32)
            light /= np.linalg.norm(light)
            lambert = np.clip(normal @ light, 0.0, 1.0)
            shade = np.where(shade_mask[r0:r1, c0:c1], 0.35 + 0.65 * lambert, 1.0)[..., None]
            out[r0:r1, c0:c1] *= shade
        if self.rgb_noise > 0:
            out += self.rgb_noise * rng.standard_normal(size=out.shape, dtype=np.float32)
        return np.clip(out + 0.5, 0, 255).astype(np.uint8)  # round half up (out >= 0 after the clip)


def height_above_floor(depth_mm: np.ndarray, garment: np.ndarray) -> np.ndarray:
    """How much nearer than the floor the sensor saw each pixel (mm; NaN where it saw nothing).

    The floor's plane is fitted to the pixels of ``depth_mm`` that are not ``garment`` and have a depth: a
    plane's inverse depth is linear in the pixel coordinates, so a least-squares fit of 1/depth suffices."""
    depth = np.asarray(depth_mm, dtype=float)
    r, c = np.indices(depth.shape)
    floor = ~garment & (depth > 0)
    design = np.c_[r[floor], c[floor], np.ones(floor.sum())]
    a, b, d = np.linalg.lstsq(design, 1.0 / depth[floor], rcond=None)[0]
    return np.where(depth > 0, 1.0 / (a * r + b * c + d) - depth, np.nan)
