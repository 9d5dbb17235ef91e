"""The gradient tensor and the spread over a sample, checked against plain magpylib objects and physics.

The second method is magpylib's object API (one magnet object per solid, posed with scipy rotations, summed in a
Collection), differentiated by central differences: nothing of twin.field.sources' frame handling or kernels.
"""
from __future__ import annotations

import numpy as np
import pytest

magpy = pytest.importorskip("magpylib")
from scipy.spatial.transform import Rotation  # noqa: E402

from twin.bench.magnet import MagnetSpec, ToolSpec  # noqa: E402
from twin.field.gradient import dipole_gradient, field_gradient, in_frame  # noqa: E402
from twin.field.quality import MagnetPoses, sample_spread, sensor_field, sensor_gradient  # noqa: E402
from twin.field.sample import GAMMA_NV_HZ_PER_T, cube_offsets, spread_of  # noqa: E402
from twin.field.sources import ToolField, dipole_field  # noqa: E402

OBJECTS = {"cylinder_field": magpy.magnet.Cylinder, "cuboid_field": magpy.magnet.Cuboid}

TOOLS = {
    "cylinder, radial hole": ToolSpec(),
    "cylinder, axial bore": ToolSpec(magnet=MagnetSpec(hole="axial", hole_diameter_m=0.008)),
    "cylinder, no hole, stack of 3": ToolSpec(magnet=MagnetSpec(hole="none", diameter_m=0.02, length_m=0.01), count=3),
    "cylinder, away": ToolSpec(magnet=MagnetSpec(hole="none"), polarity="away"),
    "diametric cylinder": ToolSpec(magnet=MagnetSpec(hole="none", magnetisation="diametric")),
    "cuboid bar": ToolSpec(magnet=MagnetSpec(shape="cuboid", size_m=(0.02, 0.03, 0.02), hole="none")),
    "cuboid stack along z": ToolSpec(magnet=MagnetSpec(shape="cuboid", size_m=(0.01, 0.02, 0.02), hole="none",
                                                       magnetisation_axis="z"), count=2),
}


def magpylib_collection(field: ToolField, pos, rot):
    """The tool's solids as magpylib objects at one magnet pose (pos (3,), rot (3, 3))."""
    s = field.sources
    cls = OBJECTS[s.shape.kernel]
    parts = [cls(dimension=dim, polarization=pol, position=pos + rot @ x, orientation=Rotation.from_matrix(rot @ Rk))
             for x, Rk, dim, pol in zip(s.positions, s.rotations, s.dimensions, s.polarizations)]
    return magpy.Collection(*parts)


def magpylib_gradient(collection, point, frame, h):
    """Central differences of plain magpylib, B and x in ``frame`` (3, 3): G[i, j] = dB_i / dx_j."""
    G = np.empty((3, 3))
    for j in range(3):
        step = frame[:, j] * h
        G[:, j] = frame.T @ (collection.getB(point + step) - collection.getB(point - step)) / (2 * h)
    return G


def random_poses(rng, n, distance=(0.04, 0.25)):
    """n magnet poses around the origin at random distances and orientations, and turned sensor frames."""
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    pos = u * rng.uniform(*distance, size=(n, 1))
    return pos, Rotation.random(n, random_state=rng).as_matrix(), Rotation.random(n, random_state=rng).as_matrix()


@pytest.mark.parametrize("name", TOOLS)
def test_the_gradient_is_plain_magpylibs_central_differences(name):
    field = ToolField.from_tool(TOOLS[name])
    rng = np.random.default_rng(abs(hash(name)) % 2**32)
    pos, rot, frames = random_poses(rng, 12)
    G = np.array([in_frame(g, f) for g, f in zip(field_gradient(field, np.zeros(3), pos, rot), frames)])
    for k in range(len(pos)):
        ref = magpylib_gradient(magpylib_collection(field, pos[k], rot[k]), np.zeros(3), frames[k],
                                1e-3 * np.linalg.norm(pos[k]))
        assert np.linalg.norm(G[k] - ref) <= 1e-4 * np.linalg.norm(ref), (name, k)


@pytest.mark.parametrize("name", TOOLS)
def test_the_gradient_is_divergence_and_curl_free(name):
    field = ToolField.from_tool(TOOLS[name])
    pos, rot, _ = random_poses(np.random.default_rng(7), 300)
    G = field_gradient(field, np.zeros(3), pos, rot)
    norm = np.linalg.norm(G, axis=(1, 2))
    assert np.all(np.abs(np.trace(G, axis1=1, axis2=2)) <= 1e-6 * norm)
    assert np.all(np.linalg.norm(G - np.swapaxes(G, 1, 2), axis=(1, 2)) <= 1e-6 * norm)


def test_the_dipole_gradient_is_the_derivative_of_the_dipole_field():
    rng = np.random.default_rng(3)
    m, r = rng.normal(size=(20, 3)), rng.normal(size=(20, 3)) * 0.1
    G = dipole_gradient(m, r, np.zeros((20, 3)))
    h = 1e-6
    for j in range(3):
        e = np.zeros(3)
        e[j] = h
        numeric = (dipole_field(m, r + e, np.zeros((20, 3))) - dipole_field(m, r - e, np.zeros((20, 3)))) / (2 * h)
        np.testing.assert_allclose(G[:, :, j], numeric, rtol=1e-6, atol=1e-9 * np.abs(G).max())


def test_far_away_the_exact_gradient_is_the_dipoles():
    field = ToolField.from_tool(ToolSpec())
    pos, rot, _ = random_poses(np.random.default_rng(5), 20, distance=(0.8, 1.0))
    exact, dipole = (field_gradient(field, np.zeros(3), pos, rot, model) for model in ("exact", "dipole"))
    rel = np.linalg.norm(exact - dipole, axis=(1, 2)) / np.linalg.norm(exact, axis=(1, 2))
    assert rel.max() < 2e-3  # the quadrupole and above, (a / r)^2 ~ 1e-3 for a 30 mm magnet at 0.8 m


def test_two_equal_magnets_mirrored_through_the_sensor_cancel_its_gradient_and_double_its_field():
    """A centrally symmetric magnet moved to -r with the same orientation has the field B(-x): its gradient at the
    centre is minus the first's."""
    field = ToolField.from_tool(ToolSpec(magnet=MagnetSpec(hole="none")))
    pos, rot, _ = random_poses(np.random.default_rng(11), 5, distance=(0.05, 0.08))
    one = MagnetPoses.of([field], [pos], [rot])
    two = MagnetPoses.of([field, field], [pos, -pos], [rot, rot])
    G1, G2 = (sensor_gradient(p, np.zeros(3), np.eye(3)) for p in (one, two))
    assert np.all(np.linalg.norm(G2, axis=(1, 2)) < 1e-6 * np.linalg.norm(G1, axis=(1, 2)))
    np.testing.assert_allclose(sensor_field(two, np.zeros(3), np.eye(3)), 2 * sensor_field(one, np.zeros(3), np.eye(3)),
                               rtol=1e-9)


def test_the_background_counts_once_and_leaves_the_gradient_alone():
    field = ToolField.from_tool(ToolSpec(), background_T=(1e-3, 0, 0))
    pos, rot, _ = random_poses(np.random.default_rng(2), 3)
    alone = MagnetPoses.of([field], [pos], [rot], (1e-3, 0, 0))
    pair = MagnetPoses.of([field, field], [pos, pos], [rot, rot], (1e-3, 0, 0))
    B1, B2 = (sensor_field(p, np.zeros(3), np.eye(3)) for p in (alone, pair))
    np.testing.assert_allclose(B2 - [1e-3, 0, 0], 2 * (B1 - [1e-3, 0, 0]), rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(sensor_gradient(pair, np.zeros(3), np.eye(3)),
                               2 * sensor_gradient(alone, np.zeros(3), np.eye(3)), rtol=1e-9)


def test_the_spread_of_a_linear_field_is_its_gradient_at_the_corners():
    """For B(x) = B0 + G x over a cube of edge s, max |G x| sits at a corner, x = (s/2)(+-1, +-1, +-1)."""
    rng = np.random.default_rng(4)
    G = rng.normal(size=(3, 3)) * 1e-3 / 1e-3  # 1 mT/mm scale, T/m
    B0 = np.array([0.0, 0.0, 0.02])
    s = 0.5e-3
    x = cube_offsets(s)
    B = (B0 + x @ G.T)[None]
    spread = spread_of(B, s, nv_axis=(0, 0, 1))
    corners = np.array([[a, b, c] for a in (-1, 1) for b in (-1, 1) for c in (-1, 1)]) * s / 2
    assert spread.spread_T[0] == pytest.approx(np.max(np.linalg.norm(corners @ G.T, axis=1)), rel=1e-12)
    assert spread.broadening_Hz[0] == pytest.approx(GAMMA_NV_HZ_PER_T * s * np.abs(G[2]).sum(), rel=1e-12)
    assert np.all(np.isfinite(spread.angle_rad))


def test_the_issues_example_one_magnet_30_mm_away_spreads_about_1_mT_over_half_a_millimetre():
    """About 20 mT at 30 mm: a gradient of order 3 |B| / r = 2 mT/mm, about 1 mT over 0.5 mm, and an ODMR
    broadening of about 28 MHz along the field."""
    m = MagnetSpec(hole="none", diameter_m=0.014, length_m=0.014)  # 19 mT at 30 mm
    field = ToolField.from_tool(ToolSpec(magnet=m))
    pos = np.array([[0.03, 0.0, 0.0]])
    rot = np.eye(3)[None]
    B = sensor_field(MagnetPoses.of([field], [pos], [rot]), np.zeros(3), np.eye(3))
    spread = sample_spread(MagnetPoses.of([field], [pos], [rot]), np.zeros(3), np.eye(3), 0.5e-3)
    G = sensor_gradient(MagnetPoses.of([field], [pos], [rot]), np.zeros(3), np.eye(3))
    on_axis = 3 * np.linalg.norm(B) / 0.03  # |dB/dx| of a dipole on its axis, T/m
    assert abs(G[0, 0, 0]) == pytest.approx(on_axis, rel=0.05)
    assert 0.5e-3 < spread.spread_T[0] < 2e-3
    assert 14e6 < spread.broadening_Hz[0] < 56e6


def test_the_command_lines_gradient_keeps_its_digits_for_a_far_magnet(capsys):
    """``magtwin field --gradient --json`` with the magnet half a metre away (|G| ~ 1e-4 mT/mm): the tensor in the
    JSON is still traceless and symmetric within 1e-6 of its norm (rounding it to fixed decimals would not be)."""
    import json

    from magtwin.cli import main

    q = ["2.5", "0.3", "-1.0", "1.0", "1.2", "0.5"]  # the arm turned away from the sensor
    assert main(["field", "--joints", *q, "--rad", "--gradient", "--json", "--sensor-rpy-deg", "30", "-40", "75"]) == 0
    out = json.loads(capsys.readouterr().out)
    G = np.array(out["gradient_mT_per_mm"])
    norm = np.linalg.norm(G)
    assert out["distance_m"] > 0.4 and norm < 1e-3
    assert abs(np.trace(G)) < 1e-6 * norm and np.linalg.norm(G - G.T) < 1e-6 * norm
