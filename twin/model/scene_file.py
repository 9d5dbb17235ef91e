"""Scene files: a lab setup as an assembly of parts (TOML), read, validated and written back.

A scene file lists the apparatus as parts, each a CAD or mesh file placed in the world frame (robot base at the
origin, z up, table top z = 0), plus the sample (sensor) point, optional keep-out boxes and the features a user
touches with the tool tip to register the file to the real table (``docs/scene_files.md`` section 1)::

    [scene]
    placement_uncertainty_mm = 10        # how far the real apparatus may be from this file, before registration

    [sample]
    position_mm = [360, 0, 114.8]

    [[part]]
    file = "parts/post_holder.step"      # relative to this file's folder, or absolute
    pose_mm_deg = [300, 100, 12.7, 0, 0, 0]   # the file's origin in the world; extrinsic x-y-z angles
    name = "holder"                      # optional; colour = [r, g, b, a] optional; units = "mm" | "m" (meshes)

      [[part.feature]]                   # in the part's own frame (the file's origin and axes), mm
      name = "holder top"
      kind = "plane"                     # "plane": touched at several points; "point": one touch on a mark
      point_mm = [0, 0, 50]
      normal = [0, 0, 1]                 # outward

Everything here is plain data; building (``twin.model.scene_build``) and registering
(``calibration.registration``) read it.
"""
from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from twin.core.errors import MagtwinError
from twin.core.io import atomic_write_text, scratch_file
from twin.core.rotations import rpy_to_matrix
from twin.core.textfiles import read_toml, toml_value

MESH_UNITS = {"mm": 1e-3, "m": 1.0}
CAD_SUFFIXES = (".step", ".stp")
MESH_SUFFIXES = (".stl", ".obj", ".ply", ".glb", ".gltf", ".3mf")
FEATURE_KINDS = ("plane", "point", "cylinder")
MAX_EXTENT_MM = 2000.0  # the Ned2 reaches 440 mm: nothing placed farther than 2 m can matter
MAX_PARTS, MAX_KEEPOUTS, MAX_FEATURES = 200, 50, 24  # per scene file, per scene file, per part
MAX_TEXT = 200  # characters of a description
NAME = re.compile(r"[A-Za-z0-9_-]{1,48}")
# coacd's parameters a scene file may set, with the ranges coacd documents (outside them it aborts, or runs for
# minutes on one part): name -> (type, low, high) or the allowed values
COACD_PARAMETERS = {"threshold": (float, 0.01, 1.0), "max_convex_hull": (int, -1, 512),
                    "preprocess_mode": ("auto", "on", "off"), "preprocess_resolution": (int, 20, 100),
                    "resolution": (int, 1000, 10000), "mcts_nodes": (int, 10, 40),
                    "mcts_iterations": (int, 60, 2000), "mcts_max_depth": (int, 2, 7), "merge": (bool,),
                    "max_ch_vertex": (int, 8, 512), "seed": (int, 0, 2**31 - 1)}
DEFAULT_PLACEMENT_UNCERTAINTY_MM = 10.0
WRITTEN_MARK = "# scene file (written by magtwin; comments are not kept)"


class SceneFileError(MagtwinError):
    """A scene file cannot be used."""


@dataclass(frozen=True)
class Feature:
    """A touchable feature of a part, in the part's frame (mm): a plane (point on it, outward normal) touched at
    ``touches`` points within ``spread_mm`` of ``point_mm``; a point (a mark, a corner) touched once; or a
    cylinder (a point on its axis, the axis as ``normal``, ``radius_mm``) touched at ``touches`` points on its
    side ``spread_mm`` of arc apart."""

    name: str
    kind: str
    point_mm: tuple[float, float, float]
    normal: tuple[float, float, float] = (0.0, 0.0, 1.0)
    touches: int = 3
    spread_mm: float = 4.0
    radius_mm: float = 0.0


@dataclass(frozen=True)
class Touch:
    """One touched point: the feature's nominal point and normal (world, m, as the file places it), its kind
    ("plane" or "point") and the tool tip's measured position (world, m)."""

    feature: str
    kind: str
    nominal_m: np.ndarray
    normal: np.ndarray  # a plane's outward normal, a cylinder's axis (unused for a point)
    measured_m: np.ndarray
    radius_m: float = 0.0  # a cylinder's
    approach: np.ndarray | None = None  # the tool's approach direction (world), for a touch by its flat face
    face_offsets_m: np.ndarray | None = None  # (K, 3) points of the tool's face relative to the tip (world)


@dataclass(frozen=True)
class Part:
    name: str
    file: Path  # absolute
    pose_mm_deg: tuple[float, float, float, float, float, float]
    units: str | None = None  # a mesh file's unit (None: mm); ignored for STEP, whose declared unit is honoured
    color: tuple[float, float, float, float] | None = None
    features: tuple[Feature, ...] = ()
    source: str = ""  # ``file`` as written in the scene file (kept when it is written back)
    hole: tuple[int, int] | None = None  # placed on the breadboard grid: pose_mm_deg is then world, resolved
    hole_origin_mm: tuple[float, float, float] | None = None  # that hole's centre on the board's top (world, mm)

    def transform(self) -> np.ndarray:
        """(4, 4) part frame -> world frame, metres."""
        T = np.eye(4)
        T[:3, :3] = rpy_to_matrix(np.radians(self.pose_mm_deg[3:]))
        T[:3, 3] = np.asarray(self.pose_mm_deg[:3]) * 1e-3
        return T

    @property
    def is_cad(self) -> bool:
        return self.file.suffix.lower() in CAD_SUFFIXES


@dataclass(frozen=True)
class Breadboard:
    """A breadboard's hole grid: hole (0, 0) at ``origin_mm`` (on the board's top, world), rows along world x and
    y every ``pitch_mm`` (25 mm metric, 25.4 mm imperial)."""

    origin_mm: tuple[float, float, float]
    pitch_mm: float = 25.0

    def hole_mm(self, i: int, j: int) -> tuple[float, float, float]:
        x0, y0, z0 = self.origin_mm
        return (x0 + i * self.pitch_mm, y0 + j * self.pitch_mm, z0)


@dataclass(frozen=True)
class Keepout:
    name: str
    min_mm: tuple[float, float, float]
    max_mm: tuple[float, float, float]


@dataclass(frozen=True)
class SceneFile:
    path: Path
    name: str
    description: str
    sample_mm: tuple[float, float, float]
    parts: tuple[Part, ...]
    keepouts: tuple[Keepout, ...] = ()
    placement_uncertainty_mm: float = DEFAULT_PLACEMENT_UNCERTAINTY_MM
    coacd: dict = field(default_factory=dict)
    breadboard: "Breadboard | None" = None
    registered: str = ""  # what the last registration written into this file said (empty: never registered)

    def part(self, name: str) -> Part:
        for p in self.parts:
            if p.name == name:
                return p
        raise SceneFileError(f"{self.path.name}: no part named {name!r}; parts: {', '.join(self.part_names())}")

    def part_names(self) -> list[str]:
        return [p.name for p in self.parts]

    def with_part(self, part: Part) -> "SceneFile":
        """This scene with ``part`` replacing the part of its name, or added after the others."""
        parts = [part if p.name == part.name else p for p in self.parts]
        if part.name not in self.part_names():
            parts.append(part)
        return replace(self, parts=tuple(parts))

    def world_features(self) -> list[tuple[Part, Feature, np.ndarray, np.ndarray]]:
        """Every feature with its point (m) and normal in the world frame, as this file places it."""
        out = []
        for part in self.parts:
            T = part.transform()
            for f in part.features:
                out.append((part, f, T[:3, :3] @ (np.asarray(f.point_mm) * 1e-3) + T[:3, 3],
                            T[:3, :3] @ np.asarray(f.normal)))
        return out


# --- reading ---------------------------------------------------------------------------------------------------

def _numbers(value, n: int, where: str, limit: float | None = None) -> tuple[float, ...]:
    ok = isinstance(value, list) and len(value) == n and all(
        isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in value)
    if not ok:
        raise SceneFileError(f"{where} must be {n} finite numbers, got {json.dumps(value, default=str)[:80]}")
    if limit is not None and max(abs(float(v)) for v in value) > limit:
        raise SceneFileError(f"{where} = {value}: values beyond {limit:g} are not a lab setup (mm? degrees?)")
    return tuple(float(v) for v in value)


def _only(table: dict, allowed: set[str], where: str) -> None:
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise SceneFileError(f"{where}: unknown key(s) {', '.join(unknown)}; allowed: {', '.join(sorted(allowed))}")


def _text(value, where: str, limit: int = MAX_TEXT) -> str:
    """A free-text value of a scene file (a description): a string of at most ``limit`` printable characters."""
    if not isinstance(value, str):
        raise SceneFileError(f"{where} must be a string, got {json.dumps(value, default=str)[:40]}")
    if len(value) > limit or not value.isprintable():
        raise SceneFileError(f"{where} must be at most {limit} printable characters (no line breaks or control "
                             f"characters), got {len(value)} characters")
    return value


def _name(value, where: str, taken: set[str]) -> str:
    name = str(value) if isinstance(value, str) else None
    if name is None or not NAME.fullmatch(name):
        raise SceneFileError(f"{where}: name must be 1-48 letters, digits, '-' or '_', got {value!r:.60}")
    if name in taken:
        raise SceneFileError(f"{where}: the name {name!r} is taken (part and keep-out names must all differ)")
    return name


def _coacd(raw, where: str) -> dict:
    """The ``[coacd]`` table: known parameters within the ranges coacd documents (``COACD_PARAMETERS``)."""
    if not isinstance(raw, dict):
        raise SceneFileError(f"{where}: [coacd] must be a table")
    _only(raw, set(COACD_PARAMETERS), f"{where} [coacd]")
    for key, value in raw.items():
        rule = COACD_PARAMETERS[key]
        if rule[0] is bool:
            ok = isinstance(value, bool)
        elif isinstance(rule[0], str):
            ok = value in rule
        else:
            kinds = (int, float) if rule[0] is float else (int,)
            ok = isinstance(value, kinds) and not isinstance(value, bool) and rule[1] <= value <= rule[2]
        if not ok:
            allowed = ("true or false" if rule[0] is bool else " | ".join(map(repr, rule)) if isinstance(rule[0], str)
                       else f"{rule[0].__name__} {rule[1]:g}..{rule[2]:g}")
            raise SceneFileError(f"{where} [coacd] {key} = {value!r:.40}: allowed {allowed}")
    return dict(raw)


def _feature(raw, where: str) -> Feature:
    if not isinstance(raw, dict):
        raise SceneFileError(f"{where} must be a table")
    _only(raw, {"name", "kind", "point_mm", "normal", "touches", "spread_mm", "radius_mm"}, where)
    kind = raw.get("kind", "plane")
    if kind not in FEATURE_KINDS:
        raise SceneFileError(f"{where}.kind must be one of {', '.join(FEATURE_KINDS)}, got {kind!r}")
    if "point_mm" not in raw:
        raise SceneFileError(f"{where} needs point_mm = [x, y, z] (the part's frame, mm)")
    point = _numbers(raw["point_mm"], 3, f"{where}.point_mm", MAX_EXTENT_MM)
    normal = np.asarray(_numbers(raw.get("normal", [0, 0, 1]), 3, f"{where}.normal"))
    if np.linalg.norm(normal) < 1e-9:
        raise SceneFileError(f"{where}.normal is zero: give the outward direction of the face")
    touches = raw.get("touches", 1 if kind == "point" else 3)
    if not isinstance(touches, int) or isinstance(touches, bool) or not 1 <= touches <= 12:
        raise SceneFileError(f"{where}.touches must be a whole number 1..12, got {touches!r}")
    spread = raw.get("spread_mm", 4.0)
    if not isinstance(spread, (int, float)) or isinstance(spread, bool) or not 0 <= spread <= 50:
        raise SceneFileError(f"{where}.spread_mm must be 0..50 mm, got {spread!r}")
    radius = raw.get("radius_mm", 0.0)
    if kind == "cylinder" and (not isinstance(radius, (int, float)) or isinstance(radius, bool)
                               or not 0.5 <= radius <= 500):
        raise SceneFileError(f"{where}: a cylinder needs radius_mm = 0.5..500, got {radius!r}")
    name = str(raw.get("name", where))
    return Feature(name, kind, point, tuple(float(v) for v in normal / np.linalg.norm(normal)), touches,
                   float(spread), float(radius) if kind == "cylinder" else 0.0)


def _on_hole(raw, pose, board: Breadboard | None, where: str):
    """(world pose, hole, hole origin): a part with ``hole = [i, j]`` is placed relative to that hole."""
    if "hole" not in raw:
        return pose, None, None
    hole = raw["hole"]
    if not (isinstance(hole, list) and len(hole) == 2 and all(isinstance(v, int) and not isinstance(v, bool)
                                                              and abs(v) <= 200 for v in hole)):
        raise SceneFileError(f"{where}.hole must be two whole numbers [i, j] (a breadboard hole), got {hole!r}")
    if board is None:
        raise SceneFileError(f"{where}.hole needs a [breadboard] table (origin_mm, pitch_mm)")
    origin = board.hole_mm(*hole)
    return tuple(o + v for o, v in zip(origin, pose[:3])) + tuple(pose[3:]), tuple(hole), origin


def _part(raw, k: int, folder: Path, names: set[str], board: Breadboard | None = None) -> Part:
    where = f"part {k + 1}"
    if not isinstance(raw, dict):
        raise SceneFileError(f"{where} must be a table ([[part]])")
    _only(raw, {"file", "units", "pose_mm_deg", "name", "color", "feature", "hole"}, where)
    if not isinstance(raw.get("file"), str) or not raw["file"].strip():
        raise SceneFileError(f"{where} needs file = \"PATH\" (a .step/.stp or a mesh: "
                             f"{', '.join(MESH_SUFFIXES)})")
    file = Path(raw["file"]).expanduser()
    file = (file if file.is_absolute() else folder / file).resolve()
    if file.suffix.lower() not in CAD_SUFFIXES + MESH_SUFFIXES:
        raise SceneFileError(f"{where}: {file.name} has an unsupported format; use "
                             f"{', '.join(CAD_SUFFIXES + MESH_SUFFIXES)}")
    name = _name(raw.get("name", re.sub(r"[^A-Za-z0-9_-]", "_", f"{file.stem}_{k}")[:48]), where, names)
    units = raw.get("units")
    if units is not None and units not in MESH_UNITS:
        raise SceneFileError(f"{where}.units must be one of {', '.join(MESH_UNITS)}, got {units!r}")
    if "pose_mm_deg" not in raw:
        raise SceneFileError(f"{where} needs pose_mm_deg = [x, y, z, roll, pitch, yaw] (mm, degrees)")
    pose = _numbers(raw["pose_mm_deg"], 6, f"{where}.pose_mm_deg", MAX_EXTENT_MM)
    if max(abs(a) for a in pose[3:]) > 360:
        raise SceneFileError(f"{where}.pose_mm_deg angles must be within +-360 deg, got {list(pose[3:])}")
    color = None
    if "color" in raw:
        color = _numbers(raw["color"], 4, f"{where}.color")
        if not all(0 <= c <= 1 for c in color):
            raise SceneFileError(f"{where}.color must be r, g, b, a in 0..1, got {list(color)}")
    features = raw.get("feature", [])
    if not isinstance(features, list) or len(features) > MAX_FEATURES:
        raise SceneFileError(f"{where}.feature must be an array of at most {MAX_FEATURES} tables ([[part.feature]])")
    feats = tuple(_feature(f, f"{where} ({name}) feature {j + 1}") for j, f in enumerate(features))
    pose, hole, origin = _on_hole(raw, pose, board, where)
    return Part(name, file, pose, units, color, feats, raw["file"], hole, origin)


def _keepout(raw, k: int, taken: set[str]) -> Keepout:
    """A keep-out box. Its geoms are named ``keepout_<name>_<k>`` beside the parts' ``<name>_<k>``, so its name
    must differ from every part's and keep-out's, and from a part named ``keepout_<name>`` too."""
    where = f"keepout {k + 1}"
    if not isinstance(raw, dict):
        raise SceneFileError(f"{where} must be a table ([[keepout]])")
    _only(raw, {"name", "min_mm", "max_mm"}, where)
    name = _name(raw.get("name", f"keepout_{k}"), where, taken)
    if f"keepout_{name}" in taken:
        raise SceneFileError(f"{where}: the name {name!r} would collide with part 'keepout_{name}'")
    lo = _numbers(raw.get("min_mm"), 3, f"{where}.min_mm", MAX_EXTENT_MM)
    hi = _numbers(raw.get("max_mm"), 3, f"{where}.max_mm", MAX_EXTENT_MM)
    if not all(h - lo_ >= 0.1 for lo_, h in zip(lo, hi)):
        raise SceneFileError(f"{where}: max_mm must exceed min_mm on every axis, got {list(lo)} .. {list(hi)}")
    return Keepout(name, lo, hi)


def read_scene_file(path: Path | str) -> SceneFile:
    """A scene file, validated: every problem is one :class:`SceneFileError` line naming the key."""
    path = Path(path).expanduser().resolve()
    raw = read_toml(path, "scene file", SceneFileError)
    _only(raw, {"scene", "sample", "part", "keepout", "coacd", "breadboard"}, path.name)
    head = raw.get("scene", {})
    if not isinstance(head, dict):
        raise SceneFileError(f"{path.name}: [scene] must be a table")
    _only(head, {"name", "description", "placement_uncertainty_mm", "registered"}, f"{path.name} [scene]")
    board = _breadboard(raw.get("breadboard"), path.name)
    unc = head.get("placement_uncertainty_mm", DEFAULT_PLACEMENT_UNCERTAINTY_MM)
    if not isinstance(unc, (int, float)) or isinstance(unc, bool) or not 0 <= unc <= 50:
        raise SceneFileError(f"{path.name}: placement_uncertainty_mm must be 0..50 mm, got {unc!r}")
    sample = raw.get("sample")
    if not isinstance(sample, dict) or "position_mm" not in sample:
        raise SceneFileError(f"{path.name} needs [sample] position_mm = [x, y, z] (the sensor, world frame, mm)")
    _only(sample, {"position_mm"}, f"{path.name} [sample]")
    sample_mm = _numbers(sample["position_mm"], 3, f"{path.name} [sample] position_mm", MAX_EXTENT_MM)
    if sample_mm[2] <= 0:
        raise SceneFileError(f"{path.name}: the sample must be above the table (z > 0), got z = {sample_mm[2]} mm")
    parts_raw = raw.get("part", [])
    if not isinstance(parts_raw, list) or not parts_raw:
        raise SceneFileError(f"{path.name} lists no parts: add [[part]] tables (file, pose_mm_deg)")
    if len(parts_raw) > MAX_PARTS:
        raise SceneFileError(f"{path.name} lists {len(parts_raw)} parts; a scene file holds at most {MAX_PARTS} "
                             f"(merge small parts into one file)")
    parts: list[Part] = []
    for k, p in enumerate(parts_raw):
        parts.append(_part(p, k, path.parent, {q.name for q in parts}, board))
    keepouts_raw = raw.get("keepout", [])
    if not isinstance(keepouts_raw, list) or len(keepouts_raw) > MAX_KEEPOUTS:
        raise SceneFileError(f"{path.name}: keepout must be an array of at most {MAX_KEEPOUTS} tables ([[keepout]])")
    keepouts: list[Keepout] = []
    for k, box in enumerate(keepouts_raw):
        keepouts.append(_keepout(box, k, {q.name for q in parts} | {b.name for b in keepouts}
                                 | {f"keepout_{b.name}" for b in keepouts}))
    name = head.get("name", path.stem)
    if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9_-]{1,64}", name):
        raise SceneFileError(f"{path.name}: [scene] name must be 1-64 letters, digits, '-' or '_', got {name!r:.60}")
    description = _text(head.get("description", f"scene {name}"), f"{path.name} [scene] description")
    registered = _text(head.get("registered", ""), f"{path.name} [scene] registered", 400)
    return SceneFile(path, name, description, sample_mm, tuple(parts), tuple(keepouts), float(unc),
                     _coacd(raw.get("coacd", {}), path.name), board, registered)


def _breadboard(raw, where: str) -> Breadboard | None:
    if raw is None:
        return None
    if not isinstance(raw, dict):
        raise SceneFileError(f"{where}: [breadboard] must be a table")
    _only(raw, {"origin_mm", "pitch_mm"}, f"{where} [breadboard]")
    origin = _numbers(raw.get("origin_mm"), 3, f"{where} [breadboard] origin_mm", MAX_EXTENT_MM)
    pitch = raw.get("pitch_mm", 25.0)
    if not isinstance(pitch, (int, float)) or isinstance(pitch, bool) or not 5 <= pitch <= 100:
        raise SceneFileError(f"{where} [breadboard] pitch_mm must be 5..100 mm (25 metric, 25.4 imperial), "
                             f"got {pitch!r}")
    return Breadboard(origin, float(pitch))


# --- writing ---------------------------------------------------------------------------------------------------

def _value(v) -> str:
    return toml_value(round(v, 6) if isinstance(v, float) else v)


def _feature_lines(f: Feature) -> list[str]:
    lines = ["", "  [[part.feature]]", f"  name = {_value(f.name)}", f"  kind = {_value(f.kind)}",
             f"  point_mm = {_value(list(f.point_mm))}"]
    if f.kind != "point":
        lines += [f"  normal = {_value(list(f.normal))}", f"  touches = {f.touches}",
                  f"  spread_mm = {_value(f.spread_mm)}"]
    if f.kind == "cylinder":
        lines.append(f"  radius_mm = {_value(f.radius_mm)}")
    return lines


def scene_file_text(scene: SceneFile) -> str:
    """The TOML of ``scene`` (what ``scene add``, ``scene move`` and ``register --write`` write)."""
    lines = [WRITTEN_MARK, "[scene]", f"name = {_value(scene.name)}", f"description = {_value(scene.description)}",
             f"placement_uncertainty_mm = {_value(scene.placement_uncertainty_mm)}"]
    if scene.registered:
        lines.append(f"registered = {_value(scene.registered)}")
    lines += ["", "[sample]", f"position_mm = {_value(list(scene.sample_mm))}"]
    if scene.breadboard:
        lines += ["", "[breadboard]", f"origin_mm = {_value(list(scene.breadboard.origin_mm))}",
                  f"pitch_mm = {_value(scene.breadboard.pitch_mm)}"]
    if scene.coacd:
        lines += ["", "[coacd]"] + [f"{k} = {_value(v)}" for k, v in sorted(scene.coacd.items())]
    for p in scene.parts:
        pose = list(p.pose_mm_deg)
        if p.hole is not None:  # written back relative to its hole
            pose = [v - o for v, o in zip(pose[:3], p.hole_origin_mm)] + pose[3:]
        lines += ["", "[[part]]", f"name = {_value(p.name)}", f"file = {_value(p.source or str(p.file))}"]
        if p.hole is not None:
            lines.append(f"hole = {_value(list(p.hole))}")
        lines.append(f"pose_mm_deg = {_value(pose)}")
        if p.units:
            lines.append(f"units = {_value(p.units)}")
        if p.color:
            lines.append(f"color = {_value(list(p.color))}")
        for f in p.features:
            lines += _feature_lines(f)
    for k in scene.keepouts:
        lines += ["", "[[keepout]]", f"name = {_value(k.name)}", f"min_mm = {_value(list(k.min_mm))}",
                  f"max_mm = {_value(list(k.max_mm))}"]
    return "\n".join(lines) + "\n"


def write_scene_file(scene: SceneFile, path: Path | str | None = None) -> Path:
    """Write ``scene`` (atomically) to ``path`` (default: its own file). The first time magtwin rewrites a file
    it did not write, the original is kept beside it as ``NAME.toml.orig`` (its comments are not carried over)."""
    path = Path(path or scene.path)
    if path.exists():
        text = path.read_text(encoding="utf-8", errors="replace")
        orig = path.with_name(path.name + ".orig")
        if not text.startswith(WRITTEN_MARK) and not orig.exists():
            atomic_write_text(orig, text)
    checked_scene_file(scene, path)
    return atomic_write_text(path, scene_file_text(scene))


def checked_scene_file(scene: SceneFile, path: Path | str | None = None) -> SceneFile:
    """``scene`` as it reads back once written at ``path`` (default its own file): what an edit would write must
    pass every check of ``read_scene_file``, or SceneFileError and nothing changes."""
    path = Path(path or scene.path)
    with scratch_file(path.parent, f".{path.stem}.check.", ".toml") as trial:  # beside it: parts resolve the same
        return read_scene_file(atomic_write_text(trial, scene_file_text(scene)))


def geometry_digest(scene: SceneFile) -> str:
    """16 hex digits of the SHA-256 of what a registration measured: every part's file content and pose, the
    sample and the keep-outs (mm rounded to 1 um). ``scene register --write`` puts it in the ``registered`` note,
    and ``scene accept`` accepts only a note whose digest is the file's: a note typed by hand, or a file edited
    since its registration, is refused."""
    import hashlib

    def files(p: Part) -> str:
        try:
            return hashlib.sha256(p.file.read_bytes()).hexdigest()
        except OSError:
            return "missing"

    data = {"parts": [[p.name, files(p), [round(v, 3) for v in p.pose_mm_deg]] for p in scene.parts],
            "sample": [round(v, 3) for v in scene.sample_mm],
            "keepouts": [[k.name, [round(v, 3) for v in (*k.min_mm, *k.max_mm)]] for k in scene.keepouts]}
    return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()[:16]


REGISTERED_NOTE = re.compile(r".*; geometry ([0-9a-f]{16})$")


def check_registration(scene: SceneFile) -> None:
    """SceneFileError unless ``scene.registered`` is a note ``scene register --write`` wrote for this very
    geometry (``geometry_digest``)."""
    found = REGISTERED_NOTE.fullmatch(scene.registered)
    if not scene.registered:
        raise SceneFileError(f"{scene.path.name} has not been registered (no [scene] registered): run magtwin scene "
                             f"register --write first")
    if found is None:
        raise SceneFileError(f"{scene.path.name}: [scene] registered = {scene.registered!r:.60} was not written by "
                             f"magtwin scene register --write (no geometry digest): register again")
    if found.group(1) != geometry_digest(scene):
        raise SceneFileError(f"{scene.path.name} changed since it was registered (a part, the sample or a keep-out "
                             f"moved, or a part file changed): register again before accepting")


def _pose_of(T: np.ndarray) -> tuple[float, ...]:
    from scipy.spatial.transform import Rotation

    rpy = Rotation.from_matrix(T[:3, :3]).as_euler("xyz", degrees=True)
    return tuple(float(round(v, 6)) for v in (*(T[:3, 3] * 1e3), *rpy))


def moved_scene(scene: SceneFile, correction: np.ndarray, placement_uncertainty_mm: float | None = None) -> SceneFile:
    """``scene`` with its whole apparatus (parts, sample, keep-outs) moved by ``correction`` (4, 4, world -> world,
    m): what a registration writes back, and the true apparatus of a rehearsal. A keep-out box becomes the
    axis-aligned box around its moved corners."""
    # A moved part is no longer on the file's hole grid (the board moved with it): its pose is written absolute.
    parts = tuple(replace(p, pose_mm_deg=_pose_of(correction @ p.transform()), hole=None, hole_origin_mm=None)
                  for p in scene.parts)
    sample = correction[:3, :3] @ (np.asarray(scene.sample_mm) * 1e-3) + correction[:3, 3]
    keepouts = []
    for k in scene.keepouts:
        lo, hi = np.asarray(k.min_mm), np.asarray(k.max_mm)
        corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
        moved = corners @ correction[:3, :3].T + correction[:3, 3] * 1e3
        keepouts.append(replace(k, min_mm=tuple(moved.min(0)), max_mm=tuple(moved.max(0))))
    unc = scene.placement_uncertainty_mm if placement_uncertainty_mm is None else placement_uncertainty_mm
    return replace(scene, parts=parts, sample_mm=tuple(float(v) for v in sample * 1e3), keepouts=tuple(keepouts),
                   placement_uncertainty_mm=float(unc), breadboard=None)
