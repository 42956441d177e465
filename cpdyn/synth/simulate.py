"""One grasp-lift-drop of one garment: cloth dynamics in air (``cloth``) seen by an RGB-D camera (``render``).

The garment lies on a green floor in front of a green wall. A green-sleeved arm comes
down, grasps the cloth at a random point (the nodes within ``pinch_radius_m`` follow the
gripper), lifts it by about 50 cm at arm speed, holds, lets go and pulls away; the
garment falls through the air and settles. Every frame is rendered to RGB, Xtion-like
depth and the garment's ground-truth mask.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cpdyn.errors import ParamError
from cpdyn.synth.camera import XtionCamera
from cpdyn.synth.cloth import AirModel, ClothModel, ClothSolver, LayerContact
from cpdyn.synth.garments import GarmentSpec, mesh_pattern
from cpdyn.synth.render import SceneRenderer, cylinder_mesh

FLOOR_RGB = (0.16, 0.55, 0.22)
WALL_RGB = (0.20, 0.60, 0.26)
SLEEVE_RGB = (0.12, 0.62, 0.24)
WALL_Y_M = 1.55  # the wall's front face


@dataclass(frozen=True)
class DropConfig:
    frames: int = 200
    fps: float = 30.0
    physics_hz: float = 120.0  # implicit steps; frames are sampled from them
    solver_iterations: int = 10
    mesh_spacing_m: float = 0.02
    pinch_radius_m: float = 0.025
    lift_height_m: tuple[float, float] = (0.42, 0.58)
    lift_speed_m_s: tuple[float, float] = (0.35, 0.55)
    hold_s: tuple[float, float] = (0.2, 0.6)
    approach_s: tuple[float, float] = (0.25, 0.5)
    fold_probability: float = 0.6
    settle_s: float = 0.3
    compression: float = (
        0.5  # share of in-plane compression the cloth resists (1: like tension; 0: none, collapses to rope)
    )
    grasp: str = "random"  # random: any node; top: the middle of the pattern's top edge (waist, collar), for previews
    layer_contact: bool = True  # layers of cloth collide (False: the sheet passes through itself, as before)
    air: AirModel = AirModel()
    camera_eye: tuple[float, float, float] = (0.0, -0.75, 1.35)
    camera_target: tuple[float, float, float] = (0.0, 0.5, 0.15)

    def __post_init__(self):
        if not (
            self.frames >= 1
            and self.fps > 0
            and self.physics_hz > 0
            and self.solver_iterations >= 1
            and self.mesh_spacing_m > 0
        ):
            raise ParamError(
                f"drop config: frames >= 1, fps > 0, physics_hz > 0, solver_iterations >= 1 and mesh_spacing_m > 0 "
                f"are required, got {self}"
            )
        if self.grasp not in ("random", "top"):
            raise ParamError(f"drop config: grasp must be 'random' or 'top', got {self.grasp!r}")
        if isinstance(self.air, dict):  # rebuilt from session.json
            object.__setattr__(self, "air", AirModel(**self.air))


@dataclass
class DropRecording:
    rgb: np.ndarray  # [T, H, W, 3] uint8, RGB order
    depth_mm: np.ndarray  # [T, H, W] uint16
    mask: np.ndarray  # [T, H, W] bool, garment ground truth
    grasped: np.ndarray  # [T] bool
    phase: list[str]  # approach | lift | hold | fall
    centroid_height_m: np.ndarray  # [T]
    top_height_m: np.ndarray  # [T] the 95th percentile of the nodes' heights: how high the cloth stands
    grasp_node: int
    lift_height_m: float


def _rest_configuration(
    xy: np.ndarray, rng: np.random.Generator, fold_probability: float, thickness_m: float, layer_contact: bool
) -> tuple[np.ndarray, np.ndarray]:
    """A random rest pose: the flat pattern rotated, shifted and maybe folded over a line.

    Returns the nodes' positions and their floor heights: a layer's middle lies half its thickness above
    the floor, and a folded flap starts a thickness and a half above the floor, on the layer below it.
    Without layer contact the flap's own floor holds it there.
    """
    xy = xy - xy.mean(0)
    layer = np.zeros(len(xy))
    if rng.random() < fold_probability:
        # fold the part beyond a random line through the garment back over it
        angle = rng.uniform(0, 2 * math.pi)
        normal = np.array([math.cos(angle), math.sin(angle)])
        proj = xy @ normal
        offset = rng.uniform(0.15, 0.45) * proj.max()
        beyond = proj > offset
        xy = xy.copy()
        xy[beyond] -= 2.0 * (proj[beyond] - offset)[:, None] * normal
        layer[beyond] = 1.0
    yaw = rng.uniform(-math.pi, math.pi)
    rot = np.array([[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]])
    xy = xy @ rot.T + np.array([rng.uniform(-0.1, 0.1), rng.uniform(0.35, 0.55)])
    height = thickness_m * (0.5 + 1.0 * layer)
    floor = np.full(len(xy), 0.5 * thickness_m) if layer_contact else height
    return np.c_[xy, height], floor


def _arm_timeline(cfg: DropConfig, rng: np.random.Generator) -> tuple[float, float, float, float]:
    """When the arm grasps and releases (s), how high it lifts (m) and how fast (m/s)."""
    t_grasp = rng.uniform(*cfg.approach_s)
    lift = rng.uniform(*cfg.lift_height_m)
    speed = rng.uniform(*cfg.lift_speed_m_s)
    t_release = t_grasp + lift / speed + rng.uniform(*cfg.hold_s)
    return t_grasp, t_release, lift, speed


def _cloth_on_the_floor(spec: GarmentSpec, cfg: DropConfig, rng: np.random.Generator):
    """The garment's mesh laid on the floor (flat or folded) and settled: (pattern xy, model, solver, substeps)."""
    xy, faces = mesh_pattern(spec.polygons(), cfg.mesh_spacing_m)
    thickness = spec.thickness_mm * spec.layers / 1000.0
    rest, floor = _rest_configuration(xy, rng, cfg.fold_probability, thickness, cfg.layer_contact)
    model = ClothModel.from_pattern(
        xy,
        faces,
        cfg.mesh_spacing_m,
        spec.grams() / 1000.0,
        tensile_stiffness_n_m=spec.tensile_stiffness_n_m * spec.layers,
        bending_rigidity_n_m=spec.bending_rigidity_un_m * 1e-6 * spec.layers,
        damping_per_s=spec.damping_per_s,
        friction=spec.friction,
    )
    substeps = max(1, round(cfg.physics_hz / cfg.fps))
    solver = ClothSolver(
        model,
        rest,
        1.0 / (cfg.fps * substeps),
        cfg.air,
        cfg.solver_iterations,
        floor_height=floor,
        wall_y=WALL_Y_M,
        compression=cfg.compression,
        layers=LayerContact(thickness, spec.friction, 2.5 * cfg.mesh_spacing_m) if cfg.layer_contact else None,
    )
    for _ in range(int(round(cfg.settle_s * cfg.fps * substeps))):
        solver.step()
    return xy, model, solver, substeps


def _grasp(xy: np.ndarray, pos: np.ndarray, cfg: DropConfig, rng: np.random.Generator):
    """The grasped node (a random one, or the pattern's top edge nearest the middle), its position, the nodes
    the gripper pinches around it and their offsets from it."""
    grasp_node = int(rng.integers(len(pos)))
    if cfg.grasp == "top":  # the pattern's top edge (y = 0 at the neck or waist), nearest the middle
        grasp_node = int(np.argmin(np.abs(xy[:, 0]) + 10.0 * (xy[:, 1].max() - xy[:, 1])))
    grasp_xyz = pos[grasp_node].copy()
    pinch = np.flatnonzero(
        np.linalg.norm(pos - grasp_xyz, axis=1) <= max(cfg.pinch_radius_m, cfg.mesh_spacing_m * 1.01)
    )
    return grasp_node, grasp_xyz, pinch, pos[pinch] - grasp_xyz


def _arm_height(t: float, grasp_z: float, timeline: tuple[float, float, float, float]) -> tuple[float, str]:
    """The gripper's height at time ``t`` and the phase of the drop: approach from above, lift, hold, and
    after the release the arm pulling away (``timeline``: grasp time, release time, lift, lift speed)."""
    t_grasp, t_release, lift, speed = timeline
    if t < t_grasp:
        return grasp_z + 0.3 * (1 - t / t_grasp), "approach"
    if t < t_release:
        return grasp_z + speed * min(t - t_grasp, lift / speed), "lift" if t < t_grasp + lift / speed else "hold"
    return grasp_z + lift + 1.2 * (t - t_release), "fall"


def simulate_drop(
    spec: GarmentSpec, camera: XtionCamera, cfg: DropConfig, seed_seq: np.random.SeedSequence
) -> DropRecording:
    rng = np.random.default_rng(seed_seq)
    xy, model, solver, substeps = _cloth_on_the_floor(spec, cfg, rng)
    renderer = SceneRenderer(
        camera, cfg.camera_eye, cfg.camera_target, FLOOR_RGB, WALL_RGB, WALL_Y_M, far_m=camera.far_plane_m
    )
    grasp_node, grasp_xyz, pinch, pinch_offsets = _grasp(xy, solver.x, cfg, rng)

    # the sleeve: a green cylinder from the gripper tip up and to the side
    tilt = rng.uniform(0.2, 0.5) * (1 if rng.random() < 0.5 else -1)
    sleeve_axis = np.array([math.sin(tilt), 0.0, math.cos(tilt)])
    sleeve_verts, sleeve_faces = cylinder_mesh(np.zeros(3), sleeve_axis, 0.045, 0.8)
    sleeve_verts = sleeve_verts + sleeve_axis * 0.01

    t_grasp, t_release, lift, speed = _arm_timeline(cfg, rng)
    dt = 1.0 / cfg.fps
    sub_dt = dt / substeps

    T, H, W = cfg.frames, camera.height, camera.width
    rgb_out = np.empty((T, H, W, 3), np.uint8)
    depth_out = np.empty((T, H, W), np.uint16)
    mask_out = np.empty((T, H, W), bool)
    grasped = np.zeros(T, bool)
    phases: list[str] = []
    heights = np.empty(T)
    tops = np.empty(T)
    holding = False
    for f in range(T):
        for s in range(substeps):
            z, phase = _arm_height(f * dt + (s + 1) * sub_dt, grasp_xyz[2], (t_grasp, t_release, lift, speed))
            gripper = np.array([grasp_xyz[0], grasp_xyz[1], z])
            if phase in ("lift", "hold"):
                if not holding:
                    solver.pin(pinch)
                    holding = True
                solver.step(gripper + pinch_offsets)
            else:
                if holding:
                    solver.pin(None)
                    holding = False
                solver.step()
        frame = renderer.render(
            solver.x, model.faces, spec.colour_rgb, gripper + sleeve_verts, sleeve_faces, SLEEVE_RGB
        )
        rgb_out[f] = camera.shade_rgb(frame.rgb, frame.z_m, frame.garment | frame.arm, rng)
        depth_out[f] = camera.sense_depth(frame.z_m, rng)
        mask_out[f] = frame.garment
        grasped[f] = holding
        phases.append(phase)
        heights[f] = solver.centroid()[2]
        tops[f] = np.percentile(solver.x[:, 2], 95)
    return DropRecording(rgb_out, depth_out, mask_out, grasped, phases, heights, tops, grasp_node, lift)
