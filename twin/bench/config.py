"""Files meant for people: the tool description (``assets/tools/*.toml``) and the setup, in mm and degrees.

Parsed with pydantic (unknown keys and wrong types are refused, naming the key) and converted to the SI
dataclasses of ``twin.bench.magnet`` and ``twin.bench.setup``, which check the physics (sizes, grade, payload).
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, StrictInt, ValidationError

from twin.bench.holes import HoleKind
from twin.bench.magnet import GRADES_T, HolderSpec, Magnetisation, MagnetSpec, Polarity, ToolSpec
from twin.bench.shapes import shape_of
from twin.bench.shapes.base import SIZE_KEYS
from twin.core.assets import asset
from twin.core.errors import ConfigError, MagnetSpecError
from twin.core.textfiles import read_toml


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=False)


_MAGNET, _HOLDER = MagnetSpec(), HolderSpec()  # the file's defaults are the specs' own, in mm


class MagnetFile(_Strict):
    """``[magnet]``: the fields of ``MagnetSpec`` in mm, with its defaults; ``grade`` or ``polarization_T``; the
    stack's ``count`` and ``polarity`` (of ``ToolSpec``). The sizes a shape takes are its ``file_keys``."""

    shape: str = _MAGNET.shape  # a name of twin.bench.shapes.SHAPES
    size_mm: list[float] | None = None  # cuboid: edges along tool x, y, z
    magnetisation: Magnetisation = _MAGNET.magnetisation
    magnetisation_axis: Literal["y", "z"] = _MAGNET.magnetisation_axis
    diameter_mm: float = _MAGNET.diameter_m * 1e3
    length_mm: float = _MAGNET.length_m * 1e3
    grade: str | None = _MAGNET.grade
    polarization_T: float | None = None
    hole: HoleKind = _MAGNET.hole
    hole_diameter_mm: float = _MAGNET.hole_diameter_m * 1e3
    count: StrictInt = ToolSpec.count  # a boolean is no count
    polarity: Polarity = ToolSpec.polarity


class HolderFile(_Strict):
    """``[holder]``: the fields of ``HolderSpec`` in mm, with its defaults."""

    flange_diameter_mm: float = _HOLDER.flange_diameter_m * 1e3
    flange_thickness_mm: float = _HOLDER.flange_thickness_m * 1e3
    shaft_diameter_mm: float = _HOLDER.shaft_diameter_m * 1e3
    shaft_length_mm: float = _HOLDER.shaft_length_m * 1e3
    density_kg_m3: float = _HOLDER.density_kg_m3


class ToolFile(_Strict):
    magnet: MagnetFile = MagnetFile()
    holder: HolderFile = HolderFile()


def format_validation_error(err: ValidationError, where: str) -> str:
    first = err.errors()[0]
    key = ".".join(str(p) for p in first["loc"])
    kind = first["type"]
    if kind == "extra_forbidden":
        return f"{where}: unknown key {key!r}"
    msg = first["msg"].removeprefix("Value error, ")  # pydantic's wrapper around our own validators' words
    msg = msg[:1].lower() + msg[1:]  # only the first letter: units (mT) and names (TLE493D) keep their case
    if kind == "literal_error":
        return f"{where}: {key}: {msg}, got {first.get('input')!r}"
    return f"{where}: {key}: {msg} (got {first.get('input')!r})"


def _shape_keys(m: MagnetFile) -> dict:
    """The MagnetSpec keys of the shape (``twin.bench.shapes``): only its own size keys may be given, and a shape
    without holes has none unless one is asked for (and then is refused)."""
    shape = shape_of(m.shape)
    foreign = [k for k in SIZE_KEYS if k in m.model_fields_set and k not in shape.file_keys]
    if foreign:
        raise MagnetSpecError(f"a {m.shape} magnet has {' and '.join(shape.file_keys)}, not {' or '.join(foreign)}: "
                              f"got {foreign[0]} = {getattr(m, foreign[0])!r} for a {m.shape}")
    hole = m.hole if (shape.holes or "hole" in m.model_fields_set) else "none"
    size = None
    if m.size_mm is not None:
        if len(m.size_mm) != 3 or not all(math.isfinite(v) for v in m.size_mm):
            raise MagnetSpecError(f"size_mm is a cuboid's 3 finite edges along tool x, y, z, got {m.size_mm!r}")
        size = tuple(v * 1e-3 for v in m.size_mm)
    return dict(shape=m.shape, size_m=size, magnetisation=m.magnetisation, magnetisation_axis=m.magnetisation_axis,
                diameter_m=m.diameter_mm * 1e-3, length_m=m.length_mm * 1e-3, hole=hole,
                hole_diameter_m=m.hole_diameter_mm * 1e-3)


def tool_from_file_model(f: ToolFile) -> ToolSpec:
    m = f.magnet
    common = _shape_keys(m)
    if m.polarization_T is not None and "grade" in m.model_fields_set and m.grade is not None:
        raise MagnetSpecError(f"magnet has both grade = {m.grade!r} and polarization_T = {m.polarization_T}: give one "
                              f"(the grade's polarization, or a measured one)")
    if m.polarization_T is not None:
        if not math.isfinite(m.polarization_T):
            raise MagnetSpecError(f"magnet polarization_T must be finite, got {m.polarization_T}")
        magnet = MagnetSpec(polarization_T=m.polarization_T, grade=None, **common)
    elif m.grade is not None:
        magnet = MagnetSpec.from_grade(m.grade, **common)
    else:
        raise MagnetSpecError(f"magnet needs a grade ({', '.join(GRADES_T)}) or a polarization_T in tesla")
    h = f.holder
    holder = HolderSpec(flange_diameter_m=h.flange_diameter_mm * 1e-3, flange_thickness_m=h.flange_thickness_mm * 1e-3,
                        shaft_diameter_m=h.shaft_diameter_mm * 1e-3, shaft_length_m=h.shaft_length_mm * 1e-3,
                        density_kg_m3=h.density_kg_m3)
    return ToolSpec(magnet=magnet, count=m.count, holder=holder, polarity=m.polarity)


def parse_tool(data: dict, where: str = "tool", overrides: dict | None = None) -> ToolSpec:
    """A ToolSpec from a TOML-like dict; ``overrides`` ({"magnet": {...}}) win over ``data``."""
    merged = {k: dict(v) if isinstance(v, dict) else v for k, v in data.items()}
    for source in (data, overrides or {}):  # each source on its own: an option's hole over a file's diameter is fine
        magnet = source.get("magnet")
        if isinstance(magnet, dict) and magnet.get("hole") == "none" and magnet.get("hole_diameter_mm") is not None:
            said = f"{where} has hole = \"none\"" if source is data else "--hole none"
            raise ConfigError(f"a hole diameter is given for a magnet without a hole ({said}): drop the diameter, "
                              f"or choose a radial or axial hole")
    for section, values in (overrides or {}).items():
        given = {k: v for k, v in values.items() if v is not None}
        if not isinstance(merged.setdefault(section, {}), dict):
            raise ConfigError(f"{where}: [{section}] must be a table of keys, got {merged[section]!r}")
        merged[section].update(given)
    try:
        model = ToolFile.model_validate(merged)
    except ValidationError as err:
        raise ConfigError(format_validation_error(err, where)) from None
    return tool_from_file_model(model)


def load_tool(path: Path | str | None = None, overrides: dict | None = None) -> ToolSpec:
    """A magnet tool from its TOML file.

    Parameters
    ----------
    path : str or Path, optional
        The file (default ``assets/tools/default.toml``).
    overrides : dict, optional
        ``{"magnet": {...}}`` values over the file's.

    Returns
    -------
    ToolSpec
        The tool; ``ConfigError`` in one line naming the bad key.
    """
    path = Path(path) if path is not None else asset("tools", "default.toml")
    data = read_toml(path, "tool file")
    if not data:
        raise ConfigError(f"tool file {path} holds no table: a tool file has [magnet] (and [holder]); "
                          f"assets/tools/default.toml is an example")
    return parse_tool(data, where=str(path), overrides=overrides)


def tool_toml(tool: ToolSpec) -> str:
    """The [magnet] and [holder] tables of a tool file for ``tool`` (mm): ``parse_tool`` reads back the same tool."""
    m, h = tool.magnet, tool.holder
    strength = f'grade = "{m.grade}"' if m.grade else f"polarization_T = {m.polarization_T!r}"
    shape = m.shape_class.file_lines(m)
    lines = ["[magnet]", *shape, strength, f"count = {tool.count}", f'polarity = "{tool.polarity}"', "", "[holder]",
             f"flange_diameter_mm = {h.flange_diameter_m * 1e3:.10g}",
             f"flange_thickness_mm = {h.flange_thickness_m * 1e3:.10g}",
             f"shaft_diameter_mm = {h.shaft_diameter_m * 1e3:.10g}", f"shaft_length_mm = {h.shaft_length_m * 1e3:.10g}",
             f"density_kg_m3 = {h.density_kg_m3:.10g}"]
    return "\n".join(lines) + "\n"
