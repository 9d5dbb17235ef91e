"""The field plugin (twin/field/native/magnet_field.c) against magpylib on many random cases, against a 50-digit
evaluation where double precision cancels, against the twin's Python path along a trajectory, in plain MuJoCo
from an exported model, and the Python fallback without a compiler."""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from twin.bench.shapes import shape_of
from twin.field.plugin import KIND_DIPOLE, plugin_library, source_records
from twin.field.sources import ToolField

KIND_CYLINDER, KIND_CUBOID = shape_of("cylinder").plugin_kind, shape_of("cuboid").plugin_kind

pytestmark = pytest.mark.skipif(plugin_library() is None, reason="the field plugin is not built here (no compiler)")
MAGTWIN = [sys.executable, "-m", "magtwin"]


def _points(rng, size, n, axis):
    """n observers around a source of this size: anywhere from 1 mm to 1 m, on its axis (a unit vector), around
    its rim, inside."""
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    out = u * 10 ** rng.uniform(-3, 0, (n, 1))
    kind = rng.integers(0, 4, n)
    on_axis = kind == 1
    out[on_axis] = np.outer(rng.choice([-1, 1], on_axis.sum()) * 10 ** rng.uniform(-3, 0, on_axis.sum()), axis)
    rim = kind == 2
    out[rim] = u[rim] * size * rng.uniform(0.4, 1.2, (rim.sum(), 1))
    inside = kind == 3
    out[inside] = rng.uniform(-0.45, 0.45, (inside.sum(), 3)) * size
    return out


def _random_tool_field(rng):
    from twin.bench.config import load_tool

    d, length = rng.uniform(8, 30), rng.uniform(5, 30)
    hole = rng.choice(["none", "axial", "radial"])
    magnet = {"diameter_mm": d, "length_mm": length, "count": int(rng.integers(1, 3)), "hole": hole}
    if hole != "none":
        magnet["hole_diameter_mm"] = rng.uniform(1.5, 0.4 * min(d, length))
    return ToolField.from_tool(load_tool(None, overrides={"magnet": magnet}))


def _relative(a, b):
    n = np.linalg.norm(b, axis=1)
    keep = n > 1e-6  # where |B| > 1 uT
    return np.linalg.norm(a - b, axis=1)[keep] / n[keep]


def test_a_hundred_thousand_random_cases_agree_with_magpylib():
    """Tools (stacks, axial and radial holes), axial cylinders, cuboids, dipoles: 1e-9 where |B| > 1 uT. A radial
    hole is a diametrically magnetised cylinder, whose closed form magpylib evaluates in double precision: beyond
    0.3 m (over a hundred hole radii) that drifts by up to 2e-8 of |B| (the next test measures it against a
    50-digit evaluation, which the plugin matches), so there the comparison stops at 0.3 m."""
    import magpylib as magpy
    from field_reference import Probe

    from twin.bench.magnet import MU0

    rng = np.random.default_rng(20261216)
    worst, cases = 0.0, 0
    for k in range(120):
        if k < 45:  # a tool: the Python path (magpylib) is the reference
            field = _random_tool_field(rng)
            size = float(field.sources.dimensions.max())
            pts = _points(rng, size, 1000, np.array([1.0, 0, 0]))
            if np.any(field.sources.polarizations[:, :2] != 0):  # a radial hole
                pts = pts[np.linalg.norm(pts, axis=1) < 0.3]
            ref = field.world(pts, np.zeros((len(pts), 3)), np.broadcast_to(np.eye(3), (len(pts), 3, 3)))
            records = source_records(field)
        else:
            kind = (KIND_CYLINDER, KIND_CUBOID, KIND_DIPOLE)[k % 3]
            dim = rng.uniform(0.002, 0.05, 3)
            J = rng.normal(size=3)
            if kind == KIND_CYLINDER:
                J[:2] = 0  # axial here; diametral parts are in the tools and in the next test
                src = magpy.magnet.Cylinder(dimension=dim[:2], polarization=J)
            elif kind == KIND_CUBOID:
                src = magpy.magnet.Cuboid(dimension=dim, polarization=J)
            else:
                src = magpy.misc.Dipole(moment=J)
                J = MU0 / (4 * np.pi) * J
            records = np.concatenate([[kind], np.zeros(3), np.eye(3).ravel(), dim, J])
            pts = _points(rng, float(dim.max()), 1000, np.array([0, 0, 1.0]))
            ref = src.getB(pts)
        got = Probe(records).field(pts)
        assert np.all(np.isfinite(got))
        rel = _relative(got, ref)
        cases += len(rel)
        worst = max(worst, rel.max())
    assert cases >= 100_000
    assert worst <= 1e-9, worst


def test_the_diametral_far_field_is_exact_where_double_precision_cancels():
    """Beyond 2.5 bounding radii the plugin integrates the surface charge instead of the closed form; a 50-digit
    evaluation of the closed form agrees with it, and shows how far magpylib's own double precision drifts."""
    import magpylib as magpy
    from field_reference import Probe, diametral_reference

    rng = np.random.default_rng(3)
    worst_plugin, worst_magpylib = 0.0, 0.0
    for _ in range(6):
        D, H = rng.uniform(0.002, 0.02, 2)
        J = np.array([*rng.normal(size=2), 0.0])
        probe = Probe(np.concatenate([[KIND_CYLINDER], np.zeros(3), np.eye(3).ravel(), [D, H, 0], J]))
        u = rng.normal(size=(40, 3))
        pts = u / np.linalg.norm(u, axis=1, keepdims=True) * max(D, H) * 10 ** rng.uniform(0, 1.7, (40, 1))
        pts = pts[np.hypot(pts[:, 0], pts[:, 1]) > 0.06 * D / 2]
        ref = np.array([diametral_reference(D, H, J, p) for p in pts])
        worst_plugin = max(worst_plugin, _relative(probe.field(pts), ref).max())
        mp = magpy.magnet.Cylinder(dimension=(D, H), polarization=J).getB(pts)
        worst_magpylib = max(worst_magpylib, _relative(mp, ref).max())
    assert worst_plugin <= 1e-10, worst_plugin
    assert worst_magpylib > worst_plugin  # the closed form in double precision is the less accurate one here


def test_the_twin_reads_the_same_field_through_the_plugin_as_through_magpylib():
    from twin import Setup, Twin

    twin = Twin(Setup(scene="confocal"))
    assert twin.engine == "plugin"
    a, b = np.random.default_rng(0).uniform(*twin.planning_range.T, (2, 6))
    Q = a + np.linspace(0, 1, 1000)[:, None] * (b - a)
    plugin = twin.states(Q)
    twin.engine = "python"
    python = twin.states(Q)
    assert np.abs(plugin.B_sensor - python.B_sensor).max() <= 1e-12
    assert np.abs(plugin.B_world - python.B_world).max() <= 1e-12
    np.testing.assert_allclose(plugin.magnet_pos, python.magnet_pos, atol=1e-12)


def test_an_exported_model_gives_magtwin_field_in_plain_mujoco(tmp_path):
    q = [0.3, 0.2, -0.4, 0.2, -1.0, 0.0]
    out = subprocess.run([*MAGTWIN, "export-model", "--scene", "confocal", "--out", str(tmp_path / "m"), "--json"],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    library = Path(json.loads(out.stdout)["plugin_library"])
    assert library.parent == tmp_path / "m" and library.is_file()  # the folder travels with its plugin
    assert library.name in (tmp_path / "m" / "README.md").read_text()
    (tmp_path / "elsewhere").mkdir()
    code = ("import json, pathlib, sys, mujoco\n"  # plain MuJoCo: the libraries found in the folder, then the model
            f"folder = pathlib.Path({str(tmp_path / 'm')!r})\n"
            "for lib in sorted(folder.glob('*.so')) + sorted(folder.glob('*.dylib')) + sorted(folder.glob('*.dll')):\n"
            "    mujoco.mj_loadPluginLibrary(str(lib))\n"
            "m = mujoco.MjModel.from_xml_path(str(folder / 'model.xml')); d = mujoco.MjData(m)\n"
            f"d.qpos[:6] = {q!r}; mujoco.mj_forward(m, d)\n"
            "print(json.dumps([list(d.sensor('B_sensor').data), list(d.sensor('B_world').data)]))")
    plain = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                           cwd=tmp_path / "elsewhere")
    assert plain.returncode == 0, plain.stderr
    B_sensor, B_world = json.loads(plain.stdout)
    field = subprocess.run([*MAGTWIN, "field", "--scene", "confocal", "--rad", "--joints", *map(str, q), "--json"],
                           capture_output=True, text=True, timeout=120)
    expected = json.loads(field.stdout)
    np.testing.assert_allclose(np.array(B_sensor) * 1e3, expected["B_sensor_mT"], atol=1e-6)
    np.testing.assert_allclose(np.array(B_world) * 1e3, expected["B_world_mT"], atol=1e-6)


def test_a_bad_plugin_configuration_is_refused_not_crashed():
    from field_reference import Probe

    with pytest.raises(Exception):
        Probe(np.concatenate([[7], np.zeros(18)]))  # kind 7 does not exist


def test_a_library_is_keyed_by_its_source_and_mujoco_version(monkeypatch, tmp_path):
    import twin.field.plugin as fp

    compiler = fp._compiler()
    here = fp._cache_dir(compiler)
    changed = tmp_path / "magnet_field.c"
    changed.write_bytes(fp.SOURCE.read_bytes() + b"\n// changed\n")
    monkeypatch.setattr(fp, "SOURCE", changed)
    assert fp._cache_dir(compiler) != here
    assert fp.mujoco.__version__ in here.name


@pytest.mark.slow  # a subprocess or a long simulation: not in the quick loop
def test_without_a_compiler_everything_runs_on_the_python_path(tmp_path):
    """A fresh cache and no compiler: info says python, and the paper's rehearsal runs (on the ideal bench in free
    space: the real bench's longer calibration adds nothing to what this checks)."""
    env = {**os.environ, "MAGTWIN_HOME": str(tmp_path / "home"), "CC": str(tmp_path / "no-such-compiler")}
    info = subprocess.run([*MAGTWIN, "info", "--json"], capture_output=True, text=True, env=env, timeout=120)
    assert info.returncode == 0, info.stderr
    summary = json.loads(info.stdout)
    assert summary["field_engine"] == "python" and summary["plugin_library"] is None
    assert "compiler" in summary["plugin_unavailable"]
    assert summary["ik_engine"] == "python" and "compiler" in summary["ik_unavailable"]
    rehearsal = subprocess.run([*MAGTWIN, "rehearse", "--bench", "ideal", "--scene", "free", "--out",
                                str(tmp_path / "r")], capture_output=True, text=True, env=env, timeout=600)
    assert rehearsal.returncode == 0, rehearsal.stderr
    assert not (tmp_path / "home" / "cache" / "plugin").exists() and not (tmp_path / "home" / "cache" / "ik").exists()


def test_the_sim_arm_reads_the_plugin_sensor_the_twin_predicts():
    from bridge.links.sim import SimRobot
    from twin import Twin

    robot, twin = SimRobot(), Twin()
    robot.move_joints([0.2, 0.1, -0.5, 0.1, -0.8, 0.0], 0.5)
    np.testing.assert_allclose(robot.field_T(), twin.state(robot.joints()).B_sensor, atol=1e-12)
