"""The capture generator's physics: air drag makes weight change the fall; cloth drapes; user catalogues."""

import dataclasses
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from cpdyn.capture_import.drop_truth import drop_phases, fall_table, half_drop_time
from cpdyn.cli import main
from cpdyn.synth.cloth import (
    AirModel,
    ClothModel,
    ClothSolver,
    LayerCollisions,
    LayerContact,
    _shares,
    aerodynamic_forces,
)
from cpdyn.synth.garments import DEFAULT_CATALOGUE, mesh_pattern, pattern_polygons, read_catalogue
from cpdyn.synth.generate import SynthConfig
from cpdyn.synth.simulate import DropConfig, simulate_drop

SQUARE = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 1.0], [1.0, 1.0, 1.0], [0.0, 1.0, 1.0]])
SQUARE_FACES = np.array([[0, 1, 2], [0, 2, 3]])


def test_air_force_of_a_plate_broadside_edge_on_and_either_side():
    air = AirModel(friction_coefficient=0.0)
    falling = np.tile([0.0, 0.0, -2.0], (4, 1))
    f = aerodynamic_forces(SQUARE, falling, SQUARE_FACES, air).sum(0)
    assert f[2] == pytest.approx(0.5 * 1.2 * 1.0 * 4.0 * 1.17)  # 1/2 rho A v^2 C_d, against the motion
    assert np.allclose(f[:2], 0)
    assert np.allclose(
        aerodynamic_forces(SQUARE, falling, SQUARE_FACES[:, ::-1], air),
        aerodynamic_forces(SQUARE, falling, SQUARE_FACES, air),
    )
    edge_on = np.tile([2.0, 0.0, 0.0], (4, 1))
    assert np.allclose(aerodynamic_forces(SQUARE, edge_on, SQUARE_FACES, air), 0)  # no friction: nothing
    f_rough = aerodynamic_forces(SQUARE, edge_on, SQUARE_FACES, AirModel(friction_coefficient=0.02)).sum(0)
    assert f_rough[0] == pytest.approx(-0.5 * 1.2 * 4.0 * 0.02) and abs(f_rough[2]) < 1e-12
    # at 45 degrees the plate is pushed across the motion too (lift), away from the side it moves into
    oblique = np.tile([1.0, 0.0, -1.0], (4, 1))
    f_ob = aerodynamic_forces(SQUARE, oblique, SQUARE_FACES, air).sum(0)
    assert f_ob[2] > 0 and f_ob[2] > abs(f_ob[0])
    assert np.allclose(aerodynamic_forces(SQUARE, np.zeros((4, 3)), SQUARE_FACES, air), 0)
    with pytest.raises(ValueError):
        AirModel(drag_coefficient=-1)


def _free_fall(gsm: float, air: AirModel, seconds: float = 0.4) -> float:
    """Height a flat 0.4 m towel patch falls in ``seconds`` from 1 m, held horizontal."""
    xy, faces = mesh_pattern(pattern_polygons("towel", 0.5), 0.04)
    model = ClothModel.from_pattern(xy, faces, 0.04, gsm * 0.24 * 0.42 / 1000, 5000, 3e-5, 0.0, 0.5)
    solver = ClothSolver(model, np.c_[xy, np.ones(len(xy))], 1 / 120, air, 5)
    for _ in range(int(seconds * 120)):
        solver.step()
    return 1.0 - solver.centroid()[2]


def test_without_air_the_fall_does_not_depend_on_mass_and_with_air_light_falls_slower():
    still = AirModel(density_kg_m3=0.0)
    assert _free_fall(120, still) == pytest.approx(_free_fall(480, still), rel=1e-6)
    assert _free_fall(120, still) == pytest.approx(
        0.5 * 9.81 * 0.4**2, rel=0.05
    )  # free fall (implicit Euler lags a little)
    assert _free_fall(120, AirModel()) < 0.8 * _free_fall(480, AirModel())


@pytest.mark.parametrize("gsm", [60, 400])
def test_a_flat_patch_reaches_the_flat_plates_terminal_velocity(gsm):
    """Broadside in still air, light and heavy: v_t = sqrt(2 (m/A) g / (rho C_d)), 1 s after the release
    (about 4 time constants v_t / g for the heavy patch; later a free sheet tips edge-on, as a card does)."""
    air = AirModel()
    xy, faces = mesh_pattern(pattern_polygons("towel", 0.5), 0.04)
    area = 0.24 * 0.42
    model = ClothModel.from_pattern(xy, faces, 0.04, gsm * area / 1000, 5000, 3e-5, 0.0, 0.5)
    solver = ClothSolver(model, np.c_[xy, np.full(len(xy), 50.0)], 1 / 120, air, 5)
    heights = []
    for _ in range(120):
        solver.step()
        heights.append(solver.centroid()[2])
    speed = (heights[-13] - heights[-1]) / (12 / 120)  # the last 0.1 s
    terminal = np.sqrt(2 * (gsm / 1000) * 9.81 / (air.density_kg_m3 * air.drag_coefficient))
    assert speed == pytest.approx(terminal, rel=0.05)


def _rect(x0, y0, x1, y1):
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], float)


THICK = 0.003  # m


def _settle(model, x0, contact: bool, seconds: float = 1.5) -> np.ndarray:
    layers = LayerContact(THICK, 0.6, 0.05) if contact else None
    solver = ClothSolver(model, x0, 1 / 120, AirModel(), 10, floor_height=THICK / 2, compression=0.5, layers=layers)
    for _ in range(int(seconds * 120)):
        solver.step()
    return solver.x


def _heights_over(x, faces, nodes) -> np.ndarray:
    """Signed distances (along +z-facing normals) of ``nodes`` above the triangles ``faces`` they lie over."""
    n, dist, bary = LayerCollisions._geometry(x, np.repeat(faces, len(nodes), 0), np.tile(nodes, len(faces)))
    over = (bary >= 0).all(1)
    return (dist * np.sign(n[:, 2]))[over]


@pytest.mark.parametrize("contact", [True, False])
def test_a_sheet_folded_onto_itself_keeps_its_layers_apart(contact):
    """A 60 x 30 cm sheet folded in half, 3 cm between the halves, dropped from 8 cm onto the floor."""
    xy, faces = mesh_pattern([_rect(-0.3, -0.15, 0.3, 0.15)], 0.02)
    model = ClothModel.from_pattern(xy, faces, 0.02, 0.1, 6000.0, 29e-6, 1.0, 0.6)
    x0 = np.c_[xy, np.full(len(xy), 0.08)]
    flap = xy[:, 0] > 1e-9
    x0[flap, 0] = -xy[flap, 0]
    x0[flap, 2] += 0.03
    x = _settle(model, x0, contact)
    upper = np.flatnonzero(xy[:, 0] > 0.04)  # the flap, away from the fold
    lower_faces = faces[(xy[faces][:, :, 0] < -0.04).all(1)]
    gaps = _heights_over(x, lower_faces, upper)
    assert len(gaps) > 0.5 * len(upper)
    if contact:
        assert gaps.min() >= THICK / 2
    else:
        assert gaps.min() < THICK / 10  # without layer contact the halves end up in one plane


@pytest.mark.parametrize("contact", [True, False])
def test_two_sheets_dropped_on_each_other_do_not_interpenetrate(contact):
    """Two 30 cm squares, one sheet apart on the pattern: the upper, turned 30 degrees, lands on the lower."""
    a = _rect(-0.15, -0.15, 0.15, 0.15)
    xy, faces = mesh_pattern([a, a + [1.0, 0.0]], 0.02)
    model = ClothModel.from_pattern(xy, faces, 0.02, 0.06, 6000.0, 29e-6, 1.0, 0.6)
    top = xy[:, 0] > 0.5
    x0 = np.c_[xy, np.full(len(xy), 0.02)]
    c, s_ = np.cos(np.pi / 6), np.sin(np.pi / 6)
    local = xy[top] - [1.0, 0.0]
    x0[top, :2] = local @ np.array([[c, -s_], [s_, c]]).T + [0.05, 0.0]
    x0[top, 2] = 0.12
    x = _settle(model, x0, contact)
    bottom_faces = faces[~top[faces].any(1)]
    gaps = _heights_over(x, bottom_faces, np.flatnonzero(top))
    assert len(gaps) > 0.3 * top.sum()
    if contact:
        assert gaps.min() >= THICK / 2
    else:
        assert gaps.min() < THICK / 10


def test_no_contact_moves_a_node_further_than_its_violation():
    """The effective inverse mass of a contact is at least each node's share, pinned nodes included."""
    rng = np.random.default_rng(3)
    inv_mass = np.r_[0.0, rng.uniform(1.0, 50.0, 9)]  # node 0 pinned
    p = rng.integers(0, 10, 500)
    faces = rng.integers(0, 10, (500, 3))
    faces[:50] = [0, 0, 1]  # two corners pinned, the node free or pinned
    p[:25] = 0
    bary = rng.dirichlet([0.3, 0.3, 0.3], 500)
    bary[:50] = [0.495, 0.495, 0.01]  # the free corner nearly outside the touched point
    b, w_p, w_t, denom = _shares(p, faces, bary, inv_mass)
    move = np.maximum(w_p, (b * w_t).max(1)) / np.where(denom > 0, denom, 1.0)  # per unit of violation
    assert move.max() <= 1.0 + 1e-12
    free = (w_p > 0) & (w_t > 0).all(1)
    plain = w_p + (b**2 * w_t).sum(1)
    assert np.mean(denom[free] == plain[free]) > 0.9  # the bound rarely binds between free nodes


@pytest.mark.parametrize("crushed", [False, True])
def test_a_node_on_a_crushed_triangle_is_no_contact(crushed):
    """A triangle crushed to a sliver (at a fold) has no reliable normal: a node on it is left alone."""
    rest = np.array([[0.0, 0.0], [0.02, 0.0], [0.0, 0.02], [1.0, 0.0], [1.02, 0.0], [1.0, 0.02]])
    model = SimpleNamespace(faces=np.array([[0, 1, 2], [3, 4, 5]]), mass=np.full(6, 0.001), rest_xy=rest)
    layers = LayerCollisions(model, LayerContact(THICK, 0.6, 0.05))
    x = np.c_[rest, np.zeros(6)]
    x[3:, 0] -= 1.0  # the second triangle over the first on the pattern's far side
    x[3:, :2] = [0.01, 0.0002]  # over both the whole and the crushed triangle 0
    x[3:, 2] = [THICK / 2, THICK / 2 + 0.01, THICK / 2 + 0.02]  # node 3 half a thickness above triangle 0
    x[4:, 0] += 0.05  # its own triangle away, so only node 3 can touch
    if crushed:
        x[2] = [0.01, 0.0005, 0.0]  # triangle 0 at 2.5 % of its area
    x_old = x.copy()
    x_old[3, 2] += 0.001
    before = x.copy()
    v = np.zeros_like(x)
    layers.resolve(x_old, x, v, layers.inv_mass, lambda: None)
    if crushed:
        assert layers.last_contacts == 0 and np.array_equal(x, before)
    else:
        _, dist, _ = LayerCollisions._geometry(x, model.faces[:1], np.array([3]))
        assert layers.last_contacts == 1 and dist[0] >= THICK * 0.99  # pushed out to a thickness


def test_a_folded_sheet_grasped_through_both_layers_and_lifted_fast_stays_bounded():
    """The grasp pins the node and corners of touching layers: the free corners must not be flung."""
    xy, faces = mesh_pattern([_rect(-0.3, -0.15, 0.3, 0.15)], 0.02)
    model = ClothModel.from_pattern(xy, faces, 0.02, 0.1, 6000.0, 29e-6, 1.0, 0.6)
    x0 = np.c_[xy, np.full(len(xy), 1.5 * THICK)]
    flap = xy[:, 0] > 1e-9
    x0[flap, 0] = -xy[flap, 0]
    x0[~flap, 2] = THICK / 2
    layers = LayerContact(THICK, 0.6, 0.05)
    solver = ClothSolver(model, x0, 1 / 120, AirModel(), 10, floor_height=THICK / 2, compression=0.5, layers=layers)
    for _ in range(30):
        solver.step()
    grip = solver.x[np.argmin(np.linalg.norm(xy - [0.15, 0.0], axis=1))].copy()  # over the lower layer
    pinch = np.flatnonzero(np.linalg.norm(solver.x - grip, axis=1) <= 0.03)
    assert (~flap[pinch]).any() and flap[pinch].any()  # both layers in the gripper
    offsets = solver.x[pinch] - grip
    solver.pin(pinch)
    speeds = []
    for k in range(60):  # 0.5 s up at 2 m/s
        solver.step(grip + [0.0, 0.0, 2.0 * (k + 1) / 120] + offsets)
        speeds.append(np.linalg.norm(solver.v, axis=1).max())
    assert np.isfinite(solver.x).all() and max(speeds) < 10.0


def _catalogue(tmp_path, name, rows):
    path = tmp_path / name
    path.write_text(rows)
    return path


@pytest.mark.slow
def test_paired_towels_weight_changes_the_motion(tmp_path):
    """The same towel, same seed, 120 against 480 g/m^2, each through ``cpdyn synth --catalogue``: the same
    rest pose and grasp, and a different motion. (The time to half the drop height, and the target that the
    light one take 10 % longer, are measured by benchmarks/bench_fall.py; docs/physics.md has the figures.)"""
    times, heights = {}, {}
    for gsm in (120, 480):
        cat = _catalogue(
            tmp_path, f"towel_{gsm}.csv", f"garment,shape,number,areal_density_gsm\ntowel_1,towel,1,{gsm}\n"
        )
        out = tmp_path / f"s{gsm}"
        assert (
            main(
                [
                    "synth",
                    "--out",
                    str(out),
                    "--catalogue",
                    str(cat),
                    "--seed",
                    "5",
                    "--drops",
                    "2",
                    "--frames",
                    "100",
                    "--fps",
                    "25",
                    "--width",
                    "48",
                    "--height",
                    "36",
                    "--mesh-spacing",
                    "0.03",
                    "--quiet",
                ]
            )
            == 0
        )
        table = fall_table(out)
        assert len(table) == 2 and table["half_drop_s"].notna().all()
        times[gsm] = table["half_drop_s"].to_numpy()
        heights[gsm] = [pd.read_csv(out / "towel_1" / f"move{k}" / "frames.csv") for k in range(1, 3)]
        grams = pd.read_csv(out / "catalogue.csv")["grams"].iloc[0]
        assert grams == pytest.approx(gsm * 0.48 * 0.84, rel=0.02)
    for light, heavy in zip(heights[120], heights[480]):
        assert (light["phase"] == heavy["phase"]).all()  # the same random draws: the same arm timeline
        assert np.abs(light["centroid_height_m"] - heavy["centroid_height_m"]).max() > 0.01  # a different motion
    assert not np.allclose(times[120], times[480])


@pytest.mark.slow
def test_lifted_garment_hangs_in_folds_and_a_stiff_card_does_not():
    """Grasped at its top edge and lifted clear of the floor, cloth with a fabric's bending rigidity folds;
    the same towel 1000x stiffer in bending stays a flat card."""

    def folds(spec):
        cfg = DropConfig(
            frames=40,
            fps=20,
            grasp="top",
            lift_height_m=(1.0, 1.0),
            lift_speed_m_s=(1.0, 1.0),
            hold_s=(2.0, 2.0),
            approach_s=(0.1, 0.1),
            fold_probability=0.0,
            settle_s=0.0,
        )
        camera = SynthConfig(width=32, height=24).camera()
        rec = simulate_drop(spec, camera, cfg, np.random.SeedSequence(0))
        assert rec.phase[-1] == "hold" and rec.grasped[-1]
        return rec

    towel = DEFAULT_CATALOGUE[12]
    card = dataclasses.replace(towel, bending_rigidity_un_m=towel.bending_rigidity_un_m * 1000)
    # measure folds on the mesh directly: the share of neighbouring triangles that meet at more than 30 degrees
    from cpdyn.synth import simulate as sim

    bent = {}
    for name, spec in (("cloth", towel), ("card", card)):
        captured = {}
        original = sim.SceneRenderer.render

        def spy(self, garment_xyz, faces, *args, captured=captured, original=original, **kw):
            captured["x"], captured["faces"] = garment_xyz.copy(), faces
            return original(self, garment_xyz, faces, *args, **kw)

        sim.SceneRenderer.render = spy
        try:
            folds(spec)
        finally:
            sim.SceneRenderer.render = original
        x, f = captured["x"], captured["faces"]
        n = np.cross(x[f[:, 1]] - x[f[:, 0]], x[f[:, 2]] - x[f[:, 0]])
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        edges = {}
        pairs = []
        for t, tri in enumerate(f):
            for a, b in ((tri[0], tri[1]), (tri[1], tri[2]), (tri[2], tri[0])):
                key = (min(a, b), max(a, b))
                if key in edges:
                    pairs.append((edges[key], t))
                edges[key] = t
        pairs = np.array(pairs)
        cos = np.abs(np.einsum("ij,ij->i", n[pairs[:, 0]], n[pairs[:, 1]]))
        bent[name] = float((cos < np.cos(np.radians(30))).mean())
        assert x[:, 2].min() > 0.05  # it hangs clear of the floor
    assert bent["cloth"] > 0.02 and bent["cloth"] > 5 * bent["card"], bent


def test_default_catalogue_weight_classes_are_the_datasets():
    from cpdyn.labels import weight_class_from_grams

    classes = {}
    for g in DEFAULT_CATALOGUE:
        classes.setdefault(g.shape, "")
        classes[g.shape] += weight_class_from_grams(g.grams())[0].upper()
    assert classes == {"pant": "MHHH", "shirt": "MMMM", "sweater": "HHHH", "towel": "LLLL", "tshirt": "LLML"}


def test_catalogue_columns_left_out_take_the_default_garments_values(tmp_path):
    cat = _catalogue(
        tmp_path, "c.csv", "\ufeffShape,Number,areal_density_gsm,colour_rgb\r\ntowel,1,200,0.1 0.2 0.9\r\npant,7,,\r\n"
    )
    specs = read_catalogue(cat)
    towel = DEFAULT_CATALOGUE[12]
    assert specs[0] == dataclasses.replace(towel, areal_density_gsm=200.0, colour_rgb=(0.1, 0.2, 0.9))
    assert specs[1] == dataclasses.replace(DEFAULT_CATALOGUE[0], number=7)  # no pant_7 in the defaults: pant_1's values
    # a catalogue that synth wrote reads back to the same garments
    written = tmp_path / "written.csv"
    pd.DataFrame([g.as_row((180.0, 300.0)) for g in DEFAULT_CATALOGUE]).to_csv(written, index=False)
    assert tuple(read_catalogue(written)) == DEFAULT_CATALOGUE


@pytest.mark.parametrize(
    "rows, where",
    [
        ("shape,number\nsock,1\n", "line 2, column shape: unknown shape 'sock'"),
        (
            "shape,number,areal_density_gsm\ntowel,1,0\n",
            "line 2, column areal_density_gsm: areal_density_gsm must be in 10..2000",
        ),
        ("shape,number,areal_density_gsm\ntowel,1,-40\n", "line 2, column areal_density_gsm"),
        ("shape,number\ntowel,1\ntowel,2\ntowel,1\n", "line 4, column number: garment towel_1 is already on line 2"),
        ("shape,areal_density_gsm\ntowel,100\n", "line 1: missing required column(s) number"),
        ("shape,number,densty\ntowel,1,100\n", "line 1: unknown column(s) 'densty'"),
        ("shape,number\ntowel,1,5\n", "line 2 has 3 fields where the header has 2"),
        ("shape,number,colour_rgb\ntowel,1,red\n", "line 2, column colour_rgb"),
        ("shape,number,layers\ntowel,1,1.5\n", "line 2, column layers"),
        ("garment,shape,number\ntowel_2,towel,1\n", "line 2, column garment"),
        ("", "the file is empty"),
    ],
)
def test_bad_catalogue_rows_name_file_line_and_column(tmp_path, capsys, rows, where):
    cat = _catalogue(tmp_path, "bad.csv", rows)
    assert main(["synth", "--out", str(tmp_path / "o"), "--catalogue", str(cat), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert str(cat) in err and where in err, err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(
    "flag, value", [("--fps", "0"), ("--drops", "-1"), ("--frames", "0"), ("--mesh-spacing", "0"), ("--width", "8")]
)
def test_synth_refuses_non_positive_numbers(tmp_path, capsys, flag, value):
    with pytest.raises(SystemExit) as exc:
        main(["synth", "--out", str(tmp_path / "o"), flag, value])
    assert exc.value.code == 2 and flag in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_half_drop_time_interpolates_between_frames():
    frames = pd.DataFrame(
        {
            "timestamp_s": [0.0, 0.1, 0.2, 0.3, 0.4],
            "phase": ["hold", "hold", "fall", "fall", "fall"],
            "centroid_height_m": [0.5, 0.5, 0.4, 0.1, 0.1],
        }
    )
    assert half_drop_time(frames) == pytest.approx(0.1 + 0.1 * (0.4 - 0.3) / 0.3)  # half of 0.4 m at 0.3 m
    assert np.isnan(half_drop_time(frames.assign(phase="hold")))


def test_drop_phases_split_the_fall_where_the_garment_has_settled():
    frames = pd.DataFrame(
        {
            "timestamp_s": [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6],
            "phase": ["approach", "lift", "hold", "fall", "fall", "fall", "fall"],
            # released at 0.50 m, ends at 0.10 m: settled from the first frame within 0.04 m of 0.10 m
            "centroid_height_m": [0.0, 0.3, 0.5, 0.3, 0.15, 0.13, 0.10],
        }
    )
    assert drop_phases(frames).tolist() == ["approach", "lift", "hold", "fall", "fall", "settled", "settled"]
    assert drop_phases(frames, settled_frac=0.2).tolist()[3:] == ["fall", "settled", "settled", "settled"]
    held = frames.assign(phase="hold")  # never released: the simulator's phases unchanged
    assert drop_phases(held).tolist() == ["hold"] * 7
