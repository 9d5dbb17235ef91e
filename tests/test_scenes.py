"""Built-in lab scenes and the import of a user's mesh."""
import json
import re
import subprocess
import sys
import warnings

import mujoco
import numpy as np
import pytest
import trimesh

from twin import Setup, Twin
from twin.core.assets import asset
from twin.model.scenes import SceneError, import_scene
from twin.studies.scan import collision_summary, grid, run_scan

HOME = np.array([0, 0.5, -1.25, 0, 0, 0])


@pytest.mark.parametrize("scene", ["free", "cryostat", "confocal"])
def test_scene_loads_standalone_and_home_is_free(scene):
    m = mujoco.MjModel.from_xml_path(str(asset("scenes", f"{scene}.xml")))
    assert m.njnt == 6 and m.site("sensor").id >= 0
    from twin import CollisionChecker

    t = Twin(Setup(scene=scene))
    assert CollisionChecker(t.assembly).check(HOME).free
    if scene != "free":
        meta = json.loads(asset("scenes", f"{scene}.json").read_text())
        np.testing.assert_allclose(t.sensor_pos, meta["sample_point_m"], atol=1e-6)
        n_mesh = sum(1 for g in range(t.model.ngeom) if t.model.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH)
        assert n_mesh == meta["n_parts"]


def _octant(scene, az):
    t = Twin(Setup(scene=scene))
    return collision_summary(run_scan(t, field_T=5e-3, alpha_y=grid(0, 90, 15, "alpha_y"),
                                      alpha_z=grid(*az, 15, "alpha_z")))


def test_confocal_genuinely_constrains():
    s = _octant("confocal", (0, 90))
    assert s["free_fraction"] < 0.7, s
    assert s["n_free"] > 0
    assert s["n_colliding"] >= 0.25 * s["n_targets"]
    assert "objective" in s["colliding_with"] or "microscope" in s["colliding_with"]


def test_cryostat_top_back_octant_is_mostly_free():
    s = _octant("cryostat", (90, 180))  # -Bx, +By, -Bz: the paper's free octant
    assert s["free_fraction"] >= 0.7, s
    assert s["n_colliding"] <= 0.1 * s["n_targets"]


@pytest.fixture
def home(tmp_path, monkeypatch):
    monkeypatch.setenv("MAGTWIN_HOME", str(tmp_path / "home"))
    return tmp_path


def _ring(path, **kw):
    trimesh.creation.annulus(r_min=40, r_max=60, height=20, sections=48).export(path)
    return path


def test_ring_keeps_its_hole_and_second_import_hits_the_cache(home):
    mesh = _ring(home / "ring.stl")
    first = import_scene(mesh, "ring", "mm", (300, 0, 60, 0, 0, 0), (300, 0, 150))
    again = import_scene(mesh, "ring", "mm", (300, 0, 60, 0, 0, 0), (300, 0, 150))
    assert not first.cache_hit and again.cache_hit and again.n_parts == first.n_parts > 1

    def contacts_of_probe(center):
        spec = mujoco.MjSpec.from_file(str(first.path))
        body = spec.worldbody.add_body(name="probe", pos=list(center))
        body.add_freejoint()
        body.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.015, 0, 0])
        m = spec.compile()
        d = mujoco.MjData(m)
        mujoco.mj_forward(m, d)
        probe = m.body("probe").id
        return [c for c in d.contact[: d.ncon] if probe in (m.geom_bodyid[c.geom1], m.geom_bodyid[c.geom2])]

    assert contacts_of_probe((0.30, 0.0, 0.06)) == []  # a 3 cm ball in the 8 cm bore: the hole stayed open
    assert contacts_of_probe((0.35, 0.0, 0.06)) != []  # in the wall
    # and the scene works by name
    assert Twin(Setup(scene="ring")).sensor_pos[2] == pytest.approx(0.15)


def test_bad_meshes_give_clear_errors_and_write_nothing(home):
    (home / "junk.stl").write_text("solid junk\nnot an stl\n")
    (home / "notes.txt").write_text("hello")
    for path, says in ((home / "missing.stl", "does not exist"), (home / "junk.stl", "no triangles"),
                       (home / "notes.txt", "unsupported format")):
        with pytest.raises(SceneError, match=says):
            import_scene(path, "bad", "mm", (0, 0, 0, 0, 0, 0), (300, 0, 100))
    assert not (home / "home" / "scenes" / "bad.xml").exists()
    with pytest.raises(SceneError, match="units"):
        import_scene(_ring(home / "r.stl"), "bad", "inch", (0, 0, 0, 0, 0, 0), (300, 0, 100))


@pytest.mark.parametrize("bad", ["nan", "inf", "-inf"])
def test_a_mesh_with_a_non_finite_vertex_is_refused_at_once(home, bad):
    """trimesh's own processing drops such a vertex and its faces silently: the file must be fixed, not guessed."""
    mesh = home / f"{bad}.obj"
    mesh.write_text(f"v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 {bad}\nv 0 0 1\nf 1 2 3\nf 1 2 4\nf 1 3 5\nf 2 3 5\n")
    with pytest.raises(SceneError, match="vertex 4 \\(of 5\\) has a non-finite coordinate"):
        import_scene(mesh, "bad", "m", (0, 0, 0, 0, 0, 0), (0.3, 0, 0.1))


def test_a_fifo_is_refused_not_waited_on(home):
    import os

    os.mkfifo(home / "pipe.stl")
    with pytest.raises(SceneError, match="is a fifo, not a regular file"):
        import_scene(home / "pipe.stl", "bad", "m", (0, 0, 0, 0, 0, 0), (0.3, 0, 0.1))


def test_wrong_units_are_refused_or_warned(home):
    """A ring 120 mm across declared as metres is 120 m: no lab setup, refused in one line (issue 35, item 17);
    one declared as mm that is really in metres (0.12 mm) only looks odd, and is warned about."""
    mesh = _ring(home / "ring.stl")
    with pytest.raises(SceneError, match="120.0 m across in m: not a lab setup.*is it in mm"):
        import_scene(mesh, "big", "m", (0, 0, 0, 0, 0, 0), (0.3, 0, 0.2))
    tiny = home / "tiny.stl"
    trimesh.load(mesh).apply_scale(1e-3).export(tiny)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            import_scene(tiny, "tiny", "mm", (300, 0, 0, 0, 0, 0), (300, 0, 100))
        except SceneError:
            pass  # a part of 0.12 mm may also decompose into nothing: the warning came first
    assert any("is it in m?" in str(w.message) for w in caught)


@pytest.mark.slow  # a subprocess or a long simulation: not in the quick loop
def test_scene_import_cli(home):
    mesh = _ring(home / "ring.stl")
    p = subprocess.run([sys.executable, "-m", "magtwin", "scene", "import", str(mesh), "--name", "ring", "--units",
                        "mm", "--pose", "300", "0", "60", "0", "0", "0", "--sample", "300", "0", "150"],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert "--scene ring" in p.stdout
    p = subprocess.run([sys.executable, "-m", "magtwin", "scene", "import", str(home / "nope.stl"), "--name", "x",
                        "--units", "mm", "--sample", "0", "0", "1"], capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and "does not exist" in p.stderr and len(p.stderr.strip().splitlines()) == 1


def test_import_refuses_what_would_break_later_commands(home):
    ring = _ring(home / "ring.stl")
    with pytest.raises(SceneError, match="built-in scene"):
        import_scene(ring, "confocal", "mm", (300, 0, 60, 0, 0, 0), (300, 0, 150))
    with pytest.raises(SceneError, match="sample point is inside"):
        import_scene(ring, "ring", "mm", (300, 0, 60, 0, 0, 0), (346.98, 17.10, 60))  # in the ring's wall
    with pytest.raises(SceneError, match="above the table"):
        import_scene(ring, "ring", "mm", (300, 0, 60, 0, 0, 0), (300, 0, -5))
    flat = np.array([[0.3, 0, 0.05], [0.4, 0, 0.05], [0.3, 0.1, 0.05], [0.4, 0.1, 0.05]])  # a part MuJoCo cannot hull
    cube = trimesh.creation.box((0.05, 0.05, 0.05)).vertices + [0.3, 0.2, 0.03]
    import twin.model.scenes as scenes

    original = scenes.decompose
    try:
        scenes.decompose = lambda v, f, **kw: [flat]
        with pytest.raises(SceneError, match="no solid part"):
            import_scene(ring, "flat", "mm", (300, 0, 61, 0, 0, 0), (300, 0, 150))
        scenes.decompose = lambda v, f, **kw: [flat, cube]
        with warnings.catch_warnings(record=True):
            result = import_scene(ring, "mixed", "mm", (300, 0, 62, 0, 0, 0), (300, 0, 150))
        assert result.n_parts == 1 and any("degenerate" in n for n in result.warnings)
        Twin(Setup(scene="mixed"))  # and the scene works afterwards
    finally:
        scenes.decompose = original
    theirs = home / "home" / "scenes" / "lab.xml"
    theirs.parent.mkdir(parents=True, exist_ok=True)
    theirs.write_text("<mujoco/>")  # a colleague's hand-written scene
    with pytest.raises(SceneError, match="did not write it"):
        import_scene(ring, "lab", "mm", (300, 0, 60, 0, 0, 0), (300, 0, 150))
    assert theirs.read_text() == "<mujoco/>"
    assert sorted(p.name for p in theirs.parent.iterdir()) == ["lab.xml", "mixed.xml"]  # nothing half-written


def test_a_sensor_inside_an_obstacle_is_refused(home):
    from twin.bench.setup import SensorPose
    from twin.core.errors import ConfigError

    with pytest.raises(ConfigError, match="inside stage"):
        Twin(Setup(scene="confocal", sensor=SensorPose(position_m=(0.36, 0.0, 0.09))))


@pytest.mark.parametrize("setup_toml, says", [
    ("[base]\nxy_mm = [1900, 0]\n", "from the arm's shoulder, beyond the"),
    ("[setup]\nscene = \"confocal\"\n[base]\nxy_mm = [380, 80]\n", "mm inside stage_6"),
    ("[background]\nfield_mT = [1e300, 0, 0]\n", "background.field_mT.0: input should be less than or equal to 100"),
    ("[sensor]\nrpy_deg = [1e20, 0, 0]\n", "sensor.rpy_deg.0: input should be less than or equal to 360"),
    ("[sensor]\nposition_mm = [0, 0, 50]\n", "inside base_link"),
])
def test_nonsense_setups_are_refused_with_one_line(tmp_path, setup_toml, says):
    """What an adversarial run found accepted: a base 1.9 m away or inside the microscope, a background of 1e300 T,
    sensor angles of 1e20 deg, a sensor inside the robot's base."""
    from twin.bench.setup_file import SetupOptions, build_setup
    from twin.core.errors import ConfigError

    path = tmp_path / "setup.toml"
    path.write_text(setup_toml)
    with pytest.raises(ConfigError, match=re.escape(says)):
        Twin(build_setup(SetupOptions(setup_file=str(path)))[0])


def test_a_background_or_sensor_angle_beyond_any_lab_is_refused_from_python_too():
    from twin.bench.setup import SensorPose
    from twin.core.errors import ConfigError

    with pytest.raises(ConfigError, match="at most 100 mT"):
        Setup(background_T=(1e300, 0.0, 0.0))
    with pytest.raises(ConfigError, match=r"within \[-360, 360\]"):
        SensorPose(rpy_rad=(1e20, 0.0, 0.0))
