"""Scenes: lab setups as convex collision parts, written as MJCF that includes the Ned2.

Every scene (built-in or imported) is one XML file: ``<include>`` of ``ned2.xml``, the table, the setup's
convex parts as inline meshes (MuJoCo builds each part's hull from its vertices), and a ``sensor`` site at
the sample. A non-convex mesh collides in MuJoCo as its convex hull (a ball in a tube's bore touches it), so
non-convex components are split by coacd first. Parts are named ``<component>_<k>`` so that a contact says
which part of the setup it is.

User scenes live in ``$MAGTWIN_HOME/scenes`` (default ``~/.local/share/magtwin``); coacd results are cached in
``$MAGTWIN_HOME/cache`` by the SHA-256 of the mesh file and of every parameter that changes the parts.
"""
from __future__ import annotations

import hashlib
import json
import os
import re
import warnings
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from twin.core.assets import asset, builtin_scenes, magtwin_home, user_scenes_dir
from twin.core.errors import MagtwinError
from twin.core.io import atomic_write_text, scratch_file
from twin.core.rotations import rpy_to_matrix
from twin.core.textfiles import check_regular_file

COACD_DEFAULTS = {"threshold": 0.05, "seed": 0, "max_convex_hull": -1, "preprocess_resolution": 50}
TABLE = {"size": (0.45, 0.45, 0.01), "pos": (0.15, 0.0, -0.01)}  # optical table top, surface at z = 0
GENERATED_MARK = "(generated; edit the generator, not this file)"  # how a scene magtwin wrote is recognised


class SceneError(MagtwinError):
    """A scene or mesh cannot be used."""


def decompose(vertices: np.ndarray, faces: np.ndarray, **params) -> list[np.ndarray]:
    """Convex parts (vertex arrays) of a mesh: itself if convex, else coacd's decomposition."""
    import trimesh

    mesh = trimesh.Trimesh(vertices, faces, process=True)
    if mesh.is_convex:
        return [np.asarray(mesh.vertices)]
    import coacd

    coacd.set_log_level("error")
    opts = {**COACD_DEFAULTS, **params}
    parts = coacd.run_coacd(coacd.Mesh(np.asarray(mesh.vertices), np.asarray(mesh.faces)), **opts)
    return [np.asarray(v) for v, _ in parts]


@dataclass(frozen=True)
class SceneSpec:
    name: str
    description: str
    sample_point_m: tuple[float, float, float]
    components: dict[str, list[np.ndarray]]  # component name -> convex parts (world vertices, m)
    colors: dict[str, tuple[float, float, float, float]] | None = None
    # Added to the safety margin of every robot-apparatus pair (MuJoCo sums the two geoms' gaps): how far the
    # real apparatus may be from this model until it is registered (docs/scene_files.md section 3).
    placement_gap_m: float = 0.0


def write_scene(path: Path | str, scene: SceneSpec) -> Path:
    """Write the scene XML (atomically). The robot is included by a path relative to the scene file when it
    can be, so the built-in scenes move with the package."""
    path = Path(path)
    robot = asset("mjcf", "ned2.xml")
    try:
        include = os.path.relpath(robot, path.parent.resolve())
    except ValueError:
        include = str(robot)
    root = ET.Element("mujoco", model=scene.name)
    root.append(ET.Comment(f" {comment_text(scene.description)} {GENERATED_MARK} "))
    ET.SubElement(root, "include", file=include)
    assets = ET.SubElement(root, "asset")
    world = ET.SubElement(root, "worldbody")
    ET.SubElement(world, "light", pos="0.3 -0.5 1.5", dir="-0.2 0.4 -1", directional="true")
    ET.SubElement(world, "geom", name="table", type="box", size=_fmt(TABLE["size"]), pos=_fmt(TABLE["pos"]),
                  rgba="0.3 0.32 0.35 1")
    palette = scene.colors or {}
    for comp, parts in scene.components.items():
        rgba = _fmt(palette.get(comp, (0.75, 0.6, 0.35, 1)))
        for k, verts in enumerate(parts):
            name = f"{comp}_{k}"
            ET.SubElement(assets, "mesh", name=name, vertex=" ".join(f"{v:.6f}" for v in np.ravel(verts)))
            geom = ET.SubElement(world, "geom", name=name, type="mesh", mesh=name, rgba=rgba)
            if scene.placement_gap_m > 0:
                geom.set("gap", f"{scene.placement_gap_m:.6g}")
    ET.SubElement(world, "site", name="sensor", pos=_fmt(scene.sample_point_m), size="0.002", rgba="1 1 0 1")
    contact = ET.SubElement(root, "contact")
    ET.SubElement(contact, "exclude", body1="world", body2="base_link")
    ET.indent(root)
    return atomic_write_text(path, ET.tostring(root, encoding="unicode") + "\n")


def _fmt(values) -> str:
    return " ".join(f"{float(v):.6g}" for v in values)


def comment_text(text: str, limit: int = 200) -> str:
    """``text`` made safe inside an XML comment: ElementTree writes comments verbatim, so a ``--`` (and with it
    ``-->``) would end the comment and let the rest of the text become MJCF (a scene file's description could
    switch collision checking off). Control characters become spaces, dash runs one dash, at most ``limit``
    characters."""
    text = "".join(c if c.isprintable() else " " for c in str(text))[:limit]
    return re.sub(r"-{2,}", "-", text).strip("-").strip()


# --- import of the user's own CAD ---------------------------------------------------------------------------

UNITS = {"mm": 1e-3, "m": 1.0}
MAX_IMPORT_EXTENT_M = 4.0  # an imported setup larger than this is in the wrong unit
# what trimesh reads (STEP/STP through cascadio, which converts to metres: a STEP file's declared unit is honoured)
MESH_FORMATS = (".stl", ".obj", ".ply", ".glb", ".gltf", ".3mf", ".step", ".stp")


@dataclass(frozen=True)
class ImportResult:
    path: Path
    n_parts: int
    cache_hit: bool
    warnings: tuple[str, ...]


MAX_MESH_FACES = 100_000  # coacd takes about a minute there (22 s for 38k faces); vendor parts are far smaller
MAX_MESH_BODIES = 64  # separate pieces in one part file; a triangle soup is thousands (and stalls coacd)
MAX_MESH_COORDINATE = 1e6  # in the file's own unit: 1 km in mm; beyond it qhull itself fails


def _mesh_resolver(folder: Path):
    """trimesh's file resolver for the files a mesh names (an OBJ's ``mtllib``, a glTF's buffers), limited to
    regular files in the mesh's folder: a fifo or device named there would block the read for ever. A material
    that is missing or not a regular file is left out (materials are optional: only the shape matters)."""
    from trimesh.resolvers import FilePathResolver

    class RegularFiles(FilePathResolver):
        def get(self, name: str):
            path = (folder / str(name).strip()).resolve()
            try:
                check_regular_file(path, "file", SceneError)
            except SceneError:
                raise FileNotFoundError(name) from None
            return super().get(name)

    return RegularFiles(str(folder))


def _check_shape(raw, name: str) -> None:
    """SceneError naming the first reason ``raw`` (unprocessed) is no solid part: no triangles, a non-finite or
    absurd coordinate, too many triangles, or a soup of separate pieces."""
    import trimesh

    if not isinstance(raw, trimesh.Trimesh) or len(raw.faces) == 0:
        raise SceneError(f"mesh file {name} holds no triangles")
    bad = np.flatnonzero(~np.all(np.isfinite(raw.vertices), axis=1))
    if len(bad):
        raise SceneError(f"mesh file {name}: vertex {bad[0] + 1} (of {len(raw.vertices)}) has a non-finite "
                         f"coordinate {raw.vertices[bad[0]].tolist()}; fix the file")
    far = np.flatnonzero(np.max(np.abs(raw.vertices), axis=1) > MAX_MESH_COORDINATE)
    if len(far):
        raise SceneError(f"mesh file {name}: vertex {far[0] + 1} is at {raw.vertices[far[0]].tolist()}, beyond "
                         f"{MAX_MESH_COORDINATE:g} in the file's unit: not a lab part; fix the file")
    if len(raw.faces) > MAX_MESH_FACES:
        raise SceneError(f"mesh file {name} has {len(raw.faces)} triangles, more than {MAX_MESH_FACES}: simplify it "
                         f"(a coarser STEP export or mesh decimation); collision parts need no fine detail")


def load_mesh(mesh_path: Path | str):
    """A mesh or CAD file as one processed trimesh (its own units; STEP in metres), or one SceneError line."""
    import trimesh

    mesh_path = Path(mesh_path)

    check_regular_file(mesh_path, "mesh file", SceneError)
    if not mesh_path.is_file():
        raise SceneError(f"mesh file {mesh_path} does not exist")
    if mesh_path.suffix.lower() not in MESH_FORMATS:
        raise SceneError(f"mesh file {mesh_path.name}: unsupported format {mesh_path.suffix!r}; use "
                         f"{', '.join(MESH_FORMATS)}")
    try:  # unprocessed first: trimesh's processing drops non-finite vertices (and their faces) without a word
        raw = trimesh.load(mesh_path, force="mesh", process=False,  # STEP through cascadio, in metres
                           resolver=_mesh_resolver(mesh_path.resolve().parent))
    except Exception as err:  # noqa: BLE001 - trimesh raises many types for corrupt files
        raise SceneError(f"mesh file {mesh_path.name} cannot be read: {err}") from None
    _check_shape(raw, mesh_path.name)
    mesh = trimesh.Trimesh(raw.vertices, raw.faces, process=True)
    if len(mesh.faces) == 0:
        raise SceneError(f"mesh file {mesh_path.name} holds no triangles of nonzero area")
    if mesh.body_count > MAX_MESH_BODIES:
        raise SceneError(f"mesh file {mesh_path.name} is {mesh.body_count} separate pieces, more than "
                         f"{MAX_MESH_BODIES}: not one solid part (a triangle soup?); export it as solids, or as "
                         f"several parts")
    return mesh


def import_scene(mesh_path: Path | str, name: str, units: str, pose_xyz_rpy, sample_xyz,
                 out_dir: Path | None = None, **coacd_params) -> ImportResult:
    """Decompose the user's mesh (in ``units``, placed by ``pose`` = x y z in those units and roll pitch yaw in
    degrees, relative to the robot base) and write it as scene ``name``. ``sample_xyz`` is the sensor point in the
    same units, world frame."""
    mesh_path = Path(mesh_path)
    if units not in UNITS:
        raise SceneError(f"units must be one of {', '.join(UNITS)}, got {units!r}")
    _check_name(name, out_dir or user_scenes_dir())
    scale = UNITS[units]
    mesh = load_mesh(mesh_path)
    notes = []
    if not mesh.is_watertight:
        notes.append(f"{mesh_path.name} is not watertight: the decomposition may fill or miss thin parts")
    mesh_scale = 1.0 if mesh_path.suffix.lower() in (".step", ".stp") else scale  # STEP arrives in metres
    extent = float(np.max(mesh.extents)) * mesh_scale
    if extent > MAX_IMPORT_EXTENT_M:
        raise SceneError(f"{mesh_path.name} is {extent:.1f} m across in {units}: not a lab setup within the Ned2's "
                         f"reach (at most {MAX_IMPORT_EXTENT_M:g} m); is it in mm (--units mm)?")
    if extent < 0.01:
        notes.append(f"{mesh_path.name} is {extent * 1e3:.2f} mm across in {units}: is it in m?")
    for note in notes:
        warnings.warn(note, stacklevel=2)
    pose = np.asarray(pose_xyz_rpy, float)
    sample = np.asarray(sample_xyz, float) * scale
    if pose.shape != (6,) or sample.shape != (3,) or not (np.all(np.isfinite(pose)) and np.all(np.isfinite(sample))):
        raise SceneError("pose needs X Y Z ROLL PITCH YAW and sample X Y Z, all finite")
    R = rpy_to_matrix(np.radians(pose[3:]))
    vertices = (np.asarray(mesh.vertices) * mesh_scale) @ R.T + pose[:3] * scale

    if sample[2] <= 0:
        raise SceneError(f"the sample point must be above the table (z > 0), got z = {sample[2] * 1e3:.1f} mm")
    parts, hit = _parts(mesh_path, vertices, np.asarray(mesh.faces), units, pose, coacd_params)
    parts, dropped = usable_parts(parts)
    if dropped:
        notes.append(f"{dropped} degenerate (flat) parts of the decomposition were left out")
    if not parts:
        raise SceneError(f"{mesh_path.name} decomposes into no solid part (is it a flat or open surface?)")
    inside = [k for k, p in enumerate(parts) if inside_hull(p, sample)]
    if inside:
        raise SceneError(f"the sample point is inside the imported setup (part {inside[0]}): give --sample where "
                         f"the sensor really is, in the same units and frame as the mesh")
    spec = SceneSpec(name, f"imported from {mesh_path.name} ({units}), {len(parts)} coacd parts", tuple(sample),
                     {"import": parts})
    path = _write_checked(out_dir or user_scenes_dir(), name, spec)
    return ImportResult(path, len(parts), hit, tuple(notes))


def _check_name(name: str, out_dir: Path) -> None:
    if not name or len(name) > 64 or not all(c.isalnum() or c in "-_" for c in name):
        raise SceneError(f"scene name must be 1-64 letters, digits, '-' or '_', got {name!r}")
    if name in builtin_scenes():
        raise SceneError(f"{name!r} is a built-in scene: give your scene another name")
    existing = out_dir / f"{name}.xml"
    if existing.exists():
        try:
            ours = GENERATED_MARK in existing.read_text(encoding="utf-8", errors="replace")[:2000]
        except OSError:
            ours = False
        if not ours:
            raise SceneError(f"{existing} exists and magtwin did not write it: not replacing it (choose another name)")


def _parts(mesh_path: Path, vertices, faces, units, pose, coacd_params) -> tuple[list[np.ndarray], bool]:
    """The convex parts, from the cache (keyed by the mesh's hash and every parameter) or from coacd."""
    return cached_decomposition(mesh_path, [units, pose.tolist()], vertices, faces, coacd_params)


def cached_decomposition(mesh_path: Path, key_extra: list, vertices, faces, coacd_params: dict
                         ) -> tuple[list[np.ndarray], bool]:
    """coacd's parts of (vertices, faces), cached in ``$MAGTWIN_HOME/cache`` under the SHA-256 of the mesh file,
    of ``key_extra`` (whatever else changes the vertices: units, a pose) and of the coacd parameters; and whether
    they came from the cache."""
    params = {**COACD_DEFAULTS, **coacd_params}
    key = hashlib.sha256(mesh_path.read_bytes()).hexdigest()
    key = hashlib.sha256((key + json.dumps([*key_extra, params], sort_keys=True)).encode()).hexdigest()
    cache = magtwin_home() / "cache" / f"{key}.npz"
    try:
        with np.load(cache) as data:
            return [data[k] for k in sorted(data.files, key=lambda s: int(s[1:]))], True
    except (OSError, ValueError, KeyError):  # no cache entry, or a damaged one: decompose again
        pass
    parts = decompose(vertices, faces, **params)
    cache.parent.mkdir(parents=True, exist_ok=True)
    with scratch_file(cache.parent, f".{cache.stem}.", ".tmp.npz") as tmp:
        np.savez(tmp, **{f"p{i}": p for i, p in enumerate(parts)})
        tmp.replace(cache)
    return parts, False


def usable_parts(parts) -> tuple[list[np.ndarray], int]:
    """Parts that are solids (at least 4 vertices not in one plane); MuJoCo cannot build a hull of the others."""
    keep = [p for p in parts if len(p) >= 4 and np.all(np.isfinite(p))
            and np.linalg.matrix_rank(p - p.mean(0), tol=1e-7) == 3]
    return keep, len(parts) - len(keep)


def inside_hull(vertices: np.ndarray, point: np.ndarray, depth: float = 1e-3) -> bool:
    from scipy.spatial import ConvexHull

    eq = ConvexHull(vertices).equations
    return bool(np.all(eq[:, :3] @ point + eq[:, 3] < -depth))


def _write_checked(out_dir: Path, name: str, spec: SceneSpec) -> Path:
    """Write the scene beside its final place, load it with the robot, and only then put it in place: a scene
    that does not load never replaces a working one."""
    from twin.bench.setup import Setup
    from twin.core.errors import MagtwinError
    from twin.model.assembly import build_model

    out_dir.mkdir(parents=True, exist_ok=True)
    with scratch_file(out_dir, f".{name}.check.", ".xml") as trial:
        write_scene(trial, spec)
        try:
            build_model(Setup(scene=str(trial)))
        except MagtwinError as err:
            raise SceneError(f"the imported scene does not load: {err}") from None
    final = out_dir / f"{name}.xml"
    write_scene(final, spec)
    return final
