"""Cloth dynamics for the capture generator: a mass-spring sheet in air, on a floor.

The garment is a triangle mesh on a regular grid (``garments.mesh_pattern``). Its
dynamics are implicit Euler steps solved by the local/global method of Liu et al.
(2013, *Fast simulation of mass-spring systems*, ACM TOG 32(6)): every triangle edge
is a stretch spring, and bending is the quadratic energy of the second differences
along the grid lines, ``k_b |x[i-1] - 2 x[i] + x[i+1]|^2`` (zero for a flat sheet,
invariant to rigid motion), so the system matrix is constant and factorised once per
set of pinned nodes. External forces per step:

* gravity;
* air: per triangle, drag along the relative air velocity and lift across it, from
  the triangle's area, normal and velocity (``aerodynamic_forces``), in still air of
  density 1.2 kg/m^3. This is what makes a light garment fall slower than a heavy
  one of the same shape: gravity scales with the mass, the air force with the area;
* damping of the motion relative to the centre of mass (the fabric's internal friction).

Stretch springs carry tension only (Choi & Ko 2002, *Stable but responsive cloth*): cloth buckles
rather than carrying compression, so a hanging garment folds and a released one collapses instead
of standing on the floor like a column.

Contacts: the floor (z = 0) and the wall (y = ``wall_y``) with Coulomb friction;
grasped nodes move with the gripper. Layers of cloth collide with each other
(``LayerContact``): every node is kept a fabric's thickness away from the triangles of
the sheet that are not its own neighbourhood, on the side it came from, and the
relative sliding of the layers meets Coulomb friction. A node that went through a
triangle during a step is put back on the side it started from, so a fast fall does
not tunnel through a layer thinner than a step's motion. Edges crossing edges are not
detected (a node-against-triangle model, as in Bridson et al. 2002's proximity pass).

Why a solver of our own: PyBullet's deformable world ignores per-node external forces
(``applyExternalForce`` on a soft-body node leaves its motion unchanged; its legacy
soft-body world applies them but ignores the stiffness parameters), and Newton 1.8 on
Warp's CPU backend took 32 ms per VBD step and 88 ms per semi-implicit step for a
1075-node cloth on this CPU, 10x more than this solver (``docs/physics.md``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu
from scipy.spatial import cKDTree

AIR_DENSITY_KG_M3 = 1.2
GRAVITY_M_S2 = 9.81


@dataclass(frozen=True)
class AirModel:
    """Per-triangle aerodynamics of a thin plate in still air.

    Force on a triangle of area A moving at v, at angle of attack alpha (between v and the plate):
    drag = 1/2 rho A |v|^2 (drag_coefficient sin^2 alpha + friction_coefficient) against v, and
    lift = 1/2 rho A |v|^2 lift_coefficient |sin alpha| cos alpha across v, away from the side the
    plate moves into. With drag = lift = 1.17 this is a flat plate's normal pressure force
    C_N = 1.17 sin(alpha) (Hoerner 1965, *Fluid-Dynamic Drag*, ch. 3: 1.17 for a plate normal to the
    flow), the model behind cloth simulators' per-triangle drag and lift (e.g. Keckeisen et al. 2004).
    """

    density_kg_m3: float = AIR_DENSITY_KG_M3
    drag_coefficient: float = 1.17
    lift_coefficient: float = 1.17
    friction_coefficient: float = 0.02  # skin friction of a rough textile, tangential

    def __post_init__(self):
        for name in ("density_kg_m3", "drag_coefficient", "lift_coefficient", "friction_coefficient"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"air model: {name} must be >= 0, got {getattr(self, name)}")


def aerodynamic_forces(x: np.ndarray, v: np.ndarray, faces: np.ndarray, air: AirModel) -> np.ndarray:
    """Air force on every node (N, 3), newtons: each triangle's drag and lift shared by its 3 nodes."""
    a, b, c = x[faces[:, 0]], x[faces[:, 1]], x[faces[:, 2]]
    cross = np.cross(b - a, c - a)
    twice_area = np.linalg.norm(cross, axis=1)
    area = 0.5 * twice_area
    n = cross / np.maximum(twice_area, 1e-12)[:, None]
    vel = (v[faces[:, 0]] + v[faces[:, 1]] + v[faces[:, 2]]) / 3.0  # the air is still: relative velocity = velocity
    speed = np.linalg.norm(vel, axis=1)
    vhat = vel / np.maximum(speed, 1e-9)[:, None]
    sin_a = np.einsum("ij,ij->i", vhat, n)  # signed: which side of the plate moves into the air
    q = 0.5 * air.density_kg_m3 * area * speed**2  # dynamic pressure x area
    drag = -(q * (air.drag_coefficient * sin_a**2 + air.friction_coefficient))[:, None] * vhat
    # the normal pressure force points against the side moving into the air; its part across v is lift
    push = -np.sign(sin_a)[:, None] * n
    lift = (q * air.lift_coefficient * np.abs(sin_a))[:, None] * (push + np.abs(sin_a)[:, None] * vhat)
    per_face = (drag + lift) / 3.0
    out = np.zeros_like(x)
    for k in range(3):
        for d in range(3):
            out[:, d] += np.bincount(faces[:, k], weights=per_face[:, d], minlength=len(x))
    return out


@dataclass(frozen=True)
class LayerContact:
    """Cloth-cloth contact: a node stays ``thickness_m`` from any triangle outside its neighbourhood.

    ``thickness_m`` is the sheet's thickness (all its layers); ``friction`` the Coulomb coefficient
    between layers; ``neighbourhood_m`` the distance on the flat pattern within which a node and a
    triangle are the same piece of cloth and never collide (a sheet cannot fold that sharply).
    """

    thickness_m: float
    friction: float
    neighbourhood_m: float

    def __post_init__(self):
        if not (self.thickness_m > 0 and self.friction >= 0 and self.neighbourhood_m > 0):
            raise ValueError(
                f"layer contact: thickness_m > 0, friction >= 0 and neighbourhood_m > 0 are required, got {self}"
            )


def _rows(x: np.ndarray, index: np.ndarray) -> np.ndarray:
    """``x[index]`` for a row index: ``np.take`` gathers rows about 4x faster than fancy indexing."""
    return np.take(x, index, axis=0)


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise dot products of (K, 3) arrays: einsum is about 3x faster than ``(a * b).sum(1)``."""
    return np.einsum("ij,ij->i", a, b)


def _shares(p: np.ndarray, faces: np.ndarray, bary: np.ndarray, inv_mass: np.ndarray):
    """How node ``p`` and the nodes of the triangle ``faces`` it touches share a contact's correction: the
    barycentric weights clipped to the triangle, the inverse masses and the contact's effective inverse mass.

    The effective inverse mass is at least each node's own share (``w_p``, ``b_i w_i``), so that no node moves
    further than the contact's violation: with the node and all but one corner pinned (a grasp), the plain
    ``w_p + sum b_i^2 w_i`` would move that corner by the violation / ``b_i``, metres for a small ``b_i``."""
    b = np.clip(bary, 0.0, 1.0)
    b /= b.sum(1, keepdims=True)
    w_p, w_t = inv_mass[p], inv_mass[faces]
    denom = np.maximum(w_p + (b**2 * w_t).sum(1), np.maximum(w_p, (b * w_t).max(1)))
    return b, w_p, w_t, denom


def _spread(target: np.ndarray, p: np.ndarray, faces: np.ndarray, delta_p: np.ndarray, delta_t: np.ndarray):
    """Add each contact's change of its node (K, 3) and of its triangle's nodes (K, 3, 3) to ``target`` in
    place, a node in several contacts getting the mean of its changes."""
    index = np.r_[p, faces.ravel()]
    count = np.bincount(index, minlength=len(target))
    target += _scatter(index, np.r_[delta_p, delta_t.reshape(-1, 3)], len(target)) / np.maximum(count, 1)[:, None]


def _scatter(index: np.ndarray, values: np.ndarray, n: int) -> np.ndarray:
    """Sum (K, 3) ``values`` into (n, 3) rows at ``index``."""
    return np.stack([np.bincount(index, weights=values[:, d], minlength=n) for d in range(3)], axis=1)


class LayerCollisions:
    """Node-against-triangle contact between layers of one sheet (``LayerContact``), resolved after each solve.

    Candidate pairs come from ``scipy.spatial.cKDTree`` on the triangles' centroids and the nodes each step;
    pairs closer than ``neighbourhood_m`` on the flat pattern are never candidates.
    """

    SLIVER_AREA = 0.2  # a triangle below this fraction of its pattern area is skipped as a contact surface

    def __init__(self, model: ClothModel, contact: LayerContact, passes: int = 4):
        self.contact, self.passes = contact, int(passes)
        self.faces = model.faces
        self.inv_mass = 1.0 / model.mass
        self._rest_centroid = model.rest_xy[model.faces].mean(axis=1)
        self._rest_xy = model.rest_xy
        e0, e1 = (model.rest_xy[model.faces[:, k]] - model.rest_xy[model.faces[:, 0]] for k in (1, 2))
        # the squared doubled area of each triangle on the flat pattern: a triangle crushed to under a fifth of it
        # (a sliver at a fold) has no reliable normal and is no contact surface
        self._min_gram = (self.SLIVER_AREA * (e0[:, 0] * e1[:, 1] - e0[:, 1] * e1[:, 0])) ** 2
        self.last_contacts = 0  # pairs in contact after the last step, for tests and diagnostics

    def _candidates(self, x_old: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(triangle, node) pairs that can touch in this step: the node within the triangle's radius, a
        thickness and the step's largest motion of its centroid, listed anew every step. (A Verlet list with
        a 5 mm skin was measured on a shirt's drop: the nodes moved by more than a quarter
        skin in 95 % of the steps, so it was listed again nearly every step and its skin only added pairs.)"""
        tri = x[self.faces]
        centroid = tri.mean(axis=1)
        radius = float(np.sqrt(((tri - centroid[:, None]) ** 2).sum(2).max()))
        motion = float(np.sqrt(((x - x_old) ** 2).sum(1).max(initial=0.0)))
        reach = radius + self.contact.thickness_m + motion
        pairs = cKDTree(centroid).sparse_distance_matrix(cKDTree(x), reach, output_type="ndarray")
        t, p = pairs["i"].astype(np.int64), pairs["j"].astype(np.int64)
        apart = _rows(self._rest_xy, p) - _rows(self._rest_centroid, t)
        far = _dot(apart, apart) > self.contact.neighbourhood_m**2
        t, p = t[far], p[far]
        mine = ~(_rows(self.faces, t) == p[:, None]).any(axis=1)
        return t[mine], p[mine]

    @staticmethod
    def _frames(x: np.ndarray, faces: np.ndarray):
        """Per triangle: its first vertex, unit normal, two edges and their Gram matrix's entries and inverse
        determinant, from which any node's plane distance and barycentric coordinates follow by dot products."""
        a = _rows(x, faces[:, 0])
        e0, e1 = _rows(x, faces[:, 1]) - a, _rows(x, faces[:, 2]) - a
        n = np.cross(e0, e1)
        n /= np.maximum(np.sqrt(_dot(n, n)), 1e-12)[:, None]
        d00, d01, d11 = _dot(e0, e0), _dot(e0, e1), _dot(e1, e1)
        return a, n, e0, e1, d00, d01, d11, 1.0 / np.maximum(d00 * d11 - d01 * d01, 1e-18)

    @staticmethod
    def _pair_geometry(frames, t: np.ndarray, xp: np.ndarray, dist: np.ndarray | None = None):
        """Normals, signed distances and barycentric coordinates of the points ``xp`` (K, 3) against the
        triangles ``t`` of ``frames``; ``dist``, when already known, is not computed again."""
        a, n, e0, e1, d00, d01, d11, inv = frames
        q = xp - _rows(a, t)
        nt = _rows(n, t)
        if dist is None:
            dist = _dot(q, nt)
        d20, d21 = _dot(q, _rows(e0, t)), _dot(q, _rows(e1, t))  # the in-plane part of q: n is normal to both edges
        d00, d01, d11, inv = np.take(d00, t), np.take(d01, t), np.take(d11, t), np.take(inv, t)
        w1 = (d11 * d20 - d01 * d21) * inv
        w2 = (d00 * d21 - d01 * d20) * inv
        return nt, dist, np.stack([1.0 - w1 - w2, w1, w2], axis=1)

    @classmethod
    def _geometry(cls, x: np.ndarray, faces: np.ndarray, p: np.ndarray):
        """Unit normals, signed distances and barycentric coordinates of nodes ``p`` against ``faces`` (K, 3)."""
        return cls._pair_geometry(cls._frames(x, faces), np.arange(len(faces)), _rows(x, p))

    def resolve(self, x_old: np.ndarray, x: np.ndarray, v: np.ndarray, inv_mass: np.ndarray, constrain) -> None:
        """Push nodes out of the layers they touch or went through, then stop their approach; in place.

        ``x_old``: positions at the start of the step; ``inv_mass``: 0 for pinned nodes; ``constrain()``:
        the floor's and wall's contacts, applied after every pass so that a layer pushed into the floor
        comes back and the layer above it gets pushed up instead.
        """
        t, p = self._candidates(x_old, x)
        self.last_contacts = 0
        h = self.contact.thickness_m
        # this step's pairs, cheapest test first: the node near the triangle's plane now, then over the triangle,
        # then on the side it came from closer than two thicknesses (or through it)
        moved = x - x_old
        step = np.sqrt(_dot(moved, moved))
        tri_step = np.take(step, self.faces).max(axis=1)
        reach = 2.0 * h + 1.5 * (np.take(step, p) + np.take(tri_step, t))
        frames = self._frames(x, self.faces)
        a, n = frames[0], frames[1]
        sound = frames[4] * frames[6] - frames[5] ** 2 >= self._min_gram  # not a sliver
        xp = _rows(x, p)
        dist = _dot(xp - _rows(a, t), _rows(n, t))
        slab = (np.abs(dist) < reach) & np.take(sound, t)
        t, p, xp, dist, reach = t[slab], p[slab], xp[slab], dist[slab], reach[slab]
        _, _, bary = self._pair_geometry(frames, t, xp, dist)
        over = (bary >= -0.02).all(axis=1)
        t, p, dist, reach = t[over], p[over], dist[over], reach[over]
        _, d_old, _ = self._pair_geometry(self._frames(x_old, self.faces), t, _rows(x_old, p))
        side = np.where(d_old >= 0, 1.0, -1.0)
        near = side * dist < 2.0 * h
        faces, p, side, reach = _rows(self.faces, t[near]), p[near], side[near], reach[near]
        if not len(p):
            return
        for _ in range(self.passes):
            n, dist, bary = self._geometry(x, faces, p)
            inside = (bary >= -0.02).all(axis=1)
            # within the slab it was found in: a triangle turned by the last pass does not fling a node across it
            touching = inside & (side * dist < h) & (side * dist > -reach)
            if not touching.any():
                break
            k, nk = np.flatnonzero(touching), n[touching]
            bk, w_p, w_t, denom = _shares(p[k], faces[k], bary[touching], inv_mass)
            ok = denom > 0
            lam = np.where(ok, (side[k] * h - dist[k]) / np.where(ok, denom, 1.0), 0.0)
            moves_p = (w_p * lam)[:, None] * nk
            moves_t = -(w_t * bk * lam[:, None])[:, :, None] * nk[:, None, :]
            _spread(x, p[k], faces[k], moves_p, moves_t)
            constrain()
        n, dist, bary = self._geometry(x, faces, p)
        touching = (bary >= -0.02).all(axis=1) & (side * dist < h * 1.01) & (side * dist > -reach)
        self.last_contacts = int(touching.sum())
        if touching.any():
            self._stop_and_rub(
                v, faces[touching], p[touching], n[touching] * side[touching, None], bary[touching], inv_mass
            )

    def _stop_and_rub(self, v, faces, p, n, bary, inv_mass) -> None:
        """Remove the approaching relative velocity of each contact and apply Coulomb friction to its sliding."""
        b, w_p, w_t, denom = _shares(p, faces, bary, inv_mass)
        ok = denom > 0
        v_rel = v[p] - np.einsum("kj,kjd->kd", b, v[faces])
        vn = np.einsum("kd,kd->k", v_rel, n)  # > 0: moving apart
        approach = np.maximum(-vn, 0.0)
        vt = v_rel - vn[:, None] * n
        speed = np.linalg.norm(vt, axis=1)
        slow = np.minimum(speed, self.contact.friction * approach)  # Coulomb: sliding slowed by mu |dv_n|
        impulse = approach[:, None] * n - (slow / np.maximum(speed, 1e-12))[:, None] * vt
        impulse *= np.where(ok, 1.0 / np.where(ok, denom, 1.0), 0.0)[:, None]
        _spread(v, p, faces, w_p[:, None] * impulse, -(w_t * b)[:, :, None] * impulse[:, None, :])


def _edges(faces: np.ndarray) -> np.ndarray:
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    return np.unique(np.sort(e, axis=1), axis=0)


def _bending_triples(grid_ij: np.ndarray) -> np.ndarray:
    """(i-1, i, i+1) node triples along the grid's rows and columns, where all three nodes exist."""
    index = {(int(i), int(j)): k for k, (i, j) in enumerate(grid_ij)}
    triples = []
    for k, (i, j) in enumerate(grid_ij):
        for di, dj in ((1, 0), (0, 1)):
            lo, hi = index.get((int(i) - di, int(j) - dj)), index.get((int(i) + di, int(j) + dj))
            if lo is not None and hi is not None:
                triples.append((lo, k, hi))
    return np.array(triples, dtype=np.int64).reshape(-1, 3)


@dataclass
class ClothModel:
    """A garment's mesh with its masses and stiffness, ready to simulate."""

    rest_xy: np.ndarray  # (N, 2) flat pattern, metres
    faces: np.ndarray  # (M, 3)
    mass: np.ndarray  # (N,) kg
    edges: np.ndarray  # (E, 2)
    rest_length: np.ndarray  # (E,)
    spring_stiffness: np.ndarray  # (E,) N/m
    bending: np.ndarray  # (B, 3) node triples
    bending_stiffness: float  # N/m on the second difference
    damping_per_s: float
    friction: float

    @classmethod
    def from_pattern(
        cls,
        xy: np.ndarray,
        faces: np.ndarray,
        spacing: float,
        total_mass_kg: float,
        tensile_stiffness_n_m: float,
        bending_rigidity_n_m: float,
        damping_per_s: float,
        friction: float,
    ) -> ClothModel:
        """Masses from the triangle areas (scaled to ``total_mass_kg``); stiffness from the fabric's measurements.

        ``tensile_stiffness_n_m`` is the fabric's tensile stiffness per unit width (force per width per unit
        strain, N/m): a grid of springs along the edges carries it with each edge spring at that stiffness.
        ``bending_rigidity_n_m`` is the bending rigidity B (N m^2 per metre of width): a strip of width ``spacing``
        bent at curvature kappa stores B spacing^2 kappa^2 / 2 per node, and kappa = |x[i-1] - 2x[i] + x[i+1]| /
        spacing^2, so the second-difference stiffness is B / spacing^2.
        """
        tri_area = 0.5 * np.linalg.norm(
            np.cross(
                np.c_[xy[faces[:, 1]] - xy[faces[:, 0]], np.zeros(len(faces))],
                np.c_[xy[faces[:, 2]] - xy[faces[:, 0]], np.zeros(len(faces))],
            ),
            axis=1,
        )
        node_area = np.zeros(len(xy))
        for k in range(3):
            node_area += np.bincount(faces[:, k], weights=tri_area / 3.0, minlength=len(xy))
        mass = node_area / node_area.sum() * total_mass_kg
        edges = _edges(faces)
        rest = np.linalg.norm(xy[edges[:, 0]] - xy[edges[:, 1]], axis=1)
        grid_ij = np.round((xy - xy.min(0)) / spacing).astype(np.int64)
        return cls(
            xy,
            faces,
            mass,
            edges,
            rest,
            np.full(len(edges), float(tensile_stiffness_n_m)),
            _bending_triples(grid_ij),
            float(bending_rigidity_n_m) / spacing**2,
            float(damping_per_s),
            float(friction),
        )

    @property
    def n(self) -> int:
        return len(self.mass)


class ClothSolver:
    """Implicit Euler steps of a ``ClothModel`` by local/global iterations (Liu et al. 2013).

    ``pin(nodes)`` fixes nodes to positions the caller sets each step (a grasp); the system matrix is
    factorised again only when the pinned set changes.
    """

    def __init__(
        self,
        model: ClothModel,
        x: np.ndarray,
        dt: float,
        air: AirModel,
        iterations: int = 10,
        floor_height: np.ndarray | float = 0.003,
        wall_y: float | None = None,
        compression: float = 0.0,
        layers: LayerContact | None = None,
    ):
        """``compression``: the share of a compressed edge's shortening that its spring resists (0: none);
        ``layers``: contact between layers of the sheet (``None``: the sheet passes through itself)."""
        if dt <= 0 or iterations < 1:
            raise ValueError(f"cloth solver: dt must be > 0 and iterations >= 1, got dt={dt}, iterations={iterations}")
        self.model, self.dt, self.air, self.iterations = model, float(dt), air, int(iterations)
        self.compression = float(compression)
        self.x = np.array(x, dtype=np.float64)
        self.v = np.zeros_like(self.x)
        self.floor = np.broadcast_to(np.asarray(floor_height, dtype=np.float64), (model.n,)).copy()
        self.wall_y = wall_y
        self.layers = LayerCollisions(model, layers) if layers is not None else None
        n, e = model.n, len(model.edges)
        rows = np.r_[np.arange(e), np.arange(e)]
        self._J = sp.csr_matrix(
            (np.r_[np.ones(e), -np.ones(e)], (rows, np.r_[model.edges[:, 0], model.edges[:, 1]])), shape=(e, n)
        )
        b = len(model.bending)
        br = np.repeat(np.arange(b), 3)
        D = sp.csr_matrix((np.tile([1.0, -2.0, 1.0], b), (br, model.bending.ravel())), shape=(b, n))
        k = sp.diags(model.spring_stiffness)
        self._stiff = (self._J.T @ k @ self._J + model.bending_stiffness * (D.T @ D)).tocsc()
        self._Jt_k = (self._J.T @ k).tocsr()
        self._mass_dt2 = model.mass / self.dt**2
        self.pinned = np.zeros(n, dtype=bool)
        self._factorise()

    def _factorise(self) -> None:
        A = (self._stiff + sp.diags(self._mass_dt2)).tocsc()
        free = np.flatnonzero(~self.pinned)
        pinned = np.flatnonzero(self.pinned)
        self._free, self._pin_idx = free, pinned
        self._A_fp = A[free][:, pinned] if len(pinned) else None
        self._lu = splu(A[free][:, free].tocsc())

    def pin(self, nodes: np.ndarray | None) -> None:
        """Hold ``nodes`` (indices) where the caller puts them; ``None`` or empty releases every node."""
        mask = np.zeros(self.model.n, dtype=bool)
        if nodes is not None and len(nodes):
            mask[np.asarray(nodes)] = True
        if (mask != self.pinned).any():
            self.pinned = mask
            self._factorise()

    def step(self, pinned_x: np.ndarray | None = None) -> None:
        """Advance by dt. ``pinned_x`` (P, 3): where the pinned nodes are at the end of the step."""
        m, h = self.model, self.dt
        f_ext = aerodynamic_forces(self.x, self.v, m.faces, self.air)
        f_ext[:, 2] -= m.mass * GRAVITY_M_S2
        y = self.x + h * self.v + (h * h / m.mass)[:, None] * f_ext
        x = y.copy()
        if self._pin_idx.size:
            x[self._pin_idx] = pinned_x
        inertia = self._mass_dt2[:, None] * y
        free = self._free
        for _ in range(self.iterations):
            d = self._J @ x  # x_i - x_j per edge
            length = np.maximum(np.linalg.norm(d, axis=1), 1e-12)
            # cloth buckles instead of carrying compression: a compressed edge's target is (nearly) its own length
            target = np.where(
                length >= m.rest_length, m.rest_length, length + self.compression * (m.rest_length - length)
            )
            d *= (target / length)[:, None]
            rhs = inertia + self._Jt_k @ d
            rhs_f = rhs[free]
            if self._A_fp is not None:
                rhs_f = rhs_f - self._A_fp @ x[self._pin_idx]
            x[free] = self._lu.solve(rhs_f)
        v = (x - self.x) / h
        # damping of the motion relative to the garment's centre of mass: internal friction slows its
        # swinging and folding, not its fall (that is the air's work)
        v_mean = (m.mass[:, None] * v).sum(0) / m.mass.sum()
        v = v_mean + (v - v_mean) * np.exp(-m.damping_per_s * h)
        self._contacts(x, v)
        if self.layers is not None:
            inv_mass = np.where(self.pinned, 0.0, self.layers.inv_mass)
            self.layers.resolve(self.x, x, v, inv_mass, lambda: self._contacts(x, v))
        if self._pin_idx.size:
            v[self._pin_idx] = (x[self._pin_idx] - self.x[self._pin_idx]) / h
        self.x, self.v = x, v

    def _contacts(self, x: np.ndarray, v: np.ndarray) -> None:
        """Inelastic contact with the floor (and the wall) with Coulomb friction, applied in place."""
        mu = self.model.friction
        below = x[:, 2] < self.floor
        if below.any():
            x[below, 2] = self.floor[below]
            dvn = np.maximum(-v[below, 2], 0.0)
            v[below, 2] = np.maximum(v[below, 2], 0.0)
            vt = v[below, :2]
            speed = np.linalg.norm(vt, axis=1)
            v[below, :2] = vt * np.clip(1.0 - mu * dvn / np.maximum(speed, 1e-9), 0.0, 1.0)[:, None]
        if self.wall_y is not None:
            beyond = x[:, 1] > self.wall_y
            if beyond.any():
                x[beyond, 1] = self.wall_y
                dvn = np.maximum(v[beyond, 1], 0.0)
                v[beyond, 1] = np.minimum(v[beyond, 1], 0.0)
                vt = v[beyond][:, [0, 2]]
                speed = np.linalg.norm(vt, axis=1)
                v[np.flatnonzero(beyond)[:, None], [0, 2]] = (
                    vt * np.clip(1.0 - mu * dvn / np.maximum(speed, 1e-9), 0.0, 1.0)[:, None]
                )

    def centroid(self) -> np.ndarray:
        return (self.model.mass[:, None] * self.x).sum(0) / self.model.mass.sum()
