"""``magtwin place``: where to bolt the robot and which magnet to buy (``twin.placement.search``), as a job.

Writes summary.json, ranking.csv (every setup evaluated), coverage_<rank>_<field>mT.png for the final setups
(the style of design.png), heatmap.png (coverage over base position), best_setup.toml (every twin command takes
it with --setup) and best_scene.xml (the scene with the robot base where it was chosen, plain MJCF).
"""
from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

from magtwin.jobs import JobResult
from magtwin.jobs.twin import angle_grids, sphere_ranges
from twin.bench.config import tool_toml
from twin.bench.setup import BasePose
from twin.bench.setup_file import setup_file_text
from twin.core.errors import ConfigError
from twin.core.io import OutputFolder, atomic_write_text, write_csv, write_json
from twin.core.progress import Progress
from twin.design.methods import ORDER, QUICK_ORDER
from twin.model.assembly import scene_xml
from twin.placement.catalogue import default_catalogue, read_catalogue
from twin.placement.search import PlaceSpec, search
from twin.placement.task_pool import check_dask_address

MAX_FIELDS = 8
SCREENS = {"quick": QUICK_ORDER, "full": ORDER}  # the design methods of the screen and the refinement
MAX_SCREEN_STEP_DEG = 45.0
RANKING_HEADER = ["stage", "base_x_mm", "base_y_mm", "base_yaw_deg", "magnet", "coverage", "clearance_mm",
                  "travel_rad", "misses_reach", "misses_joint_limits", "misses_collision", "misses_tolerance",
                  "refused"]


def screen_step_deg(step_deg: float) -> float:
    """The screening grid's step: twice the requested one, at most 45 deg (or the requested one, if coarser)."""
    return min(2 * step_deg, max(step_deg, MAX_SCREEN_STEP_DEG))


def _grids(sphere: str, step_deg: float):
    """(screen grid, final grid) as (alpha_y, alpha_z) tuples in rad."""
    out = []
    for step in (screen_step_deg(step_deg), step_deg):
        ay, az = angle_grids(*sphere_ranges(sphere, step), step)
        out.append((tuple(float(a) for a in ay), tuple(float(a) for a in az)))
    return out[0], out[1]


def _given_name(setup, magnets) -> str:
    for m in magnets:
        if m.tool == setup.tool:
            return m.name
    return "the given tool"


def place_spec(setup, magnets, *, fields_T=(5e-3,), sphere="octant", step_deg=15.0, region_mm=None, yaw_deg=None,
               yaw_step_deg=45.0, grid_mm=150.0, seed=0, screen="quick"):
    """The ``PlaceSpec`` of the command's arguments (people's units), checked. ``screen``: ``quick`` screens with
    axis and field-ik (``twin.design.methods.QUICK_ORDER``), ``full`` with the whole auto."""
    if screen not in SCREENS:
        raise ConfigError(f"--screen {screen!r}: one of {', '.join(SCREENS)}")
    screen_order = SCREENS[screen]
    if not 1 <= len(fields_T) <= MAX_FIELDS:
        raise ConfigError(f"--field-mT takes 1 to {MAX_FIELDS} magnitudes, got {len(fields_T)}")
    screen_grid, final = _grids(sphere, step_deg)
    region = None
    if region_mm is not None:
        x0, x1, y0, y1 = (v * 1e-3 for v in region_mm)
        if not (x1 > x0 and y1 > y0):
            raise ConfigError(f"--region needs X0 < X1 and Y0 < Y1 (mm), got {list(region_mm)}")
        region = (x0, x1, y0, y1)
    yaw = None
    if yaw_deg is not None:
        if not yaw_deg[1] >= yaw_deg[0]:
            raise ConfigError(f"--yaw-deg needs A0 <= A1, got {list(yaw_deg)}")
        yaw = (math.radians(yaw_deg[0]), math.radians(yaw_deg[1]))
    return PlaceSpec(setup=setup, magnets=tuple(magnets), fields_T=tuple(fields_T), screen_grid=screen_grid,
                     final_grid=final, region_m=region, yaw_range_rad=yaw, yaw_step_rad=math.radians(yaw_step_deg),
                     spacing_m=grid_mm * 1e-3, seed=seed, given_magnet=_given_name(setup, magnets),
                     screen_order=screen_order)


def place(setup, *, fields_T=(5e-3,), sphere="octant", step_deg=15.0, magnets_file=None, region_mm=None,
          yaw_deg=None, yaw_step_deg=45.0, grid_mm=150.0, seed=0, out=None, workers=None, dask=None,
          progress=False, screen="quick") -> JobResult:
    """Search base poses and magnets for the best designed coverage; see the module docstring for the files."""
    magnets = read_catalogue(magnets_file) if magnets_file else default_catalogue()
    spec = place_spec(setup, magnets, fields_T=fields_T, sphere=sphere, step_deg=step_deg, region_mm=region_mm,
                      yaw_deg=yaw_deg, yaw_step_deg=yaw_step_deg, grid_mm=grid_mm, seed=seed, screen=screen)
    if dask is not None:
        check_dask_address(dask)
    folder = OutputFolder(out, "place") if out else None
    bars = _Stages(progress)
    result = search(spec, workers=workers, dask=dask, progress=bars)
    bars.close()
    summary = _summary(result, spec, sphere, step_deg)
    if folder:
        with folder as tmp:
            _write(tmp, result, spec, summary)
    return JobResult(summary, _line(summary), out)


class _Stages:
    """One progress bar per search stage, each closed when the next opens."""

    def __init__(self, shown: bool):
        self.shown, self.bar = shown, None

    def __call__(self, stage: str):
        self.close()
        self.bar = Progress(stage) if self.shown else None
        return self.bar

    def close(self) -> None:
        if self.bar is not None:
            self.bar.done()
        self.bar = None


def _setup_entry(s) -> dict:
    return {"base_xy_mm": [round(v, 3) for v in s.base_xy_mm], "base_yaw_deg": round(s.base_yaw_deg, 4),
            "magnet": s.magnet, "coverage": round(s.coverage, 6),
            "coverage_by_field": {k: round(v, 6) for k, v in s.coverage_by_field.items()},
            "clearance_mm": round(s.clearance_mm, 3), "travel_rad": round(s.travel_rad, 6), "misses": s.misses,
            "stage": s.stage}


def _why(best, default) -> str:
    """What the best setup gains over the given one, by the reasons the given one misses targets for."""
    gain = 100 * (best.coverage - default.coverage)
    if default.coverage >= 1.0:
        return ("the setup as given already covers every target (100 %): no setup can do better; ask more of the "
                "search (a stronger field, the full sphere, a finer grid) to tell setups apart")
    if best is default:
        return (f"no setup searched covers more than the setup as given ({100 * default.coverage:.1f} %): keep it; "
                f"targets it misses, by reason: " + (", ".join(f"{k.replace('_', ' ')} {n}" for k, n in
                                                        sorted(default.misses.items())) or "none"))
    kinds = ("reach", "joint_limits", "collision", "tolerance")
    parts = [f"{k.replace('_', ' ')} {default.misses.get(k, 0)} -> {best.misses.get(k, 0)}" for k in kinds
             if default.misses.get(k, 0) or best.misses.get(k, 0)]
    return (f"{100 * best.coverage:.1f} % against {100 * default.coverage:.1f} % for the setup as given "
            f"({gain:+.1f} points); targets missed, by reason (given -> best): {', '.join(parts) or 'none'}")


def _summary(result, spec, sphere: str, step_deg: float) -> dict:
    best, default = result.best, result.default
    x0, x1, y0, y1 = result.region_m
    return {"best": _setup_entry(best), "default_coverage": round(default.coverage, 6),
            "default": _setup_entry(default) | ({"refused": default.refused} if default.refused else {}),
            "gain_points": round(100 * (best.coverage - default.coverage), 3), "why": _why(best, default),
            "ranking": [_setup_entry(s) for s in result.ranked], "n_setups": result.n_setups, "seed": result.seed,
            "fields_mT": [round(b * 1e3, 6) for b in spec.fields_T], "sphere": sphere, "step_deg": step_deg,
            "screen_step_deg": screen_step_deg(step_deg), "screen_methods": list(spec.screen_order),
            "grid_mm": spec.spacing_m * 1e3,
            "region_mm": [round(v * 1e3, 3) for v in (x0, x1, y0, y1)],
            "magnets": [m.name for m in spec.magnets], "scene": str(spec.setup.scene)}


def _line(summary: dict) -> str:
    b = summary["best"]
    return (f"best of {summary['n_setups']} setups: base at ({b['base_xy_mm'][0]:.0f}, {b['base_xy_mm'][1]:.0f}) mm, "
            f"yaw {b['base_yaw_deg']:.1f} deg, magnet {b['magnet']}: {summary['why']}")


def _ranking_rows(result) -> list[list]:
    rows = []
    for s in result.evaluated + result.finals:
        m = s.misses
        rows.append([s.stage, *s.base_xy_mm, s.base_yaw_deg, s.magnet, round(s.coverage, 6), round(s.clearance_mm, 3),
                     round(s.travel_rad, 6), m.get("reach", 0), m.get("joint_limits", 0), m.get("collision", 0),
                     m.get("tolerance", 0), s.refused or ""])
    return rows


def _best_setup(result, spec):
    b = result.best
    if b.stage == "given":
        return spec.setup
    tool = next(m.tool for m in spec.magnets if m.name == b.magnet)
    base = BasePose((b.base_xy_mm[0] * 1e-3, b.base_xy_mm[1] * 1e-3), math.radians(b.base_yaw_deg))
    return replace(spec.setup, base=base, tool=tool)


def _write(tmp: Path, result, spec, summary: dict) -> None:
    from twin.studies.figures import design_figure, placement_heatmap

    write_csv(tmp / "ranking.csv", RANKING_HEADER, _ranking_rows(result))
    for rank, s in enumerate(result.ranked, 1):
        for grid in s.grids or []:
            design_figure(grid, tmp / f"coverage_{rank}_{grid.field_T * 1e3:g}mT.png",
                          title=f"#{rank} {s.magnet}, base ({s.base_xy_mm[0]:.0f}, {s.base_xy_mm[1]:.0f}) mm, "
                                f"{grid.field_T * 1e3:g} mT")
    placement_heatmap(result, tmp / "heatmap.png", title=f"{spec.setup.scene}: screened coverage by base position")
    best = _best_setup(result, spec)
    atomic_write_text(tmp / "best_setup.toml", setup_file_text(best, tool_toml(best.tool)))
    atomic_write_text(tmp / "best_scene.xml", scene_xml(best))
    write_json(tmp / "summary.json", summary)
