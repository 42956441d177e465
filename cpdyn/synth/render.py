"""A small CPU renderer for the capture generator: the scene as an RGB-D camera sees it.

The scene is the green floor (z = 0), the green wall (y = ``wall_y``), the garment's triangle
mesh and the arm's green sleeve (a triangulated cylinder). The floor and the wall are planes:
their depth is ray-plane intersection, computed once per camera. Triangles are drawn far to near
(painter's algorithm) into an index buffer with OpenCV's ``fillConvexPoly``; each pixel's depth is
then the exact intersection of its ray with the plane of the triangle it shows, so depth is smooth
across a triangle and exact at its vertices. The garment's mesh is fine (2 cm triangles are 5-10
pixels at 640x480), so drawing order by triangle centroid is right wherever the cloth does not cross
itself. A 640x480 frame takes about 27 ms, against 148 ms for PyBullet's TinyRenderer on this CPU.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from cpdyn.synth.camera import XtionCamera

SUBPIXEL_BITS = 4  # fillConvexPoly's fixed-point vertices: 1/16 pixel


def look_at(eye, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """World-to-camera rotation (rows: right, down, forward), OpenCV's camera axes."""
    eye, target, up = (np.asarray(a, dtype=np.float64) for a in (eye, target, up))
    forward = target - eye
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, up)
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    return np.stack([right, down, forward])


def cylinder_mesh(
    base: np.ndarray, axis: np.ndarray, radius: float, length: float, segments: int = 16
) -> tuple[np.ndarray, np.ndarray]:
    """A closed cylinder from ``base`` along ``axis`` as vertices (2 s + 2, 3) and triangles."""
    axis = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    helper = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(axis, helper)
    u /= np.linalg.norm(u)
    w = np.cross(axis, u)
    ang = np.linspace(0, 2 * math.pi, segments, endpoint=False)
    ring = radius * (np.cos(ang)[:, None] * u + np.sin(ang)[:, None] * w)
    verts = np.concatenate([base + ring, base + axis * length + ring, [base, base + axis * length]])
    s = segments
    faces = []
    for i in range(s):
        j = (i + 1) % s
        faces += [(i, j, s + j), (i, s + j, s + i), (2 * s, j, i), (2 * s + 1, s + i, s + j)]
    return verts, np.array(faces, dtype=np.int64)


@dataclass
class Frame:
    rgb: np.ndarray  # (H, W, 3) uint8, before shading and noise
    z_m: np.ndarray  # (H, W) float32, depth along the optical axis
    garment: np.ndarray  # (H, W) bool
    arm: np.ndarray  # (H, W) bool


class SceneRenderer:
    """Renders the floor, the wall, one garment mesh and the sleeve from a fixed camera."""

    def __init__(self, camera: XtionCamera, eye, target, floor_rgb, wall_rgb, wall_y: float, far_m: float = 8.0):
        self.camera = camera
        self.eye = np.asarray(eye, dtype=np.float64)
        self.R = look_at(eye, target)
        H, W = camera.height, camera.width
        cx, cy = W / 2.0, H / 2.0
        u, v = np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5)
        self.rays = np.stack(
            [(u - cx) / camera.fx, (v - cy) / camera.fy, np.ones_like(u)], axis=-1
        )  # camera frame, z = 1
        world = self.rays @ self.R  # ray directions in the world frame (z_cam = 1 along each)
        t_floor = np.where(world[..., 2] < 0, -self.eye[2] / np.minimum(world[..., 2], -1e-12), np.inf)
        t_wall = np.where(world[..., 1] > 0, (wall_y - self.eye[1]) / np.maximum(world[..., 1], 1e-12), np.inf)
        on_wall = t_wall < t_floor
        self.background_z = np.minimum(np.minimum(t_floor, t_wall), far_m).astype(np.float32)
        self.background_rgb = np.where(
            on_wall[..., None], np.asarray(wall_rgb) * 255.0, np.asarray(floor_rgb) * 255.0
        ).astype(np.float32)

    def project(self, xyz: np.ndarray) -> np.ndarray:
        """World points (N, 3) to camera coordinates (N, 3), z along the optical axis."""
        return (xyz - self.eye) @ self.R.T

    def render(
        self,
        garment_xyz: np.ndarray,
        garment_faces: np.ndarray,
        garment_rgb,
        arm_xyz: np.ndarray,
        arm_faces: np.ndarray,
        arm_rgb,
    ) -> Frame:
        cam = self.camera
        H, W = cam.height, cam.width
        verts = np.concatenate([garment_xyz, arm_xyz])
        faces = np.concatenate([garment_faces, arm_faces + len(garment_xyz)])
        from_garment = np.r_[np.ones(len(garment_faces), bool), np.zeros(len(arm_faces), bool)]
        pc = self.project(verts)
        zc = pc[:, 2]
        in_front = (zc[faces] > cam.near_plane_m).all(1)
        faces, from_garment = faces[in_front], from_garment[in_front]
        pix = np.zeros((len(pc), 2))  # a vertex at or behind the near plane is in no face drawn: left at 0
        ahead = zc > cam.near_plane_m
        pix[ahead, 0] = pc[ahead, 0] / zc[ahead] * cam.fx + W / 2.0
        pix[ahead, 1] = pc[ahead, 1] / zc[ahead] * cam.fy + H / 2.0
        fixed = np.round(pix * (1 << SUBPIXEL_BITS) - 0.5 * (1 << SUBPIXEL_BITS)).astype(np.int32)
        order = np.argsort(-zc[faces].mean(1), kind="stable")  # far to near
        ids = np.full((H, W), -1, dtype=np.int32)
        lo = fixed[faces].min(1)
        hi = fixed[faces].max(1)
        limit = np.array([W << SUBPIXEL_BITS, H << SUBPIXEL_BITS])
        visible = (hi >= 0).all(1) & (lo < limit).all(1)
        tri = fixed[faces]
        for k in order[visible[order]]:
            cv2.fillConvexPoly(ids, tri[k], int(k), lineType=cv2.LINE_8, shift=SUBPIXEL_BITS)
        # depth: the ray through each pixel meets the plane of the triangle drawn there
        a, b, c = pc[faces[:, 0]], pc[faces[:, 1]], pc[faces[:, 2]]
        normal = np.cross(b - a, c - a)
        offset = np.einsum("ij,ij->i", normal, a)
        zmin, zmax = zc[faces].min(1), zc[faces].max(1)
        hit = ids >= 0
        k = ids[hit]
        denom = np.einsum("ij,ij->i", self.rays[hit], normal[k])
        z_plane = np.where(np.abs(denom) > 1e-12, offset[k] / np.where(np.abs(denom) > 1e-12, denom, 1.0), zmin[k])
        z = self.background_z.copy()
        z[hit] = np.clip(z_plane, zmin[k], zmax[k])
        garment = np.zeros((H, W), dtype=bool)
        arm = np.zeros((H, W), dtype=bool)
        is_garment = from_garment[k]
        garment[hit] = is_garment
        arm[hit] = ~is_garment
        rgb = self.background_rgb.copy()
        rgb[garment] = np.asarray(garment_rgb) * 255.0
        rgb[arm] = np.asarray(arm_rgb) * 255.0
        return Frame(np.clip(np.round(rgb), 0, 255).astype(np.uint8), z, garment, arm)
