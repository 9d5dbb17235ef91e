"""Scene files: ``magtwin scene build``, ``scene add``, ``scene move`` and ``scene register``."""
from __future__ import annotations

import hashlib
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from magtwin.jobs import JobResult
from twin.core.assets import magtwin_home
from twin.core.errors import ConfigError
from twin.model.scene_build import build_scene
from twin.model.scene_file import (
    Part,
    check_registration,
    checked_scene_file,
    geometry_digest,
    moved_scene,
    read_scene_file,
    write_scene_file,
)


def scene_build(scene_file, *, out, views: bool = True) -> JobResult:
    """Build a scene file into ``out/scene.xml`` (with ``scene.json``, ``scene.rrd`` and ``views/*.png``): a bar
    over the parts while they are decomposed (or read from the cache)."""
    from twin.core.progress import Progress

    bar = Progress("scene build: parts", len(read_scene_file(scene_file).parts))
    try:
        build = build_scene(scene_file, out, views=views, progress=bar)
    except BaseException:
        bar.bar.close()  # a build that failed says only why
        raise
    bar.done()
    report = build.report()
    cached = len(report["from_cache"])
    line = (f"scene {build.scene.name!r}: {report['n_parts']} parts, {report['n_convex_parts']} convex parts "
            f"({cached} parts from the cache, {len(report['decomposed'])} decomposed) in {build.seconds:.1f} s; "
            f"use --scene {build.path}")
    notes = [f"{name}: {n}" for name, p in report["parts"].items() for n in p["notes"]]
    if isinstance(report.get("views"), dict) and report["views"].get("png_error"):
        notes.append(report["views"]["png_error"])
    return JobResult(report, line, written_to=build.path, notes=notes)


def _placed(scene, pose_mm_deg, hole) -> dict:
    """A part's placement fields: the world pose, or (with ``hole``) the pose relative to that breadboard hole."""
    pose = tuple(float(v) for v in pose_mm_deg)
    if hole is None:
        return {"pose_mm_deg": pose, "hole": None, "hole_origin_mm": None}
    if scene.breadboard is None:
        raise ConfigError(f"--hole needs a [breadboard] table (origin_mm, pitch_mm) in {scene.path.name}")
    origin = scene.breadboard.hole_mm(*hole)
    return {"pose_mm_deg": tuple(o + v for o, v in zip(origin, pose[:3])) + pose[3:], "hole": tuple(hole),
            "hole_origin_mm": origin}


def scene_add(scene_file, *, file, pose_mm_deg, name=None, units=None, color=None, hole=None) -> JobResult:
    """Add a part to a scene file (its file path kept as given), at a world pose or relative to a hole."""
    scene = read_scene_file(scene_file)
    name = name or f"{Path(file).stem}_{len(scene.parts)}"
    if name in scene.part_names():
        raise ConfigError(f"{scene.path.name} already has a part {name!r}: give --name, or use scene move")
    resolved = (scene.path.parent / Path(file).expanduser()).resolve()
    if not resolved.is_file():
        raise ConfigError(f"part file {resolved} does not exist (a path relative to {scene.path.name}'s folder, or "
                          f"absolute)")
    part = Part(name, resolved, (0,) * 6, units,
                tuple(color) if color else None, (), str(file))
    part = replace(part, **_placed(scene, pose_mm_deg, hole))
    written = write_scene_file(_buildable(scene.with_part(part), name))
    read_scene_file(written).part(name)
    return JobResult({"scene_file": str(written), "part": name, "n_parts": len(scene.parts) + 1},
                     f"part {name!r} added", written_to=written)


def scene_move(scene_file, *, part, pose_mm_deg, hole=None) -> JobResult:
    """Give one part of a scene file a new pose (mm, deg): in the world, or relative to a breadboard hole."""
    scene = read_scene_file(scene_file)
    old = scene.part(part)
    written = write_scene_file(_buildable(scene.with_part(replace(old, **_placed(scene, pose_mm_deg, hole))), part))
    return JobResult({"scene_file": str(written), "part": part, "pose_mm_deg": list(pose_mm_deg),
                      "was_mm_deg": list(old.pose_mm_deg)}, f"part {part!r} moved", written_to=written)


def _buildable(scene, part: str):
    """``scene`` once its edited ``part`` has been built (from the cache, or decomposed) and loaded with the robot
    and the sample: an edit that puts the part onto the sample or into the robot's base, or adds a file that is
    no part, is refused in one line and the scene file stays as it was (the other parts were checked when they
    were placed, and are not built again here)."""
    checked = replace(checked_scene_file(scene), path=scene.path)
    alone = replace(checked, parts=(checked.part(part),), keepouts=())
    build_scene(alone, _build_dir(scene, "check"), views=False)
    return scene


def scene_accept(scene_file) -> JobResult:
    """Accept a scene file's registration: its placement uncertainty to 0 (the plain margin again)."""
    scene = read_scene_file(scene_file)
    check_registration(scene)
    was = scene.placement_uncertainty_mm
    written = write_scene_file(replace(scene, placement_uncertainty_mm=0.0))
    return JobResult({"scene_file": str(written), "placement_uncertainty_mm": 0.0, "was_mm": was,
                      "registered": scene.registered},
                     f"registration accepted ({scene.registered}); placement uncertainty {was:g} -> 0 mm: build the "
                     f"scene again", written_to=written)


def _build_dir(scene, label: str) -> Path:
    key = hashlib.sha256(str(scene.path).encode()).hexdigest()[:16]
    return magtwin_home() / "builds" / f"{scene.name}-{key}" / label


def _apparatus(scene, nominal, truth_shift_mm, truth_rpy_deg, robot: str, seed: int):
    """The contact model and the simulated arm's scene: the true apparatus when one is given (or on sim)."""
    from bridge.runs.touch import HandGuided, SimulatedApparatus
    from calibration.registration import correction_matrix

    if truth_shift_mm is None and truth_rpy_deg is None and robot != "sim":
        return HandGuided(), None
    sample = np.asarray(scene.sample_mm) * 1e-3
    C = correction_matrix(truth_rpy_deg or (0, 0, 0), np.asarray(truth_shift_mm or (0, 0, 0)) * 1e-3, sample)
    truth = build_scene(moved_scene(scene, C, 0.0), _build_dir(scene, "truth"), views=False)
    return SimulatedApparatus([p.surface for p in nominal.parts], C, seed=seed), (C, truth.path)


def _truth_error(reg, C) -> dict:
    dR = reg.matrix[:3, :3].T @ C[:3, :3]
    angle = float(np.degrees(np.arccos(np.clip((np.trace(dR) - 1) / 2, -1, 1))))
    c = reg.about_m
    return {"translation_error_mm": float(np.linalg.norm(reg.matrix[:3, :3] @ c + reg.matrix[:3, 3]
                                                         - C[:3, :3] @ c - C[:3, 3]) * 1e3),
            "rotation_error_deg": angle}


def _fit(touches, scene, notes):
    """The registration, or its refusal with the touches that were skipped (why there were too few)."""
    from calibration.registration import RegistrationError, fit_registration

    try:
        return fit_registration(touches, np.asarray(scene.sample_mm) * 1e-3)
    except RegistrationError as err:
        skipped = [n for n in notes if n.endswith("(skipped)")]
        if not skipped:
            raise
        raise RegistrationError(f"{err} ({len(skipped)} touches skipped; first: {skipped[0]})") from None


def scene_register(scene_file, *, robot="sim", client="pyniryo", truth_shift_mm=None, truth_rpy_deg=None,
                   write=False, seed=0, progress=None, contact=None) -> JobResult:
    """Touch the scene's features, fit the scene's pose correction and report it (and write it with ``write``).
    ``contact``: how touches meet the apparatus (default: the simulated apparatus on ``sim`` or with ``truth_*``,
    else the user's hand in learning mode, ``bridge.runs.touch.HandGuided``)."""
    from bridge.connect import connect_robot
    from bridge.runs.touch import Toucher, check_features_on_parts, reaimed, touch_targets
    from twin.bench.setup import Setup
    from twin.model.twin import Twin

    scene = read_scene_file(scene_file)
    if write and (truth_shift_mm is not None or truth_rpy_deg is not None):
        raise ConfigError("--write is refused with --truth-*: a rehearsed registration never changes the scene file")
    if write and robot == "sim":
        raise ConfigError("--write is refused with --robot sim: the simulated arm touches the file's own apparatus, "
                          "so there is nothing to write (register on the real arm: --robot HOST)")
    targets = touch_targets(scene)
    if len(targets) < 3:
        raise ConfigError(f"{scene.path.name} declares {len(targets)} touch(es): a registration needs at least 3 "
                          f"(add [[part.feature]] tables)")
    nominal = build_scene(scene, _build_dir(scene, "nominal"), views=False)
    check_features_on_parts(scene, {p.part.name: p.surface for p in nominal.parts})
    twin = Twin(Setup(scene=str(nominal.path)))
    contact, truth = (contact, None) if contact else _apparatus(scene, nominal, truth_shift_mm, truth_rpy_deg, robot,
                                                                  seed)
    link = connect_robot(robot, client, Setup(scene=str(truth[1])) if truth and robot == "sim" else twin.setup)
    try:
        slack = (scene.placement_uncertainty_mm + 5.0) * 1e-3
        standoff = twin.setup.margin_m + slack
        toucher = Toucher(twin, link, contact, standoff_m=standoff, travel_m=standoff + slack)
        touches = toucher.touch_all(targets, progress)
        reg = _fit(touches, scene, toucher.notes)
        missed = [t for t in targets if not any(np.allclose(t.nominal_m, m.nominal_m) and t.feature == m.feature
                                                for m in touches)]
        if missed:  # small faces the uncorrected aim missed: aimed again where the first fit puts them
            toucher.notes[:] = [f"{len(missed)} touches aimed again after a first fit of {len(touches)}"]
            touches += toucher.touch_all([reaimed(t, reg.matrix) for t in missed], progress)
            reg = _fit(touches, scene, toucher.notes)
    finally:
        link.close()
    return _register_result(scene, reg, touches, toucher.notes, truth, write)


def _register_result(scene, reg, touches, notes, truth, write) -> JobResult:
    # 3 sigma of where a point as far from the sample as the touched features is (the region that was measured).
    lever = max(float(np.linalg.norm(t.measured_m - reg.about_m)) for t in touches)
    three_sigma_mm = 3 * reg.position_sigma_mm(lever)
    summary = {"translation_mm": (reg.translation_m * 1e3).tolist(), "rotation_deg": reg.rotation_deg.tolist(),
               "residual_rms_mm": float(np.sqrt(np.mean(reg.residuals_m ** 2)) * 1e3), "n_points": len(touches),
               "rejected": [touches[i].feature for i in reg.rejected],
               "translation_sigma_mm": reg.translation_sigma_mm, "rotation_sigma_deg": reg.rotation_sigma_deg,
               "placement_uncertainty_3sigma_mm": three_sigma_mm,
               "points": [{"feature": t.feature, "kind": t.kind, "measured_mm": (t.measured_m * 1e3).round(3).tolist(),
                           "residual_mm": float(r * 1e3)} for t, r in zip(touches, reg.residuals_m)],
               "skipped": notes}
    if truth:
        summary["truth"] = _truth_error(reg, truth[0])
    written = None
    if write:
        note = (f"{time.strftime('%Y-%m-%dT%H:%M:%S')}: {len(touches)} touches, residual rms "
                f"{summary['residual_rms_mm']:.2f} mm, 3 sigma {three_sigma_mm:.2f} mm")
        moved = moved_scene(scene, reg.matrix, round(three_sigma_mm, 3))
        note += f"; geometry {geometry_digest(read_scene_file(write_scene_file(moved)))}"
        written = write_scene_file(replace(moved, registered=note))
        summary["written"] = str(written)
    t, r = summary["translation_mm"], summary["rotation_deg"]
    line = (f"scene {scene.name!r} registered from {len(touches)} touches: shift "
            f"{', '.join(f'{v:+.2f}' for v in t)} mm, turn {', '.join(f'{v:+.3f}' for v in r)} deg about the sample "
            f"(+-{reg.translation_sigma_mm:.2f} mm, +-{reg.rotation_sigma_deg:.3f} deg), residual rms "
            f"{summary['residual_rms_mm']:.2f} mm" + (f"; placement_uncertainty_mm = {three_sigma_mm:.2f} (3 sigma)"
                                                      if written else ""))
    return JobResult(summary, line, written_to=written, notes=list(notes))
