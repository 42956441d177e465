"""One grasp-lift-drop of one garment, simulated with PyBullet's soft-body cloth.

The garment lies on a green floor in front of a green wall. A green-sleeved arm
comes down, grasps the cloth at a random point (``createSoftBodyAnchor`` on the
nodes around it), lifts it by about 50 cm at arm speed, holds, lets go and pulls
away; the garment falls and settles. TinyRenderer draws every frame on the CPU
to RGB, a z-buffer (turned into Xtion-like depth) and a segmentation buffer
(the garment's ground-truth mask).
"""
from __future__ import annotations

import math
import os
import tempfile
from dataclasses import dataclass

import numpy as np

from cpdyn.synth.camera import XtionCamera
from cpdyn.synth.garments import GarmentSpec, mesh_pattern, write_obj

FLOOR_RGB = (0.16, 0.55, 0.22)
WALL_RGB = (0.20, 0.60, 0.26)
SLEEVE_RGB = (0.12, 0.62, 0.24)


@dataclass(frozen=True)
class DropConfig:
    frames: int = 200
    fps: float = 30.0
    physics_hz: float = 240.0  # PyBullet's cloth is stable at 1/240 s steps; frames are sampled from them
    mesh_spacing_m: float = 0.04
    lift_height_m: tuple[float, float] = (0.42, 0.58)
    lift_speed_m_s: tuple[float, float] = (0.35, 0.55)
    hold_s: tuple[float, float] = (0.2, 0.6)
    approach_s: tuple[float, float] = (0.25, 0.5)
    fold_probability: float = 0.6
    settle_s: float = 0.3
    camera_eye: tuple[float, float, float] = (0.0, -0.75, 1.35)
    camera_target: tuple[float, float, float] = (0.0, 0.5, 0.15)


@dataclass
class DropRecording:
    rgb: np.ndarray  # [T, H, W, 3] uint8, RGB order
    depth_mm: np.ndarray  # [T, H, W] uint16
    mask: np.ndarray  # [T, H, W] bool, garment ground truth
    grasped: np.ndarray  # [T] bool
    phase: list[str]  # rest | approach | lift | hold | fall
    centroid_height_m: np.ndarray  # [T]
    grasp_node: int
    lift_height_m: float


def _rest_configuration(xy: np.ndarray, rng: np.random.Generator, fold_probability: float) -> np.ndarray:
    """A random rest pose: the flat pattern rotated, shifted and maybe folded over a line."""
    xy = xy - xy.mean(0)
    if rng.random() < fold_probability:
        # fold the part beyond a random line through the garment back over it
        angle = rng.uniform(0, 2 * math.pi)
        normal = np.array([math.cos(angle), math.sin(angle)])
        proj = xy @ normal
        offset = rng.uniform(0.15, 0.45) * proj.max()
        beyond = proj > offset
        z = np.full(len(xy), 0.012)
        xy = xy.copy()
        xy[beyond] -= 2.0 * (proj[beyond] - offset)[:, None] * normal
        z[beyond] = 0.03
    else:
        z = np.full(len(xy), 0.012)
    yaw = rng.uniform(-math.pi, math.pi)
    rot = np.array([[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]])
    xy = xy @ rot.T + np.array([rng.uniform(-0.1, 0.1), rng.uniform(0.35, 0.55)])
    return np.c_[xy, z]


def _arm_timeline(cfg: DropConfig, rng: np.random.Generator) -> tuple[float, float, float, float]:
    """When the arm grasps and releases (s), how high it lifts (m) and how fast (m/s)."""
    t_grasp = rng.uniform(*cfg.approach_s)
    lift = rng.uniform(*cfg.lift_height_m)
    speed = rng.uniform(*cfg.lift_speed_m_s)
    t_release = t_grasp + lift / speed + rng.uniform(*cfg.hold_s)
    return t_grasp, t_release, lift, speed


def simulate_drop(spec: GarmentSpec, camera: XtionCamera, cfg: DropConfig, seed_seq: np.random.SeedSequence) -> DropRecording:
    import pybullet as pb
    import pybullet_data

    rng = np.random.default_rng(seed_seq)
    client = pb.connect(pb.DIRECT)
    try:
        pb.resetSimulation(pb.RESET_USE_DEFORMABLE_WORLD, physicsClientId=client)
        pb.setPhysicsEngineParameter(sparseSdfVoxelSize=0.25, physicsClientId=client)
        pb.setGravity(0, 0, -9.81, physicsClientId=client)
        substeps = max(1, round(cfg.physics_hz / cfg.fps))
        pb.setTimeStep(1.0 / (cfg.fps * substeps), physicsClientId=client)
        pb.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=client)
        floor = pb.loadURDF("plane.urdf", physicsClientId=client)
        pb.changeVisualShape(floor, -1, rgbaColor=[*FLOOR_RGB, 1], textureUniqueId=-1, physicsClientId=client)
        wall_half = [3.0, 0.05, 2.0]
        pb.createMultiBody(
            0,
            pb.createCollisionShape(pb.GEOM_BOX, halfExtents=wall_half, physicsClientId=client),
            pb.createVisualShape(pb.GEOM_BOX, halfExtents=wall_half, rgbaColor=[*WALL_RGB, 1], physicsClientId=client),
            basePosition=[0, 1.6, 2.0],
            physicsClientId=client,
        )
        xy, faces = mesh_pattern(spec.polygons(), cfg.mesh_spacing_m)
        rest = _rest_configuration(xy, rng, cfg.fold_probability)
        with tempfile.TemporaryDirectory(prefix="cpdyn-cloth-") as tmp:
            obj = os.path.join(tmp, f"{spec.garment_id}.obj")
            write_obj(obj, rest, faces)
            cloth = pb.loadSoftBody(
                obj,
                mass=spec.grams() / 1000.0,
                useNeoHookean=0,
                useBendingSprings=1,
                useMassSpring=1,
                springElasticStiffness=spec.elastic_stiffness,
                springDampingStiffness=spec.damping,
                springDampingAllDirections=0,
                springBendingStiffness=spec.bending_stiffness,
                useSelfCollision=0,
                frictionCoeff=spec.friction,
                useFaceContact=1,
                collisionMargin=0.005,
                physicsClientId=client,
            )
        pb.changeVisualShape(cloth, -1, rgbaColor=[*spec.colour_rgb, 1], flags=pb.VISUAL_SHAPE_DOUBLE_SIDED, physicsClientId=client)

        def nodes() -> np.ndarray:
            _, pos = pb.getMeshData(cloth, -1, flags=pb.MESH_DATA_SIMULATION_MESH, physicsClientId=client)
            return np.asarray(pos, dtype=np.float64)

        for _ in range(int(cfg.settle_s * cfg.fps * substeps)):
            pb.stepSimulation(physicsClientId=client)
        pos = nodes()
        grasp_node = int(rng.integers(len(pos)))
        grasp_xyz = pos[grasp_node].copy()
        pinch = np.where(np.linalg.norm(pos - grasp_xyz, axis=1) < cfg.mesh_spacing_m * 1.1)[0]

        # the sleeve: a green cylinder from the gripper tip up and to the side
        tilt = rng.uniform(0.2, 0.5) * (1 if rng.random() < 0.5 else -1)
        sleeve_len = 0.8
        orn = pb.getQuaternionFromEuler([0, tilt, 0])
        arm = pb.createMultiBody(
            0.0,
            -1,
            pb.createVisualShape(
                pb.GEOM_CYLINDER, radius=0.045, length=sleeve_len, rgbaColor=[*SLEEVE_RGB, 1], visualFramePosition=[0, 0, sleeve_len / 2 + 0.01], physicsClientId=client
            ),
            basePosition=(grasp_xyz + [0, 0, 0.3]).tolist(),
            baseOrientation=orn,
            physicsClientId=client,
        )

        t_grasp, t_release, lift, speed = _arm_timeline(cfg, rng)
        dt = 1.0 / cfg.fps
        t_lift_end = t_grasp + lift / speed
        view = pb.computeViewMatrix(cfg.camera_eye, cfg.camera_target, [0, 0, 1])
        proj = pb.computeProjectionMatrixFOV(camera.vertical_fov_deg, camera.width / camera.height, camera.near_plane_m, camera.far_plane_m)

        T, H, W = cfg.frames, camera.height, camera.width
        rgb_out = np.empty((T, H, W, 3), np.uint8)
        depth_out = np.empty((T, H, W), np.uint16)
        mask_out = np.empty((T, H, W), bool)
        grasped = np.zeros(T, bool)
        phases: list[str] = []
        heights = np.empty(T)
        anchors: list[int] = []
        released = False
        sub_dt = dt / substeps
        for f in range(T):
            for s in range(substeps):
                t = f * dt + (s + 1) * sub_dt
                if t < t_grasp:  # approach from above
                    z = grasp_xyz[2] + 0.3 * (1 - t / t_grasp)
                    phase = "approach"
                elif t < t_release:
                    if not anchors and not released:
                        anchors = [pb.createSoftBodyAnchor(cloth, int(k), arm, -1, physicsClientId=client) for k in pinch]
                    z = grasp_xyz[2] + speed * min(t - t_grasp, lift / speed)
                    phase = "lift" if t < t_lift_end else "hold"
                else:
                    if anchors:
                        for a in anchors:
                            pb.removeConstraint(a, physicsClientId=client)
                        anchors, released = [], True
                    z = grasp_xyz[2] + lift + 1.2 * (t - t_release)  # the arm pulls away
                    phase = "fall"
                pb.resetBasePositionAndOrientation(arm, [grasp_xyz[0], grasp_xyz[1], z], orn, physicsClientId=client)
                pb.stepSimulation(physicsClientId=client)
            _, _, rgba, zbuf, seg = pb.getCameraImage(W, H, view, proj, renderer=pb.ER_TINY_RENDERER, shadow=0, physicsClientId=client)
            rgba = np.asarray(rgba, np.uint8).reshape(H, W, 4)
            z_m = camera.depth_buffer_to_metres(np.asarray(zbuf, np.float32).reshape(H, W))
            seg = np.asarray(seg).reshape(H, W)
            mask = seg == cloth
            rgb_out[f] = camera.shade_rgb(rgba[..., :3], z_m, (seg == cloth) | (seg == arm), rng)
            depth_out[f] = camera.sense_depth(z_m, rng)
            mask_out[f] = mask
            grasped[f] = bool(anchors)
            phases.append(phase)
            heights[f] = nodes()[:, 2].mean()
        return DropRecording(rgb_out, depth_out, mask_out, grasped, phases, heights, grasp_node, lift)
    finally:
        pb.disconnect(client)
