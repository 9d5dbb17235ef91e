"""Build the built-in lab scenes: trimesh geometry -> coacd convex parts -> assets/scenes/<name>.xml.

    python tools/make_scenes.py [--files-only] [cryostat] [confocal]

It also writes each scene as a scene file (assets/scenes/<name>.toml, its parts as STL under assets/scenes/<name>/)
with touchable features, for `magtwin scene build` and `magtwin scene register`; ``--files-only`` writes just those.

Each scene is a Python function here next to the XML it writes (dm_control suite style). Dimensions and
their sources or assumptions are listed in assets/scenes/README.md; the coacd parameters used are
``twin.model.scenes.COACD_DEFAULTS`` (threshold 0.05, seed 0) and are written into assets/scenes/<name>.json with
the part counts, so tests and users never run coacd for the built-in scenes.
World frame = robot base, table top at z = 0, metres.
"""
from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from twin.model.scenes import COACD_DEFAULTS, SceneSpec, decompose, write_scene  # noqa: E402

OUT = Path(__file__).resolve().parents[1] / "assets" / "scenes"


def cylinder(r, z0, z1, xy=(0, 0), sections=40):
    c = trimesh.creation.cylinder(radius=r, height=z1 - z0, sections=sections)
    c.apply_translation([xy[0], xy[1], (z0 + z1) / 2])
    return c


def box(lo, hi):
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    b = trimesh.creation.box(extents=hi - lo)
    b.apply_translation((lo + hi) / 2)
    return b


def horizontal_cylinder(r, start, end, sections=32):
    start, end = np.asarray(start, float), np.asarray(end, float)
    c = trimesh.creation.cylinder(radius=r, segment=np.stack([start, end]), sections=sections)
    return c


def parts_of(mesh: trimesh.Trimesh) -> list[np.ndarray]:
    return decompose(np.asarray(mesh.vertices), np.asarray(mesh.faces))


def cryostat() -> Scene:
    """Built in a local frame (u = from the robot towards the cryostat, v = u rotated +90 deg about z), then
    turned to azimuth AZIMUTH and moved to DISTANCE from the robot base. The optical side (port, cold head)
    faces away from the arm; the arm reaches the top and the robot-facing back side."""
    azimuth, distance = np.radians(135.0), 0.32
    plate_top = 0.012
    shroud_top = plate_top + 0.100
    sample_z = shroud_top - 0.012  # sample mount 7 mm under the window glass
    shroud = cylinder(0.065, plate_top, shroud_top, sections=48)
    port = horizontal_cylinder(0.020, (0.05, 0, plate_top + 0.06), (0.09, 0, plate_top + 0.06))  # optical side port
    body = trimesh.boolean.union([shroud, port]).difference(cylinder(0.020, shroud_top - 0.005, shroud_top + 0.01))
    cold_head = trimesh.boolean.union([
        cylinder(0.040, 0.0, 0.30, (0.0, 0.17)),  # closed-cycle cold head standing on the table, +v side
        box((-0.02, 0.06, plate_top + 0.04), (0.02, 0.14, plate_top + 0.08)),  # radiation-shield arm
    ])
    local = {
        "base_plate": box((-0.10, -0.10, 0.0), (0.10, 0.10, plate_top)),
        "shroud": body,
        "window": cylinder(0.020, shroud_top - 0.007, shroud_top - 0.005),
        "cold_head": cold_head,
        "support_post_0": cylinder(0.0125, 0.0, 0.22, (0.06, 0.23)),
        "support_post_1": cylinder(0.0125, 0.0, 0.22, (0.12, 0.17)),
        "support_bar": box((0.04, 0.20, 0.20), (0.14, 0.24, 0.22)),
    }
    place = trimesh.transformations.rotation_matrix(azimuth, [0, 0, 1])
    place[:2, 3] = distance * np.cos(azimuth), distance * np.sin(azimuth)
    meshes = {name: mesh.copy().apply_transform(place) for name, mesh in local.items()}
    sample = tuple(place[:3, :3] @ [0, 0, sample_z] + place[:3, 3])
    colors = {"window": (0.6, 0.8, 1.0, 0.5), "cold_head": (0.6, 0.6, 0.65, 1), "shroud": (0.8, 0.8, 0.82, 1)}
    at = lambda u, v, z: tuple(place[:3, :3] @ [u, v, z] + place[:3, 3])  # noqa: E731 - local frame -> world
    features = {  # marks the tip is put on (world, m), where the arm reaches them with the tool vertical
        "base_plate": [("plate corner near the arm", "point", at(-0.09, -0.09, plate_top), None),
                       ("plate corner left", "point", at(-0.09, 0.09, plate_top), None),
                       ("plate corner right", "point", at(0.09, -0.09, plate_top), None)],
        "shroud": [("shroud rim right", "point", at(0.0, -0.045, shroud_top), None),
                   ("shroud top", "plane", at(-0.045, 0.0, shroud_top), (0, 0, 1))],
        "cold_head": [("cold head top edge", "point", at(-0.03, 0.17, 0.30), None)],
    }
    return Scene("cryostat", "optical-access cryostat at azimuth 135 deg: shroud with top window, sample at "
                 "its centre, optical port and cold head on the far side", sample, meshes, colors, features)


def _confocal_features(sx, sy, board_top) -> dict:
    """Marks the tip is put on, and faces touched by guarded moves (world, m): chosen where the arm reaches them
    with the tool vertical at the placement-uncertainty margin (the far mounts are out of reach, the stage under
    the microscope blocked)."""
    return {
        "breadboard": [("breadboard corner near the arm", "point", (0.185, -0.14, board_top), None),
                       ("breadboard mark at x 300", "point", (0.30, -0.13, board_top), None),
                       ("breadboard mark on the axis", "point", (0.20, 0.0, board_top), None),
                       ("breadboard top", "plane", (0.25, -0.13, board_top), (0, 0, 1))],
        "mount_2": [("mount 2 top corner", "point", (sx - 0.105, sy + 0.095, 0.18), None),
                    ("mount 2 top", "plane", (sx - 0.085, sy + 0.115, 0.18), (0, 0, 1))],
    }


def confocal() -> Scene:
    sx, sy = 0.36, 0.0  # sample under the objective
    board_top = 0.0127
    stage_top = board_top + 0.100
    pcb_top = stage_top + 0.0016
    sample_z = pcb_top + 0.0005  # diamond on the PCB
    objective_tip = sample_z + 0.001  # 0.9 NA air objective, 1 mm working distance
    objective = trimesh.boolean.union([
        trimesh.creation.cone(radius=0.013, height=0.022, sections=32).apply_transform(
            trimesh.transformations.rotation_matrix(np.pi, [1, 0, 0])).apply_translation(
            [sx, sy, objective_tip + 0.022]),  # tapered nose: apex at the tip, 13 mm radius 22 mm up
        cylinder(0.013, objective_tip + 0.010, objective_tip + 0.045, (sx, sy)),
    ])
    objective = trimesh.convex.convex_hull(objective.vertices[objective.vertices[:, 2] >= objective_tip + 0.003])
    turret_z0 = objective_tip + 0.045
    microscope = trimesh.boolean.union([
        box((sx - 0.04, sy - 0.03, turret_z0), (sx + 0.04, sy + 0.03, turret_z0 + 0.03)),  # nosepiece turret
        cylinder(0.020, turret_z0 + 0.03, 0.33, (sx, sy)),  # vertical tube
        box((sx - 0.025, sy - 0.025, 0.33), (sx + 0.025, sy + 0.025, 0.38)),  # fold-mirror cube
        horizontal_cylinder(0.020, (sx + 0.02, sy, 0.355), (sx + 0.17, sy, 0.355)),  # tube to the tower
        box((sx + 0.17, sy - 0.06, board_top), (sx + 0.25, sy + 0.06, 0.42)),  # microscope tower
    ])
    stage = trimesh.boolean.union([
        box((sx - 0.06, sy - 0.06, board_top), (sx + 0.06, sy + 0.06, board_top + 0.035)),  # X stage
        box((sx - 0.055, sy - 0.055, board_top + 0.035), (sx + 0.055, sy + 0.055, board_top + 0.07)),  # Y
        box((sx - 0.05, sy - 0.05, board_top + 0.07), (sx + 0.05, sy + 0.05, stage_top)),  # Z / piezo
        box((sx + 0.05, sy - 0.02, board_top), (sx + 0.09, sy + 0.02, board_top + 0.05)),  # drive motor
    ])
    components = {
        "breadboard": box((0.175, -0.15, 0.0), (0.625, 0.15, board_top)),
        "stage": stage,
        "pcb": box((sx - 0.025, sy - 0.025, stage_top), (sx + 0.025, sy + 0.025, pcb_top)),
        "sma_cable": horizontal_cylinder(0.003, (sx, sy - 0.025, pcb_top + 0.003), (sx, sy - 0.08, pcb_top + 0.003)),
        "objective": objective,
        "microscope": microscope,
    }
    # 30 mm cage (four 6 mm rods) carrying the excitation path along -y at z = 0.355, and 12.7 mm posts with
    # mounts around the stage.
    for k, (dx, dz) in enumerate([(-0.015, -0.015), (0.015, -0.015), (-0.015, 0.015), (0.015, 0.015)]):
        components[f"cage_rod_{k}"] = horizontal_cylinder(
            0.003, (sx + dx, sy - 0.025, 0.355 + dz), (sx + dx, sy - 0.20, 0.355 + dz))
    components["cage_plate"] = box((sx - 0.02, sy - 0.205, 0.335), (sx + 0.02, sy - 0.195, 0.375))
    for k, (px, py, h) in enumerate([(sx, sy - 0.20, 0.335), (sx + 0.10, sy + 0.11, 0.16), (sx - 0.09, sy + 0.11, 0.14),
                                     (sx + 0.10, sy - 0.11, 0.18)]):
        components[f"post_{k}"] = cylinder(0.00635, board_top, h, (px, py))
        if h < 0.3:
            components[f"mount_{k}"] = box((px - 0.02, py - 0.02, h), (px + 0.02, py + 0.02, h + 0.04))
    colors = {"objective": (0.15, 0.15, 0.15, 1), "pcb": (0.1, 0.45, 0.2, 1), "breadboard": (0.25, 0.25, 0.28, 1),
              "microscope": (0.85, 0.85, 0.8, 1), "stage": (0.5, 0.5, 0.55, 1)}
    features = _confocal_features(sx, sy, board_top)
    return Scene("confocal", "scanning-stage confocal microscope: breadboard, XYZ stage with the diamond on a "
                 "microwave PCB, 0.9 NA objective 1 mm above it, tube, cage and posts",
                 (sx, sy, sample_z), components, colors, features)


SCENES = {"cryostat": cryostat, "confocal": confocal}


@dataclass(frozen=True)
class Scene:
    """A built-in scene's geometry: one trimesh per component (world frame, m), and the touchable features per
    component: (name, "point" or "plane", world point in m, outward normal or None)."""

    name: str
    description: str
    sample: tuple
    meshes: dict
    colors: dict
    features: dict

    def spec(self) -> SceneSpec:
        return SceneSpec(self.name, self.description, self.sample,
                         {c: parts_of(m) for c, m in self.meshes.items()}, self.colors)


def write_scene_files(scene: Scene) -> Path:
    """assets/scenes/<name>.toml and its parts assets/scenes/<name>/<component>.stl (mm, world frame: every
    part's pose is zero), so `magtwin scene build` makes the same scene from files (docs/scene_files.md)."""
    folder = OUT / scene.name
    folder.mkdir(exist_ok=True)
    lines = [f"# {scene.description} (generated by tools/make_scenes.py; edit the generator, not this file)",
             "[scene]", f'name = "{scene.name}"', f'description = "{scene.description}"',
             "placement_uncertainty_mm = 10", "", "[coacd]  # the parameters its XML was built with",
             f"threshold = {COACD_DEFAULTS['threshold']}", f"seed = {COACD_DEFAULTS['seed']}", "", "[sample]",
             f"position_mm = [{', '.join(f'{v * 1e3:.4f}' for v in scene.sample)}]"]
    for comp, mesh in scene.meshes.items():
        mesh.copy().apply_scale(1e3).export(folder / f"{comp}.stl")
        lines += ["", "[[part]]", f'name = "{comp}"', f'file = "{scene.name}/{comp}.stl"', 'units = "mm"',
                  "pose_mm_deg = [0, 0, 0, 0, 0, 0]"]
        if comp in scene.colors:
            lines.append(f"color = [{', '.join(f'{c:g}' for c in scene.colors[comp])}]")
        for fname, kind, point, normal in scene.features.get(comp, []):
            lines += ["", "  [[part.feature]]", f'  name = "{fname}"', f'  kind = "{kind}"',
                      f"  point_mm = [{', '.join(f'{v * 1e3:.4f}' for v in point)}]"]
            if normal is not None:
                lines.append(f"  normal = [{', '.join(f'{v:g}' for v in normal)}]")
    path = OUT / f"{scene.name}.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


def main(names: list[str]) -> None:
    files_only = "--files-only" in names  # the scene files and part meshes, not the XML (which runs coacd)
    for name in [n for n in names if n != "--files-only"] or SCENES:
        t0 = time.perf_counter()
        built = SCENES[name]()
        print(f"{write_scene_files(built)} with its parts")
        if files_only:
            continue
        scene = built.spec()
        path = write_scene(OUT / f"{name}.xml", scene)
        counts = {c: len(p) for c, p in scene.components.items()}
        meta = {"coacd": COACD_DEFAULTS, "parts": counts, "n_parts": sum(counts.values()),
                "sample_point_m": list(scene.sample_point_m), "generator": "tools/make_scenes.py"}
        (OUT / f"{name}.json").write_text(json.dumps(meta, indent=2) + "\n")
        print(f"{path}: {meta['n_parts']} parts in {time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main(sys.argv[1:])
