"""Scene files: assemblies of STEP and mesh parts built into MJCF, edited part by part, and registered to the
(simulated) table by touching features with the tool tip."""
import json
import shutil
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest
import trimesh

from calibration.registration import RegistrationError, Touch, correction_matrix, fit_registration
from twin import Setup, Twin
from twin.core.assets import asset
from twin.model.scene_build import build_scene
from twin.model.scene_file import SceneFileError, moved_scene, read_scene_file
from twin.model.scenes import load_mesh
from twin.studies.scan import grid, run_scan

pytestmark = pytest.mark.xdist_group("test_scene_files")  # one worker: its module fixtures are built once, not once per worker


PARTS = asset("parts")


@pytest.fixture
def home(tmp_path, monkeypatch):
    monkeypatch.setenv("MAGTWIN_HOME", str(tmp_path / "home"))
    return tmp_path


def _five_part_scene(folder):
    """Four STEP parts (three vendor-style files) and one STL, as a user writes them."""
    for f in ("post_12mm_75.step", "post_holder_50.step", "aperture_plate_60.step", "xy_stage_70.stl"):
        shutil.copy(PARTS / f, folder / f)
    text = """
[sample]
position_mm = [330, 0, 50]

[[part]]
name = "stage"
file = "xy_stage_70.stl"
pose_mm_deg = [330, 0, 0, 0, 0, 0]

[[part]]
name = "holder"
file = "post_holder_50.step"
pose_mm_deg = [330, 90, 0, 0, 0, 0]

[[part]]
name = "post"
file = "post_12mm_75.step"
pose_mm_deg = [330, 90, 10, 0, 0, 0]

[[part]]
name = "holder_2"
file = "post_holder_50.step"
pose_mm_deg = [330, -90, 0, 0, 0, 90]

[[part]]
name = "plate"
file = "aperture_plate_60.step"
pose_mm_deg = [280, -40, 0, 0, 0, 0]
"""
    path = folder / "lab.toml"
    path.write_text(text)
    return path


def test_a_step_part_is_read_in_its_declared_unit_and_is_closed():
    mesh = load_mesh(PARTS / "post_12mm_75.step")  # written in mm; cascadio hands it over in metres
    np.testing.assert_allclose(mesh.extents, [0.0127, 0.0127, 0.075], atol=2e-4)
    assert mesh.is_watertight
    np.testing.assert_allclose(mesh.bounds[0, 2], 0.0, atol=1e-9)  # its origin on its base
    for f in PARTS.glob("*.step"):
        assert max(load_mesh(f).extents) <= 0.100


@pytest.fixture(scope="module")
def built_five(tmp_path_factory):
    """The five-part scene built once from an empty cache (both tests below read it): (folder, its cache
    home, the build)."""
    folder = tmp_path_factory.mktemp("five")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("MAGTWIN_HOME", str(folder / "home"))
        build = build_scene(_five_part_scene(folder), folder / "out")
    return folder, folder / "home", build


@pytest.mark.slow
def test_five_part_scene_builds_and_a_moved_part_is_not_decomposed_again(built_five, monkeypatch):
    folder, cache_home, first = built_five
    monkeypatch.setenv("MAGTWIN_HOME", str(cache_home))
    assert sorted(first.report()["decomposed"]) == ["holder", "plate", "post", "stage"]  # holder_2: same file
    assert (folder / "out" / "scene.xml").is_file() and (folder / "out" / "scene.rrd").is_file()
    twin = Twin(Setup(scene=str(first.path)))
    np.testing.assert_allclose(twin.sensor_pos, [0.33, 0, 0.05], atol=1e-9)
    scene = read_scene_file(folder / "lab.toml")
    moved = scene.with_part(replace(scene.part("plate"), pose_mm_deg=(260, -60, 0, 0, 0, 30)))
    second = build_scene(moved, folder / "out2", views=False)
    assert second.report()["decomposed"] == [] and second.seconds < first.seconds / 3
    before = {p.part.name: p.hulls for p in first.parts}
    after = {p.part.name: p.hulls for p in second.parts}
    np.testing.assert_allclose(np.vstack(after["stage"]), np.vstack(before["stage"]))
    shift = np.vstack(after["plate"]).mean(0) - np.vstack(before["plate"]).mean(0)
    assert np.linalg.norm(shift[:2]) > 0.02  # the plate moved, and only it


def _hull_distances(hulls, points):
    """Lower bound of each point's distance outside the union of convex hulls (<= 0 inside one)."""
    from scipy.spatial import ConvexHull

    out = np.full(len(points), np.inf)
    for h in hulls:
        eq = ConvexHull(h).equations
        out = np.minimum(out, np.max(points @ eq[:, :3].T + eq[:, 3], axis=1))
    return out


@pytest.mark.slow
def test_collision_geometry_is_within_1_mm_of_the_source_surfaces(built_five):
    for p in built_five[2].parts:
        on_source = p.surface.sample(800, seed=0)
        assert np.max(_hull_distances(p.hulls, on_source)) < 1e-3, p.part.name  # every surface is covered
        on_hulls = np.vstack([trimesh.convex.convex_hull(h).sample(200, seed=1) for h in p.hulls])
        _, d, _ = trimesh.proximity.closest_point(p.surface, on_hulls)
        inside = p.surface.contains(on_hulls)
        assert np.max(np.where(inside, 0.0, d)) < 1e-3, p.part.name  # no hull reaches beyond it


def _verdicts(scene):
    t = Twin(Setup(scene=scene))
    scan = run_scan(t, field_T=5e-3, alpha_y=grid(0, 90, 10, "alpha_y"), alpha_z=grid(0, 90, 10, "alpha_z"))
    return np.array([p.reachable for p in scan.points]), np.array([p.reason or "" for p in scan.points])


@pytest.mark.slow
def test_the_built_in_confocal_rebuilt_from_its_scene_file_has_the_same_collision_map(home):
    scene = read_scene_file(asset("scenes", "confocal.toml"))
    # The placement uncertainty widens the margin until registration; the geometry itself is compared at none.
    build = build_scene(replace(scene, placement_uncertainty_mm=0.0), home / "confocal", views=False)
    ok_xml, why_xml = _verdicts("confocal")
    ok_toml, why_toml = _verdicts(str(build.path))
    assert len(ok_xml) == 100
    assert (ok_xml == ok_toml).all() and (why_xml == why_toml).all()
    assert 0 < ok_xml.sum() < 100


def test_scene_files_refuse_nonsense_in_one_line(tmp_path):
    base = '[sample]\nposition_mm = [300, 0, 50]\n[[part]]\nfile = "x.stl"\npose_mm_deg = [0, 0, 0, 0, 0, 0]\n'
    cases = {
        "[sample]\nposition_mm = [300, 0, 50]\n": "lists no parts",
        base.replace("x.stl", "x.dwg"): "unsupported format",
        base.replace("[0, 0, 0, 0, 0, 0]", "[0, 0, 0]"): "pose_mm_deg must be 6 finite numbers",
        base.replace("[0, 0, 0, 0, 0, 0]", "[0, 0, 0, 0, 0, 720]"): "within +-360 deg",
        base.replace("[300, 0, 50]", "[300, 0, -5]"): "above the table",
        base + 'units = "inch"\n': "units must be one of mm, m",
        base + "colour = [1, 0, 0, 1]\n": "unknown key(s) colour",
        base + '[[part.feature]]\nkind = "edge"\npoint_mm = [0, 0, 0]\n': "kind must be one of plane, point",
        base + '[[part.feature]]\npoint_mm = [0, 0, 0]\nnormal = [0, 0, 0]\n': "normal is zero",
        base + '[[part]]\nfile = "x.stl"\nname = "x_0"\npose_mm_deg = [0, 0, 0, 0, 0, 0]\n': "'x_0' is taken",
        # item 11 of issue 35: keep-outs named like a part or like each other, coacd beyond its documented ranges
        base + '[[keepout]]\nname = "x_0"\nmin_mm = [0, 0, 0]\nmax_mm = [1, 1, 1]\n': "'x_0' is taken",
        base + '[[keepout]]\nname = "a"\nmin_mm = [0, 0, 0]\nmax_mm = [1, 1, 1]\n'
               '[[keepout]]\nname = "a"\nmin_mm = [0, 0, 0]\nmax_mm = [1, 1, 1]\n': "'a' is taken",
        base.replace('file = "x.stl"', 'file = "x.stl"\nname = "keepout_a"')
        + '[[keepout]]\nname = "a"\nmin_mm = [0, 0, 0]\nmax_mm = [1, 1, 1]\n': "collide with part 'keepout_a'",
        base + "[coacd]\npreprocess_resolution = 100000\n": "preprocess_resolution = 100000: allowed int 20..100",
        base + "[coacd]\nthreshold = -1\n": "threshold = -1: allowed float 0.01..1",
        base + "[coacd]\nthreshold = 1e-6\n": "threshold = 1e-06: allowed",
        base + "[coacd]\nthreshold = 0\n": "threshold = 0: allowed",
        base + "[coacd]\ndecimate = true\n": "unknown key.s. decimate",
        # items 10 and 17: text that would reach a generated file, a forged or mistyped registration
        '[scene]\ndescription = "a\\u0000b"\n' + base: "at most 200 printable characters",
        '[scene]\ndescription = "' + "x" * 201 + '"\n' + base: "at most 200 printable characters",
        '[scene]\nregistered = 5\n' + base: "registered must be a string",
        '[scene]\nname = 5\n' + base: "name must be 1-64",
        base + '[[part]]\nfile = "x.stl"\nname = 7\npose_mm_deg = [0, 0, 0, 0, 0, 0]\n': "name must be 1-48",
        base + "".join(f'[[part]]\nfile = "x.stl"\nname = "p{k}"\npose_mm_deg = [0, 0, 0, 0, 0, 0]\n'
                       for k in range(200)): "at most 200",
    }
    for k, (text, says) in enumerate(cases.items()):
        path = tmp_path / f"s{k}.toml"
        path.write_text(text)
        with pytest.raises(SceneFileError, match=says.replace("(", r"\(").replace(")", r"\)").replace("+", r"\+")
                           .replace("..", r"\.\.")):
            read_scene_file(path)


def test_scene_move_and_add_edit_the_file_and_keep_the_original(home):
    path = _five_part_scene(home)
    original = path.read_text()
    run = [sys.executable, "-m", "magtwin", "scene"]
    out = subprocess.run(run + ["move", str(path), "plate", "--pose-mm-deg", "270", "-50", "0", "0", "0", "15"],
                         capture_output=True, text=True, cwd=home)
    assert out.returncode == 0, out.stderr
    assert read_scene_file(path).part("plate").pose_mm_deg == (270, -50, 0, 0, 0, 15)
    assert (home / "lab.toml.orig").read_text() == original
    out = subprocess.run(run + ["add", str(path), "post_12mm_75.step", "--pose-mm-deg", "250", "60", "0", "0", "0",
                                "0", "--name", "post_b", "--json"], capture_output=True, text=True, cwd=home)
    assert out.returncode == 0 and json.loads(out.stdout)["n_parts"] == 6
    assert read_scene_file(path).part("post_b").file == (home / "post_12mm_75.step").resolve()
    out = subprocess.run(run + ["move", str(path), "nothing", "--pose-mm-deg", *["0"] * 6], capture_output=True,
                         text=True, cwd=home)
    assert out.returncode == 2 and "no part named 'nothing'" in out.stderr and "Traceback" not in out.stderr


# --- registration ------------------------------------------------------------------------------------------

def _point_touches(C, points, rng, sd=2e-4):
    return [Touch(f"p{k}", "point", np.array(q), np.array([0, 0, 1.0]), C[:3, :3] @ q + C[:3, 3] + rng.normal(0, sd, 3))
            for k, q in enumerate(np.asarray(points, float))]


def test_rigid_fit_recovers_a_known_correction_and_rejects_a_slipped_touch():
    rng = np.random.default_rng(0)
    about = np.array([0.36, 0.0, 0.115])
    C = correction_matrix([0.5, -1.0, 3.0], [0.010, -0.004, 0.002], about)
    pts = [[0.185, -0.14, 0.013], [0.445, 0.125, 0.2], [0.255, 0.095, 0.18], [0.445, -0.125, 0.22],
           [0.30, 0.0, 0.013], [0.40, -0.1, 0.013], [0.25, -0.1, 0.1], [0.42, 0.05, 0.05]]
    touches = _point_touches(C, pts, rng, sd=0.0)
    reg = fit_registration(touches, about)  # exact data: the correction itself
    np.testing.assert_allclose(reg.matrix, C, atol=1e-9)
    np.testing.assert_allclose(reg.rotation_deg, [0.5, -1.0, 3.0], atol=1e-7)
    np.testing.assert_allclose(reg.translation_m, [0.010, -0.004, 0.002], atol=1e-9)
    touches = _point_touches(C, pts, rng)
    touches[2] = replace(touches[2], measured_m=touches[2].measured_m + [0, 0, 0.004])  # the tip slipped 4 mm
    reg = fit_registration(touches, about)
    assert reg.rejected == (2,)
    assert np.linalg.norm(reg.translation_m - [0.010, -0.004, 0.002]) < 5e-4


def test_plane_touches_register_when_their_normals_span_three_directions():
    rng = np.random.default_rng(3)
    about = np.array([0.3, 0.0, 0.05])
    C = correction_matrix([1.0, 0.5, -2.0], [-0.006, 0.008, 0.003], about)
    faces = [([0.22, 0.1, 0.013], [0, 0, 1]), ([0.42, -0.1, 0.013], [0, 0, 1]), ([0.40, 0.12, 0.013], [0, 0, 1]),
             ([0.24, 0.0, 0.03], [-1, 0, 0]), ([0.36, 0.0, 0.03], [1, 0, 0]), ([0.30, 0.06, 0.03], [0, 1, 0])]
    touches = []
    for q, n in faces:
        q, n = np.array(q), np.array(n, float)
        u = np.cross(n, [0.3, 0.5, 0.7])
        u /= np.linalg.norm(u)
        for s in (-0.008, 0.0, 0.008):
            p = q + s * u + 0.006 * np.cross(n, u) * (s != 0)
            touches.append(Touch("f", "plane", p, n, C[:3, :3] @ p + C[:3, 3] + rng.normal(0, 1e-4, 3)))
    reg = fit_registration(touches, about)
    assert np.linalg.norm(reg.translation_m - [-0.006, 0.008, 0.003]) < 1e-3
    assert np.max(np.abs(reg.rotation_deg - [1.0, 0.5, -2.0])) < 0.3


def test_registration_refuses_too_few_collinear_or_unfixing_points():
    about = np.zeros(3)
    C = np.eye(4)
    rng = np.random.default_rng(1)
    with pytest.raises(RegistrationError, match="at least 3 non-collinear"):
        fit_registration(_point_touches(C, [[0.3, 0, 0.1], [0.3, 0.1, 0.1]], rng), about)
    with pytest.raises(RegistrationError, match="lie on a line"):
        fit_registration(_point_touches(C, [[0.3, 0.0, 0.1], [0.3, 0.1, 0.1], [0.3, 0.2, 0.1], [0.3, 0.05, 0.1]],
                                        rng), about)
    tops = [Touch("top", "plane", np.array([x, y, 0.01]), np.array([0, 0, 1.0]), np.array([x, y, 0.01]))
            for x, y in [(0.2, 0.1), (0.3, -0.1), (0.4, 0.05), (0.25, 0.0)]]
    with pytest.raises(RegistrationError, match="do not fix the scene's pose"):
        fit_registration(tops, about)  # one face direction: a slide along the table is not measured


def _register_cli(scene, *extra, cwd):
    cmd = [sys.executable, "-m", "magtwin", "scene", "register", str(scene), "--json", *extra]
    out = subprocess.run(cmd, capture_output=True, text=True, cwd=cwd, timeout=600)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


@pytest.mark.slow
def test_register_on_the_simulated_arm_finds_a_10_mm_3_deg_shift(home):
    scene = asset("scenes", "confocal.toml")
    r = _register_cli(scene, "--truth-shift-mm", "10", "-6", "4", "--truth-rpy-deg", "1", "-1", "3", cwd=home)
    assert r["n_points"] >= 4 and r["residual_rms_mm"] < 0.5
    assert r["truth"]["translation_error_mm"] < 1.0 and r["truth"]["rotation_error_deg"] < 0.3, r["truth"]
    np.testing.assert_allclose(r["translation_mm"], [10, -6, 4], atol=1.0)
    np.testing.assert_allclose(r["rotation_deg"], [1, -1, 3], atol=0.3)
    out = subprocess.run([sys.executable, "-m", "magtwin", "scene", "register", str(scene), "--truth-shift-mm",
                          "1", "0", "0", "--write"], capture_output=True, text=True, cwd=home)
    assert out.returncode == 2 and "--write is refused with --truth-*" in out.stderr


@pytest.mark.slow
def test_register_write_moves_the_file_and_the_design_is_free_in_the_true_scene(home):
    """A registered scene file, rebuilt, puts the octant's poses where the true apparatus lets them be."""
    from magtwin.jobs.scene import scene_register

    path = home / "confocal.toml"
    path.write_text(asset("scenes", "confocal.toml").read_text().replace('file = "confocal/',
                                                                        f'file = "{asset("scenes", "confocal")}/'))
    truth_C = correction_matrix([0, 0, 3.0], [0.010, 0.0, 0.0], np.array(read_scene_file(path).sample_mm) * 1e-3)
    r = scene_register(path, truth_shift_mm=[10, 0, 0], truth_rpy_deg=[0, 0, 3])
    corrected = moved_scene(read_scene_file(path), correction_matrix(r.summary["rotation_deg"],
                                                                      np.array(r.summary["translation_mm"]) * 1e-3,
                                                                      np.array(read_scene_file(path).sample_mm) * 1e-3),
                            0.0)
    fitted = build_scene(corrected, home / "fitted", views=False)
    truth = build_scene(moved_scene(read_scene_file(path), truth_C, 0.0), home / "truth", views=False)
    t_fit, t_true = Twin(Setup(scene=str(fitted.path))), Twin(Setup(scene=str(truth.path)))
    scan = run_scan(t_fit, field_T=5e-3, alpha_y=grid(0, 90, 10, "alpha_y"), alpha_z=grid(0, 90, 10, "alpha_z"))
    from twin import CollisionChecker

    checker = CollisionChecker(t_true.assembly)
    free = [p for p in scan.points if p.reachable]
    assert len(free) > 10
    assert all(checker.is_free(p.q) for p in free)  # every designed pose is free against the true apparatus


@pytest.mark.slow
def test_register_through_pyniryo_on_the_emulated_arm(home):
    """The same touches through Niryo's own client, the emulator's arm standing in the true apparatus."""
    pytest.importorskip("pyniryo")
    from bridge.emulators.ned2 import Ned2Emulator
    from magtwin.jobs.scene import scene_register

    scene = read_scene_file(asset("scenes", "confocal.toml"))
    C = correction_matrix([0, 0, 3.0], [-0.008, 0.006, 0.0], np.array(scene.sample_mm) * 1e-3)
    truth = build_scene(moved_scene(scene, C, 0.0), home / "truth", views=False)
    with Ned2Emulator(Setup(scene=str(truth.path)), port=0, state_port=0, time_scale=0) as emu:
        r = scene_register(scene.path, robot=f"127.0.0.1:{emu.port}", truth_shift_mm=[-8, 6, 0],
                           truth_rpy_deg=[0, 0, 3])
        assert not emu.sim.collision_detected()  # every touch ended at contact, none pushed into a part
    assert r.summary["n_points"] >= 4
    assert r.summary["truth"]["translation_error_mm"] < 1.0 and r.summary["truth"]["rotation_error_deg"] < 0.3


def test_a_flat_face_on_a_turned_plane_is_fitted_without_bias():
    """The tool meets a plane with the edge of its flat face nearest to it: the fit accounts for that, so exact
    touches by a 15 mm-radius face give the exact correction."""
    about = np.array([0.3, 0.0, 0.05])
    C = correction_matrix([2.0, -1.5, 1.0], [0.004, -0.003, 0.002], about)
    R, d = C[:3, :3], np.array([0.0, 0.0, -1.0])
    a = np.linspace(0, 2 * np.pi, 16, endpoint=False)
    face = np.vstack([[0, 0, 0], np.stack([np.cos(a), np.sin(a), 0 * a], 1) * 0.015])
    touches = _point_touches(C, [[0.2, -0.1, 0.02], [0.4, 0.1, 0.1], [0.3, 0.12, 0.02]], np.random.default_rng(0),
                             sd=0.0)
    for q in ([0.25, -0.05, 0.04], [0.35, 0.05, 0.04], [0.3, -0.1, 0.04]):
        q_true, n_true = C[:3, :3] @ q + C[:3, 3], R @ [0, 0, 1.0]
        drop = min(n_true @ (q_true + [0, 0, 1.0] + f - q_true) for f in face) / (-(n_true @ d))
        tip = q_true + [0, 0, 1.0] + drop * d  # the face came down until its lowest point met the plane
        touches.append(Touch("top", "plane", np.array(q), np.array([0, 0, 1.0]), tip, approach=d, face_offsets_m=face))
    reg = fit_registration(touches, about)
    np.testing.assert_allclose(reg.matrix, C, atol=1e-8)
    assert np.max(np.abs(reg.residuals_m)) < 1e-9


@pytest.mark.slow
def test_register_a_pillar_by_its_side_and_a_block_by_its_top(home):
    """Cylinder, plane and point features together, on a scene written as a user would."""
    trimesh.creation.cylinder(radius=20, height=250, sections=64,
                              transform=trimesh.transformations.translation_matrix([0, 0, 125])).export(home / "p.stl")
    trimesh.creation.box(extents=[80, 80, 40],
                         transform=trimesh.transformations.translation_matrix([0, 0, 20])).export(home / "b.stl")
    (home / "s.toml").write_text("""
[sample]
position_mm = [300, -60, 60]
[[part]]
name = "pillar"
file = "p.stl"
pose_mm_deg = [260, 140, 0, 0, 0, 0]
  [[part.feature]]
  name = "pillar side"
  kind = "cylinder"
  point_mm = [0, 0, 150]
  normal = [0, 0, 1]
  radius_mm = 20
  spread_mm = 8
  [[part.feature]]
  name = "pillar top"
  kind = "point"
  point_mm = [0, 0, 250]
[[part]]
name = "block"
file = "b.stl"
pose_mm_deg = [300, -60, 0, 0, 0, 0]
  [[part.feature]]
  name = "block top"
  kind = "plane"
  point_mm = [0, 0, 40]
  spread_mm = 10
  [[part.feature]]
  name = "block corner"
  kind = "point"
  point_mm = [-35, -35, 40]
""")
    r = _register_cli(home / "s.toml", "--truth-shift-mm", "8", "-6", "3", "--truth-rpy-deg", "1", "-1", "3",
                      cwd=home)
    assert sum(p["feature"] == "pillar side" for p in r["points"]) == 3
    assert r["truth"]["translation_error_mm"] < 1.0 and r["truth"]["rotation_error_deg"] < 0.3, r["truth"]


@pytest.mark.slow
def test_hand_guided_registration_writes_the_file_and_accept_clears_the_margin(home):
    """The real arm's way, on the emulator: for each touch the "user" (this test) guides the tip onto the true
    apparatus in learning mode and presses Enter; --write moves the file, scene accept drops the margin."""
    pytest.importorskip("pyniryo")
    from bridge.emulators.ned2 import Ned2Emulator
    from bridge.runs.touch import HandGuided, tip_offset_m
    from magtwin.jobs.scene import scene_accept, scene_register
    from twin.kinematics.pose_ik import PoseIK

    path = home / "confocal.toml"
    path.write_text(asset("scenes", "confocal.toml").read_text().replace('file = "confocal/',
                                                                        f'file = "{asset("scenes", "confocal")}/'))
    scene = read_scene_file(path)
    C = correction_matrix([0, 0, 2.0], [0.006, -0.004, 0.0], np.array(scene.sample_mm) * 1e-3)
    truth = build_scene(moved_scene(scene, C, 0.0), home / "truth", views=False)
    ik = PoseIK(Twin(Setup(scene=str(truth.path))))
    with Ned2Emulator(Setup(scene=str(truth.path)), port=0, state_port=0, time_scale=0) as emu:
        def hand(prompt):  # "guide the tool tip onto 'NAME' at [x, y, z] mm (file) ..."
            aim = np.array(json.loads(prompt[prompt.index("["):prompt.index("]") + 1])) * 1e-3
            tip = C[:3, :3] @ aim + C[:3, 3]
            centre = tip + np.array([0, 0, 1.0]) * tip_offset_m(ik.twin)
            q = ik.analytic.solve(centre[None], np.array([[0, 0, -1.0]])).q
            q = q[np.argmin(np.max(np.abs(q - emu.sim.joints()), axis=1))]
            q[5] = emu.sim.joints()[5]
            emu.sim.set_joints_by_hand(q)
            return ""

        r = scene_register(path, robot=f"127.0.0.1:{emu.port}", write=True, contact=HandGuided(ask=hand))
    assert r.summary["n_points"] >= 4 and r.summary["residual_rms_mm"] < 0.1
    registered = read_scene_file(path)
    assert registered.registered and 0 < registered.placement_uncertainty_mm < 1.5
    np.testing.assert_allclose(registered.sample_mm, (C[:3, :3] @ np.array(scene.sample_mm) * 1e-3 + C[:3, 3]) * 1e3,
                               atol=0.5)
    assert (home / "confocal.toml.orig").is_file()
    scene_accept(path)
    assert read_scene_file(path).placement_uncertainty_mm == 0.0


def test_parts_placed_on_breadboard_holes_keep_their_holes_when_written_back(home):
    path = home / "board.toml"
    shutil.copy(PARTS / "post_12mm_75.step", home / "post.step")
    path.write_text("""
[sample]
position_mm = [330, 0, 50]
[breadboard]
origin_mm = [200, -100, 12.7]
pitch_mm = 25
[[part]]
name = "post"
file = "post.step"
hole = [4, 6]
pose_mm_deg = [0, 0, 0, 0, 0, 45]
""")
    scene = read_scene_file(path)
    assert scene.part("post").pose_mm_deg == (300, 50, 12.7, 0, 0, 45)
    from magtwin.jobs.scene import scene_move

    scene_move(path, part="post", pose_mm_deg=[0, 0, 0, 0, 0, 0], hole=[5, 6])
    text = path.read_text()
    assert "hole = [5, 6]" in text and read_scene_file(path).part("post").pose_mm_deg[:3] == (325, 50, 12.7)
    scene_move(path, part="post", pose_mm_deg=[310, 40, 12.7, 0, 0, 0])  # a world pose: off the grid
    assert "hole" not in path.read_text().split("[[part]]")[1]
    bad = path.read_text().replace("[breadboard]\norigin_mm = [200.0, -100.0, 12.7]\npitch_mm = 25.0\n", "")
    (home / "bad.toml").write_text(bad.replace('file = "post.step"', 'file = "post.step"\nhole = [1, 2]'))
    with pytest.raises(SceneFileError, match=r"hole needs a \[breadboard\] table"):
        read_scene_file(home / "bad.toml")


def test_edits_and_builds_never_damage_what_is_there(home):
    """A bad edit leaves the scene file as it was; a missing part file is refused; a build does not write over
    a folder's files that no magtwin build made; a hand-guided touch with no one at the keyboard stops in one line."""
    from bridge.links.sim import SimRobot
    from bridge.runs.touch import HandGuided, TouchAborted, touch_targets
    from magtwin.jobs.scene import scene_add, scene_move
    from twin.core.errors import ConfigError

    path = _five_part_scene(home)
    before = path.read_text()
    with pytest.raises(SceneFileError, match=r"within \+-360 deg"):
        scene_move(path, part="plate", pose_mm_deg=[0, 0, 0, 0, 0, 720])
    with pytest.raises(ConfigError, match="does not exist"):
        scene_add(path, file="missing.step", pose_mm_deg=[0] * 6)
    assert path.read_text() == before and not list(home.glob(".*check*"))
    (home / "out").mkdir()
    (home / "out" / "scene.json").write_text("the user's own")
    with pytest.raises(ConfigError, match="holds files magtwin did not write"):
        build_scene(path, home / "out", views=False)
    assert (home / "out" / "scene.json").read_text() == "the user's own"

    def nobody(prompt):
        raise EOFError

    scene = read_scene_file(asset("scenes", "confocal.toml"))
    robot = SimRobot()
    with pytest.raises(TouchAborted, match="no answer on standard input"):
        HandGuided(ask=nobody).contact(touch_targets(scene)[0], None, None, 0.01, robot, None)
    assert not robot.learning_mode()  # torque back on


@pytest.mark.slow
def test_a_scene_built_from_python_draws_its_views_with_the_arm_as_the_cli_does(home):
    """Issue 35, item 6: from Python (no MUJOCO_GL, no display) the views came out empty with GLFW's 'DISPLAY
    missing'; the arm's links (collision shapes, group 3) were not drawn, so the tool hung in the air."""
    import os

    script = ("import json, sys\nfrom twin.model.scene_build import build_scene\n"
              "b = build_scene(sys.argv[1], sys.argv[2])\n"
              "print(json.dumps(json.load(open(sys.argv[2] + '/scene.json'))['views']))\n")
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "DISPLAY", "WAYLAND_DISPLAY")}
    scene = home / "one.toml"  # one part, cheap to decompose: the views are what is tested
    scene.write_text(f'[sample]\nposition_mm = [330, 0, 50]\n[[part]]\nname = "stage"\nfile = "{PARTS / "xy_stage_70.stl"}"'
                     f'\nunits = "mm"\npose_mm_deg = [330, 0, 0, 0, 0, 0]\n')
    out = subprocess.run([sys.executable, "-c", script, str(scene), str(home / "built")], capture_output=True,
                         text=True, env=env, timeout=300)
    assert out.returncode == 0, out.stderr
    views = json.loads(out.stdout)
    assert "png_error" not in views and len(views["png"]) == 3 and "DISPLAY" not in out.stderr
    import matplotlib.image

    front = matplotlib.image.imread(views["png"][0])[..., :3]
    grey = ((front.mean(axis=2) > 0.45) & (np.ptp(front, axis=2) < 0.06)).mean()  # the Ned2's light grey links, lit
    assert grey > 0.03, grey  # 6 % of the front view here; without the links drawn, 0


def test_the_nv_figure_draws_an_ambiguous_sigma_capped_and_says_so():
    from matplotlib.figure import Figure

    from twin.studies.figures import NV_CAP_DEG, _capped_bars

    ax = Figure().subplots()
    _capped_bars(ax, np.arange(3), [0.08, 0.9, 132.9], "reported 1 sigma")
    heights = [p.get_height() for p in ax.patches]
    assert heights == [0.08, 0.9, NV_CAP_DEG] and ax.patches[2].get_hatch() == "//"
    assert [t.get_text() for t in ax.texts] == ["0.08", "0.9", "1.3e+02 (capped)"]
