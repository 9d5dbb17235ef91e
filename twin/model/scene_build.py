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
from twin.core.io import OutputFolder, scratch_file, write_json
from twin.model.scene_file import MAX_EXTENT_MM, MESH_UNITS, Part, SceneFile, read_scene_file
from twin.model.scenes import (
    COACD_DEFAULTS,
    GENERATED_MARK,
    SceneError,
    SceneSpec,
    cached_decomposition,
    inside_hull,
    load_mesh,
    usable_parts,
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
    hulls, dropped = usable_parts(hulls)
    notes = _notes(part, local) + ((f"{dropped} flat parts of the decomposition left out",) if dropped else ())
    if not hulls:
        raise SceneError(f"part {part.name} ({part.file.name}) decomposes into no solid part (a flat or open "
                         f"surface?)")
    T = part.transform()
    placed = [h @ T[:3, :3].T + T[:3, 3] for h in hulls]
    surface = local.copy()
    surface.apply_transform(T)
    _check_within_reach(part, surface)
    return PartGeometry(part, surface, placed, hit, notes)


def _check_within_reach(part: Part, surface) -> None:
    """SceneError when the placed part reaches beyond MAX_EXTENT_MM of the robot base: nothing there matters to a
    Ned2 (it reaches 440 mm), and such a part is almost always in the wrong unit."""
    far = float(np.max(np.linalg.norm(surface.vertices, axis=1))) * 1e3
    if far > MAX_EXTENT_MM:
        unit = "its STEP unit" if part.is_cad else f"units = {part.units or 'mm'!r}"
        raise SceneError(f"part {part.name} ({part.file.name}, {unit}) reaches {far / 1e3:.1f} m from the robot "
                         f"base; scene files hold parts within {MAX_EXTENT_MM / 1e3:g} m (is the unit right?)")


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
        inside = [k for k, h in enumerate(p.hulls) if inside_hull(h, sample)]
        if inside:
            raise SceneError(f"the sample point {list(scene.sample_mm)} mm is inside part {p.part.name}: give "
                             f"[sample] position_mm where the sensor really is")
    components = {p.part.name: p.hulls for p in parts}
    colors = {p.part.name: p.part.color for p in parts if p.part.color}
    boxes = _keepout_boxes(scene)
    colors.update({name: KEEPOUT_RGBA for name in boxes})
    return SceneSpec(scene.name, f"{scene.description}: built from {scene.path.name}, {len(parts)} parts",
                     tuple(sample), {**components, **boxes}, colors, scene.placement_uncertainty_mm * 1e-3)


def build_geometry(scene: SceneFile, progress=None) -> list[PartGeometry]:
    """Every part built (``build_part``); ``progress(done, total)`` after each."""
    params = {**COACD_DEFAULTS, **SCENE_FILE_COACD, **scene.coacd}
    out = []
    for p in scene.parts:
        out.append(build_part(p, params))
        if progress:
            progress(len(out), len(scene.parts))
    return out


def build_scene(scene_file: Path | str | SceneFile, out_dir: Path | str, *, views: bool = True,
                progress=None) -> SceneBuild:
    """Build ``scene_file`` into ``out_dir/scene.xml`` with ``scene.json`` and, when ``views``, ``scene.rrd`` and
    ``views/*.png``. The folder is written as a whole (``twin.core.io.OutputFolder``): into a new or empty folder
    or one a scene build made, never through a link or over a file of the user's, and only once the written
    scene has loaded with the robot and holds exactly the file's parts (``check_holds``). ``progress(done,
    total)`` is told each part built."""
    t0 = time.perf_counter()
    scene = scene_file if isinstance(scene_file, SceneFile) else read_scene_file(scene_file)
    out_dir = Path(out_dir)
    folder = OutputFolder(out_dir, "scene build", adopt=_earlier_build)
    parts = build_geometry(scene, progress)
    spec = scene_spec(scene, parts)
    with folder as tmp:
        _write_loading(tmp / "scene.xml", spec)
        build = SceneBuild(scene, out_dir / "scene.xml", parts, time.perf_counter() - t0)
        report = build.report()
        if views:
            report["views"] = _moved_paths(write_views(tmp / "scene.xml", tmp), tmp, out_dir)
        write_json(tmp / "scene.json", report)
    return build


BUILD_FILES = ("scene.xml", "scene.json", "scene.rrd")


def _earlier_build(folder: Path) -> bool:
    """A build folder an earlier magtwin wrote (before builds kept a manifest): a magtwin scene.xml and nothing
    but the files a build writes, all regular files (no link, no other file of the user's)."""
    entries = list(folder.rglob("*"))
    known = {folder / n for n in BUILD_FILES} | {folder / "views"} | {folder / "views" / f"{v}.png" for v in VIEWS}
    return ((folder / "scene.xml").is_file() and _is_built_scene(folder / "scene.xml")
            and all(e in known and not e.is_symlink() for e in entries))


def _moved_paths(value, old: Path, new: Path):
    """``value`` (the views' report) with the paths in the temporary folder as they will be in ``new``."""
    if isinstance(value, str):
        return value.replace(str(old), str(new), 1)
    if isinstance(value, list):
        return [_moved_paths(v, old, new) for v in value]
    if isinstance(value, dict):
        return {k: _moved_paths(v, old, new) for k, v in value.items()}
    return value


def _is_built_scene(path: Path) -> bool:
    return GENERATED_MARK in path.read_text(encoding="utf-8", errors="replace")[:4000]


def _write_loading(target: Path, spec: SceneSpec) -> None:
    """Write the scene beside ``target``, load it with the robot, and only then put it in place."""
    from twin.bench.setup import Setup
    from twin.model.twin import Twin

    with scratch_file(target.parent, f".{target.stem}.check.", ".xml") as trial:
        write_scene(trial, spec)
        try:  # the twin's own checks too: the sample free and in reach, the robot's base clear of every part
            check_holds(Twin(Setup(scene=str(trial))).assembly, spec)
        except MagtwinError as err:
            raise SceneError(f"the built scene cannot be used: {err}") from None
    write_scene(target, spec)


def expected_geoms(spec: SceneSpec) -> set[str]:
    """The geoms a scene written from ``spec`` holds besides the arm and the tool: the table and every convex
    part, ``<component>_<k>``."""
    return {"table"} | {f"{comp}_{k}" for comp, parts in spec.components.items() for k in range(len(parts))}


def check_holds(assembly, spec: SceneSpec) -> None:
    """SceneError unless the compiled scene holds exactly the geoms its file gives, each an obstacle to the arm
    (nothing missing, nothing added, nothing made visual-only): what is planned on is what the file says."""
    import mujoco

    from twin.model.scene_checks import visual_only_geoms

    model = assembly.model
    held = {mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, int(g)) for g in assembly.scene_geoms}
    want = expected_geoms(spec)
    if held != want:
        extra, missing = sorted(held - want, key=str), sorted(want - held)
        raise SceneError(f"the written scene does not hold what its file gives (missing {missing[:3]}, extra "
                         f"{extra[:3]})")
    blind = visual_only_geoms(model, assembly.robot_geoms)
    if blind:
        raise SceneError(f"the written scene's geom {blind[0]} is no obstacle to the arm")


def write_views(scene_xml: Path, out_dir: Path) -> dict:
    """PNG views of the built scene (the arm at home) and a rerun recording of it; what could not be drawn is
    said in the result, not raised (a machine without OpenGL still builds scenes)."""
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
    rec.log_frame(twin, np.array(twin.robot.home_rad))
    for png in out["png"]:
        rec.log_image(f"views/{Path(png).stem}", png)
    rec.close()
    out["rrd"] = str(out_dir / "scene.rrd")
    return out


def _framing(model, data, twin) -> tuple[np.ndarray, float]:
    """(look-at point, camera distance) that frame the apparatus and the sample, with the arm behind them: the
    centre of the scene's geoms (the table and the floor left out, they would frame the room) and a distance at
    which their extent fills about two thirds of MuJoCo's 45 deg field of view."""
    scene = [g for g in twin.assembly.scene_geoms if model.geom_rbound[g] > 0
             and mujoco_name(model, g) not in ("table", "floor")]
    points = [twin.sensor_pos] + [data.geom_xpos[g] for g in scene]
    reach = [0.05] + [float(model.geom_rbound[g]) for g in scene]
    lo = np.min([p - r for p, r in zip(points, reach)], axis=0)
    hi = np.max([p + r for p, r in zip(points, reach)], axis=0)
    extent = float(np.linalg.norm(hi - lo))
    return (lo + hi) / 2, float(np.clip(1.05 * extent / (2 * np.tan(np.radians(22.5))), 0.3, 2.5))


def mujoco_name(model, geom: int) -> str:
    import mujoco

    return mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, int(geom)) or ""


def _render_views(twin, folder: Path) -> list[str]:
    import matplotlib.image
    import mujoco

    model = twin.assembly.model
    data = mujoco.MjData(model)
    data.qpos[twin.assembly.joint_qpos] = twin.robot.home_rad  # the arm at home, holding its tool, as the recording shows it
    mujoco.mj_forward(model, data)
    folder.mkdir(parents=True, exist_ok=True)
    cam = mujoco.MjvCamera()
    cam.lookat[:], cam.distance = _framing(model, data, twin)
    shown = mujoco.MjvOption()
    shown.geomgroup[:] = 1  # the Ned2's links are collision shapes in group 3, which MuJoCo hides by default
    paths = []
    with mujoco.Renderer(model, height=480, width=640) as renderer:
        for name, (azimuth, elevation) in VIEWS.items():
            cam.azimuth, cam.elevation = azimuth, elevation
            renderer.update_scene(data, camera=cam, scene_option=shown)
            path = folder / f"{name}.png"
            matplotlib.image.imsave(path, renderer.render())
            paths.append(str(path))
    return paths
