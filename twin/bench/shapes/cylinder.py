"""A cylinder along tool x: ``diameter_m`` and ``length_m``, magnetised axially (along tool x: the seed paper's
magnet, whose field ignores the wrist roll) or diametrically (across it, along ``magnetisation_axis``), with an
optional fixing hole: ``radial`` (a through cross-hole along tool y at mid-length, the paper's, fixed by a screw
through the shaft) or ``axial`` (a bore along the axis: a ring magnet).

Its field is magpylib's ``func.cylinder_field``; a hole is a cylinder of -J superposed on the magnet
(``docs/field.md`` section 2): the bore exactly (a coaxial cylinder equals a 360-degree ``CylinderSegment``), the
cross-hole as a cylinder along magnet y whose length gives it the true hole volume (the intersection of the two
cylinders), so the moment is exact and only the near field of the hole's lens-shaped ends is approximated (the
hole is 0.2 % of the default magnet's volume).
"""
from __future__ import annotations

import math

import numpy as np

from twin.bench.shapes.base import MagnetShape, register
from twin.core.errors import MagnetSpecError

# Rotations taking a magpylib cylinder's local z axis onto magnet-frame axes (+90 deg about y, -90 deg about x),
# to the last bit as scipy's Rotation gives them (its cos 90 deg is 2.2e-16), without importing scipy.spatial here.
_C = 2.220446049250313e-16
Z_TO_X = np.array([[_C, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, _C]])
Z_TO_Y = np.array([[1.0, 0.0, 0.0], [0.0, _C, 1.0], [0.0, -1.0, _C]])


def radial_hole_volume(hole_radius: float, magnet_radius: float) -> float:
    """Volume of a cylindrical through cross-hole (radius a) in a cylinder of radius R, axes crossing at right
    angles: V = int_{-a}^{a} 2 sqrt(a^2 - z^2) * 2 sqrt(R^2 - z^2) dz."""
    from scipy.integrate import quad  # here, not at the top: scipy.integrate costs 0.5 s of every `import magtwin`

    a, R = hole_radius, magnet_radius
    value, _ = quad(lambda z: 4.0 * math.sqrt(max(a * a - z * z, 0.0)) * math.sqrt(max(R * R - z * z, 0.0)),
                    -a, a, epsabs=1e-15, epsrel=1e-12)
    return value


def local(R: np.ndarray, J: np.ndarray) -> np.ndarray:
    """A magnet-frame polarization in a solid's own frame (R: solid -> magnet), rounding-level terms of the
    90-degree rotations dropped (so an axial cylinder's polarization is exactly along its axis)."""
    out = R.T @ J
    out[np.abs(out) < 1e-12 * np.abs(J).max()] = 0.0
    return out + 0.0  # no -0.0 in the plugin's configuration


@register
class Cylinder(MagnetShape):
    name = "cylinder"
    kernel = "cylinder_field"
    plugin_kind = 0  # KIND_CYLINDER of twin/field/native/magnet_field.c
    file_keys = {"diameter_mm": "diameter_m", "length_mm": "length_m"}
    holes = True
    axisymmetric = True

    @classmethod
    def check(cls, m) -> None:
        if m.size_m is not None:
            raise MagnetSpecError("a cylinder has a diameter and a length, not size_mm (that is a cuboid's)")

    @classmethod
    def check_hole(cls, m) -> None:
        if m.hole != "none":
            limit = min(m.length_m, m.diameter_m) if m.hole == "radial" else m.diameter_m
            what = "length and diameter" if m.hole == "radial" else "diameter"
            if m.hole_diameter_m >= limit:
                raise MagnetSpecError(f"{m.hole} hole of {m.hole_diameter_m * 1e3:.2f} mm does not fit: it must be "
                                      f"narrower than the magnet {what} ({limit * 1e3:.2f} mm)")

    @classmethod
    def outer_volume_m3(cls, m) -> float:
        return math.pi * (m.diameter_m / 2) ** 2 * m.length_m

    @classmethod
    def hole_volume_m3(cls, m) -> float:
        if m.hole == "axial":
            return math.pi * (m.hole_diameter_m / 2) ** 2 * m.length_m
        if m.hole == "radial":
            return radial_hole_volume(m.hole_diameter_m / 2, m.diameter_m / 2)
        return 0.0

    @classmethod
    def extent_x_m(cls, m) -> float:
        return m.length_m

    @classmethod
    def lateral_radius_m(cls, m) -> float:
        return m.diameter_m / 2

    @classmethod
    def sources(cls, m, J, centre) -> list[tuple]:
        out = [(centre, Z_TO_X, (m.diameter_m, m.length_m), local(Z_TO_X, J))]
        if m.hole == "axial":
            out.append((centre, Z_TO_X, (m.hole_diameter_m, m.length_m), local(Z_TO_X, -J)))
        elif m.hole == "radial":  # local z of this cylinder is magnet y; magnet x is its local x
            length = cls.hole_volume_m3(m) / (math.pi * (m.hole_diameter_m / 2) ** 2)
            out.append((centre, Z_TO_Y, (m.hole_diameter_m, length), local(Z_TO_Y, -J)))
        return out

    @classmethod
    def volumes(cls, dimensions) -> np.ndarray:
        return np.pi * (dimensions[:, 0] / 2) ** 2 * dimensions[:, 1]

    @classmethod
    def geom(cls, m) -> tuple[str, list[float], list[float]]:
        return "cylinder", [m.diameter_m / 2, m.length_m / 2, 0.0], [math.cos(math.pi / 4), 0.0,
                                                                      math.sin(math.pi / 4), 0.0]  # local z -> x

    @classmethod
    def file_lines(cls, m) -> list[str]:
        return [f"diameter_mm = {m.diameter_m * 1e3:.10g}", f"length_mm = {m.length_m * 1e3:.10g}",
                f'magnetisation = "{m.magnetisation}"', f'magnetisation_axis = "{m.magnetisation_axis}"',
                f'hole = "{m.hole}"', f"hole_diameter_mm = {m.hole_diameter_m * 1e3:.10g}"]

    @classmethod
    def size_text(cls, m) -> str:
        return f"D{m.diameter_m * 1e3:g} x {m.length_m * 1e3:g}"
