"""The magnet tool: a holder fixed at the Ned2's ``tool_link`` and a stack of identical NdFeB magnets on it.
SI units (m, kg, T).

Tool frame = ``tool_link``: x is the approach direction. The stack's centre (the ``magnet`` frame, same axes)
sits ``magnet_offset_m`` along x from the flange. A magnet is

* a cylinder along tool x, magnetised **axially** (along tool x: the seed paper's tool, whose field ignores the
  wrist roll) or **diametrically** (across it), or
* a **cuboid** (a bar) with edges ``size_m`` along tool x, y, z, magnetised across tool x;

a transverse magnet (diametric or cuboid) is magnetised along tool y, or tool z when ``magnetisation_axis`` is
"z": its field at the sensor then turns with joint 6 (the paper's proposed fast field rotation).

Where the magnet really sits and how it is really magnetised (a holder's tolerances, a sintered magnet's
magnetisation-direction tolerance) is its ``MagnetSeat``: ideal unless a calibration or a simulated bench says
otherwise (docs/calibration.md section 2).

A cylinder may have a fixing hole: ``radial``, a through cross-hole along the tool y axis at the magnet's
mid-length (the seed paper's magnet, fixed by a screw through the shaft), or ``axial``, a bore along the magnet
axis (a ring magnet).

What a shape is (its volume, extent, sources and field kernel, collision geom, file keys) lives in its module of
``twin.bench.shapes``; ``MagnetSpec`` holds the sizes and asks its shape.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from twin.bench.holes import HOLES, HoleKind
from twin.bench.shapes import shape_of
from twin.core.errors import MagnetSpecError, PayloadError

TOOL_PREFIX = "tool/"  # the tool's names in the assembled model
TOOL_BODY = TOOL_PREFIX + "magnet_tool"
MU0 = 1.25663706127e-6  # T m / A (CODATA 2022, = magpylib.mu_0)
NDFEB_DENSITY = 7500.0  # kg/m^3, sintered NdFeB (docs/field.md section 2)
PAYLOAD_KG = 0.3  # Ned2 rated payload

# Remanent polarization J = mu0 M (T), mid-band of the grade tables (docs/field.md section 2).
GRADES_T = {"N35": 1.19, "N38": 1.24, "N40": 1.27, "N42": 1.30, "N45": 1.34, "N48": 1.39, "N50": 1.42,
            "N52": 1.45}

Polarity = Literal["toward", "away"]
Magnetisation = Literal["axial", "diametric"]


MAX_SIZE_M = 0.5  # no part of a tool the Ned2 can carry is larger
MIN_SIZE_M = 0.2e-3  # no magnet or holder part is smaller (the smallest NdFeB discs sold are 1 mm)


def _require_positive(part: str, name: str, value: float) -> None:
    """MagnetSpecError unless value > 0 (and, for a length, at most MAX_SIZE_M); lengths are named and shown in mm,
    the unit of the tool files."""
    if isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) and value > 0:
        if name.endswith("_m") and value > MAX_SIZE_M:
            raise MagnetSpecError(f"{part} {name[:-2].replace('_', ' ')} of {value * 1e3:g} mm is larger than any "
                                  f"tool the Ned2 can carry (at most {MAX_SIZE_M * 1e3:g} mm)")
        if name.endswith("_m") and value < MIN_SIZE_M:
            raise MagnetSpecError(f"{part} {name[:-2].replace('_', ' ')} of {value * 1e3:g} mm is smaller than any "
                                  f"magnet or holder part (at least {MIN_SIZE_M * 1e3:g} mm): is it in mm?")
        if name == "density_kg_m3" and value > 25_000:
            raise MagnetSpecError(f"{part} density {value:g} kg/m^3 is denser than any material (at most 25000)")
        return
    if name.endswith("_m"):
        shown = f"{value * 1e3:g} mm" if isinstance(value, (int, float)) else repr(value)
        raise MagnetSpecError(f"{part} {name[:-2].replace('_', ' ')} must be positive, got {shown}")
    raise MagnetSpecError(f"{part} {name} must be positive, got {value!r}")


@dataclass(frozen=True)
class MagnetSpec:
    """One magnet: a cylinder along tool x (diameter, length, a fixing hole) or a cuboid bar (``size_m``).

    Attributes
    ----------
    diameter_m, length_m : float
        A cylinder's diameter and its length along tool x (m).
    polarization_T : float
        Remanent polarization J = mu0 M (T), at most 1.6.
    hole : {"none", "radial", "axial"}
        A fixing hole: across the magnet along tool y, or a bore along its axis.
    hole_diameter_m : float
        The hole's diameter (m).
    grade : str or None
        The NdFeB grade the polarization came from (``GRADES_T``), if any.
    shape : str
        The magnet's shape, a name of ``twin.bench.shapes.SHAPES`` ("cylinder", "cuboid").
    size_m : tuple of 3 float or None
        A cuboid's edges along tool x, y, z (m).
    magnetisation : {"axial", "diametric"}
        A cylinder's magnetisation: along tool x, or across it.
    magnetisation_axis : {"y", "z"}
        The tool axis a transverse magnet is magnetised along.
    """

    diameter_m: float = 0.030
    length_m: float = 0.030
    polarization_T: float = GRADES_T["N52"]
    hole: HoleKind = "radial"
    hole_diameter_m: float = 0.0045
    grade: str | None = "N52"
    shape: str = "cylinder"
    size_m: tuple[float, float, float] | None = None  # cuboid edges along tool x, y, z
    magnetisation: Magnetisation = "axial"  # cylinders; a cuboid is always transverse
    magnetisation_axis: Literal["y", "z"] = "y"  # of a transverse magnet, in the tool frame

    def __post_init__(self) -> None:
        if self.magnetisation not in ("axial", "diametric") or self.magnetisation_axis not in ("y", "z"):
            raise MagnetSpecError(f"magnetisation must be axial or diametric along tool y or z, got "
                                  f"{self.magnetisation!r} along {self.magnetisation_axis!r}")
        shape = shape_of(self.shape)
        shape.check(self)  # the keys a shape has, before their values
        for axis, value in zip("xyz", self.size_m or ()):
            _require_positive(self.shape, f"edge_{axis}_m", value)
        for name in ("diameter_m", "length_m", "polarization_T"):
            _require_positive("magnet", name, getattr(self, name))
        if self.polarization_T > 1.6:
            raise MagnetSpecError(f"magnet polarization_T {self.polarization_T} T is above any NdFeB grade "
                                  f"(N52 is {GRADES_T['N52']} T)")
        if self.hole not in HOLES:
            raise MagnetSpecError(f"magnet hole must be one of {', '.join(HOLES)}; got {self.hole!r}")
        if self.hole != "none":
            if not shape.holes:
                raise MagnetSpecError(f"a {self.shape} magnet has no fixing hole (hole = \"none\"), got {self.hole!r}")
            _require_positive("magnet", "hole_diameter_m", self.hole_diameter_m)
            shape.check_hole(self)

    @property
    def shape_class(self):
        """The ``twin.bench.shapes.MagnetShape`` of this magnet."""
        return shape_of(self.shape)

    @property
    def transverse(self) -> bool:
        """Magnetised across tool x: the field at the sensor depends on the wrist roll."""
        return self.shape_class.transverse(self)

    @property
    def extent_x_m(self) -> float:
        """Length along tool x (the stacking pitch)."""
        return self.shape_class.extent_x_m(self)

    @property
    def lateral_radius_m(self) -> float:
        """Largest distance of the magnet's surface from the tool x axis."""
        return self.shape_class.lateral_radius_m(self)

    @classmethod
    def from_grade(cls, grade: str, **kw) -> "MagnetSpec":
        key = grade.upper()
        if key not in GRADES_T:
            raise MagnetSpecError(f"unknown magnet grade {grade!r}; known grades: {', '.join(GRADES_T)} "
                                  f"(or give a polarization in tesla)")
        return cls(polarization_T=GRADES_T[key], grade=key, **kw)

    @property
    def radius_m(self) -> float:
        return self.diameter_m / 2

    @property
    def outer_volume_m3(self) -> float:
        return self.shape_class.outer_volume_m3(self)

    @property
    def hole_volume_m3(self) -> float:
        return self.shape_class.hole_volume_m3(self) if self.hole != "none" else 0.0

    @property
    def volume_m3(self) -> float:
        return self.outer_volume_m3 - self.hole_volume_m3

    @property
    def mass_kg(self) -> float:
        return NDFEB_DENSITY * self.volume_m3

    @property
    def moment_Am2(self) -> float:
        """|m| = M V = (J / mu0) V."""
        return self.polarization_T / MU0 * self.volume_m3


@dataclass(frozen=True)
class HolderSpec:
    """The printed holder: a flange disc on the tool flange and a shaft along tool x carrying the magnets.

    Attributes
    ----------
    flange_diameter_m, flange_thickness_m : float
        The flange disc (m).
    shaft_diameter_m, shaft_length_m : float
        The shaft from the flange to the magnets (m).
    density_kg_m3 : float
        The holder's material (PLA by default), for its mass.
    """

    flange_diameter_m: float = 0.040
    flange_thickness_m: float = 0.005
    shaft_diameter_m: float = 0.012
    shaft_length_m: float = 0.040
    density_kg_m3: float = 1240.0  # PLA

    def __post_init__(self) -> None:
        for name in ("flange_diameter_m", "flange_thickness_m", "shaft_diameter_m", "shaft_length_m",
                     "density_kg_m3"):
            _require_positive("holder", name, getattr(self, name))

    @property
    def mass_kg(self) -> float:
        flange = math.pi * (self.flange_diameter_m / 2) ** 2 * self.flange_thickness_m
        shaft = math.pi * (self.shaft_diameter_m / 2) ** 2 * self.shaft_length_m
        return self.density_kg_m3 * (flange + shaft)


MAX_SEAT_OFFSET_M = 0.005  # a magnet further off its seat than this is not in the holder any more
MAX_SEAT_ANGLE_RAD = math.radians(20)  # tilts and magnetisation errors beyond this are not a magnet's tolerance


@dataclass(frozen=True)
class MagnetSeat:
    """The magnet stack as it really is on the tool, relative to its nominal ``magnet`` frame (the centre of the
    stack, axes = tool axes).

    Attributes
    ----------
    offset_m : tuple of 3 float
        The stack's true centre in the nominal magnet frame (m).
    tilt_rotvec : tuple of 3 float
        The stack's geometric tilt in its holder, about its centre: a rotation vector (rad) in the nominal magnet
        frame. It turns the cylinders (or cuboids) and their polarization together.
    magnetisation_rotvec : tuple of 3 float
        The polarization's turn away from the magnet's geometric axis: a rotation vector (rad) in the tilted
        magnet's own frame (a sintered magnet's magnetisation-direction tolerance).

    The field of the tool is the nominal sources moved by ``offset_m`` and ``tilt_rotvec``, each polarization
    turned by ``magnetisation_rotvec`` (``twin.field.sources.tool_sources``). At dipole order only the product of the two
    rotations is seen, which is why a calibration fits their combination (docs/calibration.md section 3).
    """

    offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    tilt_rotvec: tuple[float, float, float] = (0.0, 0.0, 0.0)
    magnetisation_rotvec: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        for name in ("offset_m", "tilt_rotvec", "magnetisation_rotvec"):
            v = getattr(self, name)
            if len(v) != 3 or not all(isinstance(x, (int, float)) and math.isfinite(x) for x in v):
                raise MagnetSpecError(f"magnet seat {name} needs 3 finite numbers, got {v!r}")
        if math.hypot(*self.offset_m) > MAX_SEAT_OFFSET_M:
            raise MagnetSpecError(f"magnet seat offset of {math.hypot(*self.offset_m) * 1e3:.2f} mm: a magnet is at "
                                  f"most {MAX_SEAT_OFFSET_M * 1e3:g} mm off its seat")
        for name in ("tilt_rotvec", "magnetisation_rotvec"):
            angle = math.hypot(*getattr(self, name))
            if angle > MAX_SEAT_ANGLE_RAD:
                raise MagnetSpecError(f"magnet seat {name.split('_')[0]} of {math.degrees(angle):.1f} deg is beyond "
                                      f"any magnet's tolerance (at most {math.degrees(MAX_SEAT_ANGLE_RAD):g} deg)")

    @property
    def is_ideal(self) -> bool:
        return not any(self.offset_m) and not any(self.tilt_rotvec) and not any(self.magnetisation_rotvec)


@dataclass(frozen=True)
class ToolSpec:
    """The magnet tool: a holder plus ``count`` identical magnets stacked along tool x, seated as ``seat`` says.

    Attributes
    ----------
    magnet : MagnetSpec
        One magnet of the stack.
    count : int
        How many are stacked.
    holder : HolderSpec
        The printed holder.
    polarity : {"toward", "away"}
        Whether the north face points along +tool x (toward the sensor in an axis-aligned pose) or away.
    seat : MagnetSeat
        Where the stack really sits and how it is magnetised (ideal by default; a calibration's otherwise).

    Examples
    --------
    >>> from twin.bench.magnet import ToolSpec
    >>> round(ToolSpec().mass_kg * 1e3)  # g: the default D30 x 30 mm N52 cylinder and its holder
    169
    """

    magnet: MagnetSpec = field(default_factory=MagnetSpec)
    count: int = 1
    holder: HolderSpec = field(default_factory=HolderSpec)
    polarity: Polarity = "toward"
    seat: MagnetSeat = field(default_factory=MagnetSeat)

    def __post_init__(self) -> None:
        if not (isinstance(self.count, int) and not isinstance(self.count, bool) and self.count >= 1):
            raise MagnetSpecError(f"magnet count must be a whole number >= 1, got {self.count!r}")
        if self.polarity not in ("toward", "away"):
            raise MagnetSpecError(f"polarity must be 'toward' or 'away' (north face toward or away from the "
                                  f"sensor), got {self.polarity!r}")
        if self.mass_kg > PAYLOAD_KG:
            raise PayloadError(
                f"tool mass {self.mass_kg * 1e3:.0f} g exceeds the Ned2 payload of {PAYLOAD_KG * 1e3:.0f} g: "
                f"{self.count} x {self.magnet.mass_kg * 1e3:.1f} g magnets + {self.holder.mass_kg * 1e3:.1f} g holder")

    @property
    def sign(self) -> int:
        """+1 when the magnetisation (north) points along +tool x, towards the sensor in an axis-aligned pose
        (for a transverse magnet: along + its magnetisation axis)."""
        return 1 if self.polarity == "toward" else -1

    @property
    def transverse(self) -> bool:
        return self.magnet.transverse

    def require_axial(self, what: str) -> None:
        """MagnetSpecError unless the magnetisation is along tool x (the pose targets of the paper's scans)."""
        if self.transverse:
            raise MagnetSpecError(f"{what} needs an axially magnetised tool (pose targets along its axis); this "
                                  f"{self.magnet.shape} is magnetised across tool x: use magtwin design, magtwin "
                                  f"sweep or the VectorMagnet, which turn the field with the wrist roll")

    @property
    def stack_length_m(self) -> float:
        return self.count * self.magnet.extent_x_m

    @property
    def magnet_offset_m(self) -> float:
        """Distance along tool x from tool_link to the centre of the stack."""
        return self.holder.flange_thickness_m + self.holder.shaft_length_m + self.stack_length_m / 2

    @property
    def magnets_mass_kg(self) -> float:
        return self.count * self.magnet.mass_kg

    @property
    def mass_kg(self) -> float:
        return self.magnets_mass_kg + self.holder.mass_kg

    @property
    def moment_Am2(self) -> float:
        return self.count * self.magnet.moment_Am2

    @property
    def polarization_direction(self) -> np.ndarray:
        """Unit vector of the magnetisation in the tool_link (= magnet) frame."""
        axis = {"x": 0, "y": 1, "z": 2}["x" if not self.transverse else self.magnet.magnetisation_axis]
        out = np.zeros(3)
        out[axis] = float(self.sign)
        return out

    def moment_vector(self) -> np.ndarray:
        """Dipole moment in the magnet frame (A m^2)."""
        return self.moment_Am2 * self.polarization_direction
