"""Building a scene file (``twin.model.scene_file``) into the MJCF every command loads.

Each part's file is loaded in its own frame (STEP through cascadio in its declared unit, meshes in the part's
``units``), decomposed into convex parts by coacd *in that frame* and cached by the file's content hash and the
coacd parameters: moving a part, or building the same part file twice in one scene, decomposes nothing again.
The parts are then placed by their poses and written as ``DIR/scene.xml`` (``twin.model.scenes.write_scene``:
the Ned2 included, the table, a ``sensor`` site at the sample, keep-out boxes as solid boxes), beside a
``scene.json`` report, a rerun recording ``scene.rrd`` and PNG views for a visual check
(``docs/scene_files.md`` section 2).
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from twin.core.errors import MagtwinError
from twin.core.io import check_replaceable, write_json
from twin.model.scene_file import MESH_UNITS, Part, SceneFile, read_scene_file
from twin.model.scenes import (
    COACD_DEFAULTS,
    GENERATED_MARK,
    SceneError,
    SceneSpec,
    _inside_hull,
    _usable_parts,
    cached_decomposition,
    load_mesh,
    write_scene,
)

KEEPOUT_RGBA = (0.9, 0.2, 0.2, 0.25)
# coacd for scene-file parts: a finer concavity threshold than the built-in scenes' 0.05, which left a 25 mm
# aperture's hulls 1.4 mm inside the bore; 0.03 keeps every hull within 0.6 mm of the source surface for the
# parts under assets/parts (tests/test_scene_files.py). A scene file's [coacd] table overrides it.
SCENE_FILE_COACD = {"threshold": 0.03}
VIEWS = {"front": (180.0, -25.0), "side": (90.0, -25.0), "top": (180.0, -89.0)}  # azimuth, elevation (deg)


@dataclass(frozen=True)
class PartGeometry:
    """One part, built: its source surface and its convex parts, both in the world frame (m)."""

    part: Part
    surface: object  # trimesh.Trimesh, world frame
    hulls: list[np.ndarray]
    cache_hit: bool
    notes: tuple[str, ...]


@dataclass(frozen=True)
class SceneBuild:
    scene: SceneFile
    path: Path  # DIR/scene.xml
    parts: list[PartGeometry]
    seconds: float

    @property
    def n_hulls(self) -> int:
        return sum(len(p.hulls) for p in self.parts)

    def report(self) -> dict:
        return {"scene": str(self.path), "scene_file": str(self.scene.path), "name": self.scene.name,
                "n_parts": len(self.parts), "n_convex_parts": self.n_hulls,
                "decomposed": [p.part.name for p in self.parts if not p.cache_hit],
                "from_cache": [p.part.name for p in self.parts if p.cache_hit],
                "parts": {p.part.name: {"file": str(p.part.file), "convex_parts": len(p.hulls),
                                        "notes": list(p.notes)} for p in self.parts},
                "seconds": round(self.seconds, 3)}


def _part_scale(part: Part) -> float:
    """Metres per file unit: STEP arrives in metres (its declared unit converted), a mesh is in ``units``."""
    return 1.0 if part.is_cad else MESH_UNITS[part.units or "mm"]


def part_surface_local(part: Part):
    """The part's source surface in its own frame, metres (a processed trimesh)."""
    mesh = load_mesh(part.file).copy()
    mesh.apply_scale(_part_scale(part))
    return mesh


def _notes(part: Part, mesh) -> tuple[str, ...]:
    notes = []
    if not mesh.is_watertight:
        notes.append(f"{part.file.name} is not watertight: the decomposition may fill or miss thin parts")
    extent = float(np.max(mesh.extents))
    unit = "its STEP unit" if part.is_cad else (part.units or "mm")
    if extent > 2.0:
        notes.append(f"{part.file.name} is {extent:.1f} m across in {unit}: is it in mm?")
    elif extent < 0.002:
        notes.append(f"{part.file.name} is {extent * 1e3:.2f} mm across in {unit}: is it in m?")
    return tuple(notes)


def build_part(part: Part, coacd_params: dict) -> PartGeometry:
    """Load, decompose (or take from the cache) and place one part."""
    local = part_surface_local(part)
    hulls, hit = cached_decomposition(part.file, [_part_scale(part)], np.asarray(local.vertices),
                                      np.asarray(local.faces), coacd_params)
    hulls, dropped = _usable_parts(hulls)
    notes = _notes(part, local) + ((f"{dropped} flat parts of the decomposition left out",) if dropped else ())
    if not hulls:
        raise SceneError(f"part {part.name} ({part.file.name}) decomposes into no solid part (a flat or open "
                         f"surface?)")
    T = part.transform()
    placed = [h @ T[:3, :3].T + T[:3, 3] for h in hulls]
    surface = local.copy()
    surface.apply_transform(T)
    return PartGeometry(part, surface, placed, hit, notes)


def _keepout_boxes(scene: SceneFile) -> dict[str, list[np.ndarray]]:
    out = {}
    for k in scene.keepouts:
        lo, hi = np.asarray(k.min_mm) * 1e-3, np.asarray(k.max_mm) * 1e-3
        corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
        out[f"keepout_{k.name}"] = [corners]
    return out


def scene_spec(scene: SceneFile, parts: list[PartGeometry]) -> SceneSpec:
    """The MJCF content of a built scene: one component per part (its convex parts), keep-outs as boxes."""
    sample = np.asarray(scene.sample_mm) * 1e-3
    for p in parts:
        inside = [k for k, h in enumerate(p.hulls) if _inside_hull(h, sample)]
        if inside:
            raise SceneError(f"the sample point {list(scene.sample_mm)} mm is inside part {p.part.name}: give "
                             f"[sample] position_mm where the sensor really is")
    components = {p.part.name: p.hulls for p in parts}
    colors = {p.part.name: p.part.color for p in parts if p.part.color}
    boxes = _keepout_boxes(scene)
    colors.update({name: KEEPOUT_RGBA for name in boxes})
    return SceneSpec(scene.name, f"{scene.description}: built from {scene.path.name}, {len(parts)} parts",
                     tuple(sample), {**components, **boxes}, colors, scene.placement_uncertainty_mm * 1e-3)


def build_geometry(scene: SceneFile) -> list[PartGeometry]:
    params = {**COACD_DEFAULTS, **SCENE_FILE_COACD, **scene.coacd}
    return [build_part(p, params) for p in scene.parts]


def build_scene(scene_file: Path | str | SceneFile, out_dir: Path | str, *, views: bool = True) -> SceneBuild:
    """Build ``scene_file`` into ``out_dir/scene.xml`` (checked to load with the robot before it replaces an
    earlier build) with ``scene.json``, and, when ``views``, ``scene.rrd`` and ``views/*.png``."""
    t0 = time.perf_counter()
    scene = scene_file if isinstance(scene_file, SceneFile) else read_scene_file(scene_file)
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise SceneError(f"--out {out_dir} is a file: give a folder")
    target = check_replaceable(out_dir / "scene.xml", _is_built_scene, "scene")
    _check_out_dir(out_dir, target)
    parts = build_geometry(scene)
    spec = scene_spec(scene, parts)
    out_dir.mkdir(parents=True, exist_ok=True)
    _write_loading(target, spec)
    build = SceneBuild(scene, target, parts, time.perf_counter() - t0)
    report = build.report()
    if views:
        report["views"] = write_views(target, out_dir)
    write_json(out_dir / "scene.json", report)
    return build


BUILD_FILES = ("scene.json", "scene.rrd", "views")


def _check_out_dir(out_dir: Path, target: Path) -> None:
    """A build writes scene.json, scene.rrd and views/ beside scene.xml: into a folder that holds none of them,
    or one where a scene magtwin built stands (so they are its own), never over someone else's files."""
    present = [name for name in BUILD_FILES if (out_dir / name).exists()]
    if present and not target.exists():
        raise SceneError(f"--out {out_dir} holds {', '.join(present)} but no scene magtwin built: not writing over "
                         f"them (choose another folder)")


def _is_built_scene(path: Path) -> bool:
    return GENERATED_MARK in path.read_text(encoding="utf-8", errors="replace")[:4000]


def _write_loading(target: Path, spec: SceneSpec) -> None:
    """Write the scene beside ``target``, load it with the robot, and only then put it in place."""
    from twin.bench.setup import Setup
    from twin.model.assembly import build_model

    trial = write_scene(target.with_name(f".{target.stem}.check.xml"), spec)
    try:
        build_model(Setup(scene=str(trial)))
    except MagtwinError as err:
        raise SceneError(f"the built scene does not load: {err}") from None
    finally:
        trial.unlink(missing_ok=True)
    write_scene(target, spec)


def write_views(scene_xml: Path, out_dir: Path) -> dict:
    """PNG views of the built scene (the arm at home) and a rerun recording of it; what could not be drawn is
    said in the result, not raised (a machine without OpenGL still builds scenes)."""
    from twin.bench.ned2 import HOME
    from twin.bench.setup import Setup
    from twin.model.twin import Twin

    twin = Twin(Setup(scene=str(scene_xml)))
    out: dict = {"png": [], "rrd": None}
    try:
        out["png"] = _render_views(twin, out_dir / "views")
    except Exception as err:  # noqa: BLE001 - no GL context, no EGL: the build stands without pictures
        out["png_error"] = f"views not drawn: {type(err).__name__}: {err}"[:200]
    from twin.model.recording import Recorder

    rec = Recorder(out_dir / "scene.rrd", application_id="magtwin-scene")
    rec.log_model(twin)
    rec.log_frame(twin, np.array(HOME))
    for png in out["png"]:
        rec.log_image(f"views/{Path(png).stem}", png)
    rec.close()
    out["rrd"] = str(out_dir / "scene.rrd")
    return out


def _render_views(twin, folder: Path) -> list[str]:
    import matplotlib.image
    import mujoco

    model = twin.assembly.model
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    folder.mkdir(parents=True, exist_ok=True)
    cam = mujoco.MjvCamera()
    cam.lookat[:] = twin.sensor_pos  # the apparatus around the sample, the arm at home behind it
    cam.distance = 0.9
    paths = []
    with mujoco.Renderer(model, height=480, width=640) as renderer:
        for name, (azimuth, elevation) in VIEWS.items():
            cam.azimuth, cam.elevation = azimuth, elevation
            renderer.update_scene(data, camera=cam)
            path = folder / f"{name}.png"
            matplotlib.image.imsave(path, renderer.render())
            paths.append(str(path))
    return paths
