"""A new magnet shape is one module and one registration: a sphere, defined here and registered for the test
only, gives magpylib's own ``Sphere`` field on the twin, from the command line, and on the plugin's Python
fallback (the plugin has no kernel for it)."""
import json
import math

import numpy as np
import pytest

from twin.bench.shapes import SHAPES, shape_of
from twin.bench.shapes.base import MagnetShape
from twin.core.errors import MagnetSpecError
from twin.core.lazy import lazy_module

magpy = lazy_module("magpylib")


class Sphere(MagnetShape):
    """A sphere of ``diameter_m``, magnetised along tool x (axial) or across it (diametric)."""

    name = "sphere"
    file_keys = {"diameter_mm": "diameter_m"}
    axisymmetric = True

    @classmethod
    def check(cls, m) -> None:
        if m.size_m is not None:
            raise MagnetSpecError("a sphere has a diameter, not size_mm")

    @classmethod
    def outer_volume_m3(cls, m) -> float:
        return math.pi * m.diameter_m**3 / 6

    @classmethod
    def extent_x_m(cls, m) -> float:
        return m.diameter_m

    @classmethod
    def lateral_radius_m(cls, m) -> float:
        return m.diameter_m / 2

    @classmethod
    def sources(cls, m, J, centre) -> list[tuple]:
        return [(centre, np.eye(3), (m.diameter_m,), np.asarray(J, float))]

    @classmethod
    def field(cls, observers, dimensions, polarizations) -> np.ndarray:
        return magpy.func.sphere_field(field="B", observers=observers, diameters=dimensions[:, 0],
                                       polarizations=polarizations)

    @classmethod
    def volumes(cls, dimensions) -> np.ndarray:
        return np.pi * dimensions[:, 0] ** 3 / 6

    @classmethod
    def geom(cls, m):
        return "sphere", [m.diameter_m / 2, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]


SPHERE_TOOL = '[magnet]\nshape = "sphere"\ndiameter_mm = 20\nhole = "none"\ngrade = "N42"\n'


@pytest.fixture
def sphere(monkeypatch):
    monkeypatch.setitem(SHAPES, "sphere", Sphere)
    return Sphere


def _reference_B(twin, q):
    """magpylib's object API: a Sphere at the magnet site's pose, its polarization turned into the world."""
    state = twin.state(q)
    pos, rot = state.magnet_pos, state.magnet_rot
    tool = twin.setup.tool
    J_world = rot @ (tool.magnet.polarization_T * tool.polarization_direction)
    sphere = magpy.magnet.Sphere(polarization=J_world, diameter=tool.magnet.diameter_m, position=pos)
    return sphere.getB(twin.sensor_pos)


def test_a_registered_sphere_is_magpylibs_sphere_on_the_python_path(sphere):
    import tomllib

    from twin import Setup, Twin
    from twin.bench.config import parse_tool

    tool = parse_tool(tomllib.loads(SPHERE_TOOL))
    assert tool.magnet.shape == "sphere" and tool.magnet.volume_m3 == pytest.approx(math.pi * 0.02**3 / 6)
    twin = Twin(Setup(tool=tool))
    assert twin.engine == "python"  # no plugin kernel for a sphere: the Python fallback, whatever is built
    rng = np.random.default_rng(4)
    for q in rng.uniform(-0.8, 0.8, (4, 6)):
        B = twin.state(q).B_world
        assert np.allclose(B, _reference_B(twin, q), rtol=1e-10, atol=1e-12)
    assert abs(np.linalg.norm(twin.state(np.zeros(6)).B_world)) > 1e-6  # a real field, not zeros twice


def test_the_sphere_from_the_command_line(sphere, tmp_path, capsys):
    from magtwin.cli import main
    from twin import Setup, Twin
    from twin.bench.config import load_tool

    path = tmp_path / "sphere.toml"
    path.write_text(SPHERE_TOOL)
    assert main(["info", "--tool", str(path), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    info = summary["tool"]
    assert summary["field_engine"] == "python"
    assert info["magnet_shape"] == "sphere" and info["magnet_diameter_mm"] == pytest.approx(20.0)
    J = 1.30  # N42
    assert info["magnet_moment_Am2"] == pytest.approx(J / 1.25663706127e-6 * math.pi * 0.02**3 / 6, rel=1e-5)
    q_deg = [10, 20, -30, 5, -40, 15]
    assert main(["field", "--tool", str(path), "--joints", *map(str, q_deg), "--json"]) == 0
    field = json.loads(capsys.readouterr().out)
    twin = Twin(Setup(tool=load_tool(path)))
    B_world_mT = _reference_B(twin, np.radians(q_deg)) * 1e3
    B_sensor_mT = twin.sensor_rot.T @ B_world_mT
    assert np.allclose(field["B_sensor_mT"], B_sensor_mT, atol=1e-6)
    if summary["plugin_library"] is not None:  # the plugin is built, yet a sphere's model cannot carry it
        assert "no kernel for a sphere" in summary["plugin_unavailable"]
        assert main(["export-model", "--tool", str(path), "--out", str(tmp_path / "model")]) == 2
        assert "no kernel for a sphere magnet" in capsys.readouterr().err


def test_an_unknown_shape_is_one_line_naming_the_known_ones(tmp_path, capsys):
    from magtwin.cli import main

    path = tmp_path / "egg.toml"
    path.write_text('[magnet]\nshape = "egg"\n')
    assert main(["info", "--tool", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and ", ".join(SHAPES) in err and "'egg'" in err


def test_the_built_in_shapes_are_registered_and_the_plugin_knows_them():
    assert set(SHAPES) >= {"cylinder", "cuboid"}
    assert shape_of("cylinder").plugin_kind == 0 and shape_of("cuboid").plugin_kind == 1
    with pytest.raises(MagnetSpecError, match=", ".join(SHAPES)):
        shape_of("sphere")
