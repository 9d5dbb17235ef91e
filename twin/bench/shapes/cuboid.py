"""A cuboid bar with edges ``size_m`` along tool x, y, z, magnetised across tool x (along ``magnetisation_axis``):
its field at the sensor turns with the wrist roll. No hole. Its field is magpylib's ``func.cuboid_field``
(``docs/field.md`` section 8)."""
from __future__ import annotations

import math

import numpy as np

from twin.bench.shapes.base import MagnetShape, register
from twin.core.errors import MagnetSpecError


@register
class Cuboid(MagnetShape):
    name = "cuboid"
    kernel = "cuboid_field"
    plugin_kind = 1  # KIND_CUBOID of twin/field/native/magnet_field.c
    file_keys = {"size_mm": "size_m"}

    @classmethod
    def check(cls, m) -> None:
        if m.size_m is None or len(m.size_m) != 3:
            raise MagnetSpecError(f"a cuboid magnet needs size_mm = [a, b, c] (3 finite edges along tool x, y, z), "
                                  f"got {m.size_m!r}")
        if m.magnetisation != "axial":
            raise MagnetSpecError("a cuboid is magnetised across tool x by its magnetisation_axis; leave "
                                  "magnetisation unset")

    @classmethod
    def outer_volume_m3(cls, m) -> float:
        return math.prod(m.size_m)

    @classmethod
    def extent_x_m(cls, m) -> float:
        return m.size_m[0]

    @classmethod
    def lateral_radius_m(cls, m) -> float:
        return math.hypot(m.size_m[1], m.size_m[2]) / 2

    @classmethod
    def transverse(cls, m) -> bool:
        return True

    @classmethod
    def sources(cls, m, J, centre) -> list[tuple]:
        return [(centre, np.eye(3), tuple(m.size_m), np.asarray(J, float))]

    @classmethod
    def volumes(cls, dimensions) -> np.ndarray:
        return np.prod(dimensions, axis=1)

    @classmethod
    def geom(cls, m) -> tuple[str, list[float], list[float]]:
        return "box", [v / 2 for v in m.size_m], [1.0, 0.0, 0.0, 0.0]

    @classmethod
    def face_points(cls, m) -> np.ndarray:
        """The face as a 5 x 5 grid."""
        g = np.linspace(-0.5, 0.5, 5)
        return np.array([(a * m.size_m[1], b * m.size_m[2]) for a in g for b in g])

    @classmethod
    def file_lines(cls, m) -> list[str]:
        return ['shape = "cuboid"', f"size_mm = [{', '.join(f'{v * 1e3:.10g}' for v in m.size_m)}]",
                f'magnetisation_axis = "{m.magnetisation_axis}"']

    @classmethod
    def sizes_mm(cls, m) -> dict:
        return {"magnet_size_mm": [round(v * 1e3, 6) for v in m.size_m]}

    @classmethod
    def size_text(cls, m) -> str:
        return " x ".join(f"{v * 1e3:g}" for v in m.size_m)
