"""Transverse magnets on the wrist roll: a cuboid bar or a diametric cylinder, magnetised across tool x. The
field is checked against magpylib's object API, the roll IK against forward kinematics, the symmetry the sweep
rests on against the twin, and the sweep against its acceptance (270 deg with joint 6 alone)."""
import json
import subprocess
import sys

import magpylib as magpy
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from magtwin.jobs import twin as twin_jobs
from magtwin.jobs.sweep import sweep
from twin.bench.config import load_tool, parse_tool
from twin.bench.setup import Setup
from twin.core.errors import ConfigError
from twin.design import FieldDesigner
from twin.field.sources import ToolField
from twin.field.targets import direction
from twin.kinematics.pose_ik import PoseIK
from twin.model.twin import Twin

BAR = {"shape": "cuboid", "size_mm": [20.0, 30.0, 20.0]}
BAR_Z = {"shape": "cuboid", "size_mm": [15.0, 20.0, 30.0], "magnetisation_axis": "z", "polarity": "away"}
DIAMETRIC = {"magnetisation": "diametric", "hole": "none", "diameter_mm": 25.0, "length_mm": 20.0}


def _tool(magnet):
    return parse_tool({"magnet": magnet})


def _random_poses(rng, n):
    pos = rng.uniform(-0.02, 0.02, (n, 3))
    rot = Rotation.random(n, random_state=rng).as_matrix()
    obs = pos + rng.normal(size=(n, 3)) * rng.uniform(0.03, 0.3, (n, 1))
    return obs, pos, rot


@pytest.mark.parametrize("magnet, make_reference", [
    (BAR, lambda t: magpy.magnet.Cuboid(dimension=np.array(t.magnet.size_m),
                                         polarization=t.magnet.polarization_T * t.polarization_direction)),
    (BAR_Z, lambda t: magpy.magnet.Cuboid(dimension=np.array(t.magnet.size_m),
                                           polarization=t.magnet.polarization_T * t.polarization_direction)),
    # magpylib's cylinder axis is its z: turned onto tool x, its polarization given in its own frame
    (DIAMETRIC, lambda t: magpy.magnet.Cylinder(dimension=(t.magnet.diameter_m, t.magnet.length_m),
                                                 polarization=Rotation.from_euler("y", -90, degrees=True).apply(
                                                     t.magnet.polarization_T * t.polarization_direction),
                                                 orientation=Rotation.from_euler("y", 90, degrees=True))),
])
def test_the_field_matches_magpylibs_magnet_objects(magnet, make_reference, rng):
    tool = _tool(magnet)
    field = ToolField.from_tool(tool)
    obs, pos, rot = _random_poses(rng, 200)
    ours = field.world(obs, pos, rot)
    ref = np.empty_like(ours)
    for i in range(len(obs)):
        source = make_reference(tool)
        source.rotate(Rotation.from_matrix(rot[i]), anchor=0)
        source.move(pos[i])
        ref[i] = source.getB(obs[i])
    np.testing.assert_allclose(ours, ref, rtol=1e-9, atol=1e-13)
    assert np.all(np.linalg.norm(ref, axis=1) > 1e-7)


@pytest.mark.parametrize("magnet", [BAR, BAR_Z, {**DIAMETRIC, "hole": "radial"}])
def test_the_plugin_gives_the_python_field(magnet, rng):
    from twin.field.plugin import plugin_library

    if plugin_library() is None:
        pytest.skip("no compiler: the field plugin is not built here")
    setup = Setup(tool=_tool(magnet))
    plugin, python = Twin(setup), Twin(setup, field_model="exact")
    python.engine = "python"
    lo, hi = plugin.planning_range.T
    Q = rng.uniform(lo, hi, (300, 6))
    # magpylib's diametric cylinder drifts to ~2e-8 relative far away (docs/field.md section 7): the plugin's is
    # the more accurate there; everything else agrees to 1e-9
    rtol = 5e-8 if magnet.get("magnetisation") == "diametric" else 1e-9
    np.testing.assert_allclose(plugin.states(Q).B_sensor, python.states(Q).B_sensor, rtol=rtol, atol=1e-15)


def test_the_tool_file_and_info_describe_the_magnet():
    tool = load_tool(str(_asset("tools", "transverse_bar.toml")))
    assert tool.magnet.shape == "cuboid" and tool.transverse
    assert tool.mass_kg == pytest.approx(7500 * 0.02 * 0.03 * 0.02 + tool.holder.mass_kg)
    info = subprocess.run([sys.executable, "-m", "magtwin", "info", "--tool", str(_asset("tools", "transverse_bar.toml")),
                           "--json"], capture_output=True, text=True, timeout=120)
    assert info.returncode == 0, info.stderr
    t = json.loads(info.stdout)["tool"]
    assert t["magnet_shape"] == "cuboid" and t["polarization_tool"] == [0.0, 1.0, 0.0]
    assert t["magnet_offset_mm"] == pytest.approx(5.0 + 40.0 + 10.0)
    assert _tool(BAR_Z).polarization_direction.tolist() == [0.0, 0.0, -1.0]
    assert _tool(DIAMETRIC).polarization_direction.tolist() == [0.0, 1.0, 0.0]


def _asset(*parts):
    from twin.core.assets import asset

    return asset(*parts)


@pytest.mark.parametrize("magnet, says", [
    ({"shape": "cuboid"}, "size_mm"),
    ({"shape": "cuboid", "size_mm": [20, 20]}, "3 finite edges"),
    ({"size_mm": [20, 20, 20]}, "for a cylinder"),
    ({"shape": "cuboid", "size_mm": [20, 20, 20], "hole": "radial"}, "no fixing hole"),
    ({"shape": "cuboid", "size_mm": [20, 20, 20], "diameter_mm": 10}, "not diameter_mm"),
    ({"shape": "cuboid", "size_mm": [20, -1, 20]}, "positive"),
    ({"shape": "cuboid", "size_mm": [60, 60, 60]}, "payload"),
    ({"magnetisation": "radially"}, "axial' or 'diametric"),
])
def test_a_bad_transverse_magnet_is_refused_in_one_line(magnet, says):
    with pytest.raises(ConfigError, match=says) as err:
        _tool(magnet)
    assert "\n" not in str(err.value)


@pytest.fixture(scope="module")
def bar_twin():
    return Twin(Setup(tool=_tool(BAR)))


def test_the_roll_ik_points_the_moment_where_asked(bar_twin, rng):
    ik = PoseIK(bar_twin)
    p_tool = bar_twin.setup.tool.polarization_direction
    solved = 0
    for _ in range(40):
        axis = direction(rng.uniform(-0.3, 1.2), rng.uniform(-1.0, 1.0))
        moment = np.cross(axis, rng.normal(size=3))
        moment /= np.linalg.norm(moment)
        centre = bar_twin.sensor_pos - rng.uniform(0.06, 0.12) * axis
        sol = ik.solve(centre, axis, moment=moment)
        if not sol.ok:
            continue
        solved += 1
        state = bar_twin.state(sol.q)
        np.testing.assert_allclose(state.magnet_pos, centre, atol=1e-8)
        np.testing.assert_allclose(state.magnet_rot[:, 0], axis, atol=1e-8)
        np.testing.assert_allclose(state.magnet_rot @ p_tool, moment, atol=1e-8)
    assert solved >= 10


def test_on_the_tool_axis_the_field_opposes_the_moment_at_any_roll(bar_twin, rng):
    """The symmetry the sweep rests on: the sensor on the tool axis sees -m^ |B(r)| whatever joint 6 is."""
    ik = PoseIK(bar_twin)
    axis = np.array([0.0, 0.0, -1.0])
    sol = ik.solve(bar_twin.sensor_pos - 0.08 * axis, axis)
    assert sol.ok
    lo, hi = bar_twin.planning_range[5]
    Q = np.repeat(sol.q[None], 25, axis=0)
    Q[:, 5] = np.linspace(lo, hi, 25)
    s = bar_twin.states(Q)
    moments = np.einsum("nij,j->ni", s.magnet_rot, bar_twin.setup.tool.polarization_direction)
    B = s.B_world / np.linalg.norm(s.B_world, axis=1, keepdims=True)
    np.testing.assert_allclose(B, -moments, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(s.B_world, axis=1), np.linalg.norm(s.B_world[0]), rtol=1e-9)
    # far out, the dipole's equatorial field, -mu0 m / (4 pi r^3)
    m = bar_twin.setup.tool.moment_Am2 * bar_twin.setup.tool.polarization_direction
    far = bar_twin.field.world(np.array([0.3, 0.0, 0.0]), np.zeros(3), np.eye(3))[0]
    np.testing.assert_allclose(far, -1.25663706127e-6 * m / (4 * np.pi * 0.3**3), rtol=3e-3)


@pytest.mark.parametrize("scene", ["free", "confocal"])
def test_field_design_covers_the_octant_with_a_transverse_magnet(scene, rng):
    twin = Twin(Setup(scene=scene, tool=_tool(BAR)))
    designer = FieldDesigner(twin)
    for _ in range(6):
        B = 5e-3 * direction(rng.uniform(0, np.pi / 2), rng.uniform(0, np.pi / 2))
        d = designer.design("field-ik", B)
        assert d.ok and d.within_tolerance
        np.testing.assert_allclose(twin.state(d.q).B_sensor, B, atol=0.05e-3)
    assert "axially magnetised" in designer.design("replace", B).reason


def test_the_paper_scans_refuse_a_transverse_magnet_in_one_line():
    setup = Setup(tool=_tool(BAR))
    for job in (lambda: twin_jobs.scan(setup, field_T=5e-3), lambda: twin_jobs.collisions(setup, field_T=5e-3)):
        with pytest.raises(ConfigError, match="axially magnetised") as err:
            job()
        assert "\n" not in str(err.value)


def test_a_ramp_with_a_bar_on_its_equator_keeps_direction_and_magnitude():
    """The ramp's direction is the field's; the bar sits across it, a tilt raising |B| back to the target."""
    from twin.studies.ramp import run_ramp

    twin = Twin(Setup(tool=_tool(BAR)))
    n = direction(0.0, 0.0)
    steps = run_ramp(twin, n, np.linspace(1e-3, 10e-3, 10))
    assert all(s.reachable_distance_only for s in steps)
    assert max(s.tilt_assisted_error_T for s in steps) < 0.005e-3
    assert max(s.distance_only_error_T for s in steps) > 0.05e-3  # the lattice error the tilt removes
    assert np.degrees(max(s.tilt_direction_error_rad for s in steps)) < 0.2
    assert all(s.tilt_rad > 0 for s in steps if s.distance_only_error_T > 1e-9)


def test_a_270_degree_sweep_with_joint_6_alone_beside_whole_arm_motion(tmp_path):
    result = sweep(Setup(tool=_tool(BAR)), field_T=5e-3, plane="xy", range_deg=(-220.0, 50.0), step_deg=10.0,
                   out=tmp_path / "sweep")
    s = result.summary
    assert s["n_steps"] == s["n_reached"] == 28 and s["n_designed_steps"] == 0
    assert s["n_segments"] == 1 and s["joint6_only_within_segments"]
    assert s["max_angle_error_deg"] <= 1.0 and s["max_amplitude_error_mT"] <= 0.1
    c = s["cylinder"]
    assert c["n_reached"] == 28 and c["max_angle_error_deg"] <= 1.0
    assert s["arm_seconds"] < c["arm_seconds"]  # simulated motion time: joint 6 alone beats whole-arm moves
    rows = (tmp_path / "sweep" / "sweep.csv").read_text().splitlines()
    assert len(rows) == 1 + 2 * 28
    plan = json.loads((tmp_path / "sweep" / "plan.json").read_text())
    q = np.array([w["q_rad"] for w in plan["waypoints"][1:]])
    np.testing.assert_allclose(np.ptp(q[:, :5], axis=0), 0, atol=1e-9)
    assert np.degrees(np.ptp(q[:, 5])) == pytest.approx(270.0, abs=1e-6)


def test_a_full_turn_is_the_roll_and_whole_arm_moves_for_the_rest():
    s = sweep(Setup(tool=_tool(BAR)), field_T=5e-3, plane="xy", range_deg=(-180.0, 170.0), step_deg=10.0).summary
    assert s["n_reached"] == s["n_steps"] == 36
    assert 0 < s["n_designed_steps"] <= 8  # joint 6's dead sector (~70 deg) by whole-arm poses
    assert s["max_angle_error_deg"] <= 1.0


def test_a_sweep_refuses_an_axial_magnet_and_bad_ranges():
    with pytest.raises(ConfigError, match="transverse magnet"):
        sweep(Setup(), range_deg=(0.0, 90.0))
    for bad in ((10.0, 10.0), (0.0, 400.0)):
        with pytest.raises(ConfigError, match="A0 < A1"):
            sweep(Setup(tool=_tool(BAR)), range_deg=bad)
    with pytest.raises(ConfigError, match="--step-deg 90 is larger than the range 0..20 deg"):
        sweep(Setup(tool=_tool(BAR)), range_deg=(0.0, 20.0), step_deg=90.0)


def test_the_vector_magnet_sets_fields_with_a_bar_through_the_wrist_roll(rng):
    import magtwin

    with magtwin.VectorMagnet("sim", setup=Setup(tool=_tool(BAR))) as magnet:
        for _ in range(3):
            B = 5e-3 * direction(rng.uniform(0, np.pi / 2), rng.uniform(0, np.pi / 2))
            result = magnet.set_field(B)
            np.testing.assert_allclose(magnet.twin.state(result.q_rad).B_sensor, B, atol=0.1e-3)  # at the measured joints
            assert result.angle_error_deg <= 0.5
