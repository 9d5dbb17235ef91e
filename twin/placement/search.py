"""Where to bolt the robot and which magnet to buy: a coarse-to-fine search over base poses on the table and
magnets of a catalogue, every setup scored by ``twin.placement.score`` (docs/placement.md).

1. **Screen**: every base position of a square lattice over the allowed region (by default the table top, at
   least ``EDGE_M`` inside its edge, within the arm's reach of the sensor) with every magnet, and every yaw of the
   yaw range when one is given, on a direction grid twice as coarse as the requested one, designed by the
   ``screen_order`` methods (``twin.design.methods.QUICK_ORDER``: axis and field-ik, without replace, which costs 60 % of a
   design's time and rarely changes a ranking; ``("axis", "field-ik", "replace")`` screens with the whole auto).
2. **Refine**: around each of the best ``refine_top`` screened setups, ``refine_samples`` seeded random moves of
   up to half a lattice step (and half a yaw step), same magnet, same coarse grid, same methods.
3. **Final**: the best ``final_top`` distinct setups and the setup as given, on the requested grid, designed by
   the whole auto (what ``magtwin design`` does); ranked.

Every evaluation is one task of ``twin.placement.task_pool`` (local processes or Dask), and the only randomness is the
refinement's, drawn here from ``seed`` before any task runs: the same seed gives the same ranking anywhere.
Frames: (x, y) on the table in the world frame, m; yaw about world z, rad. Without a yaw range the base x axis
faces the sensor (joint 1 mid-range): the arm is symmetric about its base axis but for joint 1's limits, so
another yaw only moves joint 1's dead sector.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from twin.bench.setup import BasePose, Setup
from twin.core.errors import ConfigError
from twin.design.methods import ORDER, QUICK_ORDER
from twin.placement.catalogue import MagnetChoice
from twin.placement.score import SetupScore, SetupTask, evaluate_setup
from twin.placement.task_pool import map_tasks

EDGE_M = 0.05  # the base centre stays this far inside the table's edge
MIN_BASE_DISTANCE_M = 0.12  # base axis to sensor, horizontally: closer, the arm stands on its own work
REACH_SLACK_M = 0.10  # beyond the magnet centre's reach (twin.kinematics.pose_ik): the magnet-sensor distance at weak fields
MAX_SETUPS = 5000


@dataclass(frozen=True)
class PlaceSpec:
    """What to search. ``setup`` is the bench as given (scene, sensor, background, margin, its own base and tool:
    the baseline every result is compared with); region (x0, x1, y0, y1) in m or None (the table); yaw range
    (rad) or None (face the sensor)."""

    setup: Setup
    magnets: tuple[MagnetChoice, ...]
    fields_T: tuple[float, ...]
    screen_grid: tuple[tuple[float, ...], tuple[float, ...]]  # (alpha_y, alpha_z), rad
    final_grid: tuple[tuple[float, ...], tuple[float, ...]]
    region_m: tuple[float, float, float, float] | None = None
    yaw_range_rad: tuple[float, float] | None = None
    yaw_step_rad: float = math.radians(45)
    spacing_m: float = 0.15
    seed: int = 0
    refine_top: int = 2
    refine_samples: int = 4
    final_top: int = 3
    given_magnet: str = "the given tool"
    screen_order: tuple[str, ...] = QUICK_ORDER  # the design methods of the screen and the refinement


COVERAGE_TIE = 1e-9  # fractions of solid angle closer than this are the same coverage


@dataclass
class PlaceResult:
    ranked: list[SetupScore]  # the final stage, best first
    default: SetupScore  # the setup as given, on the final grid
    evaluated: list[SetupScore] = field(default_factory=list)  # every screened and refined setup
    region_m: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    seed: int = 0
    sensor_xy_m: tuple[float, float] = (0.0, 0.0)
    finals: list[SetupScore] = field(default_factory=list)  # every setup scored on the final grid, refused too

    @property
    def best(self) -> SetupScore:
        """The top of the ranking, unless it covers no more than the setup as given: moving the robot and buying
        a magnet for nothing is not a recommendation, so a tie keeps the setup as given."""
        top = self.ranked[0]
        if self.default.refused is None and top.coverage <= self.default.coverage + COVERAGE_TIE:
            return self.default
        return top

    @property
    def n_setups(self) -> int:
        return len(self.evaluated) + len(self.finals)


def table_region(twin) -> tuple[float, float, float, float] | None:
    """(x0, x1, y0, y1) of the scene's ``table`` box top, EDGE_M inside its edge; None without one."""
    import mujoco

    gid = mujoco.mj_name2id(twin.model, mujoco.mjtObj.mjOBJ_GEOM, "table")
    if gid < 0 or twin.model.geom_type[gid] != mujoco.mjtGeom.mjGEOM_BOX:
        return None
    c, h = twin.data.geom_xpos[gid], twin.model.geom_size[gid]
    return (c[0] - h[0] + EDGE_M, c[0] + h[0] - EDGE_M, c[1] - h[1] + EDGE_M, c[1] + h[1] - EDGE_M)


def reach_region(twin) -> tuple[float, float, float, float]:
    """The square around the sensor within which a base can reach it at all."""
    from twin.kinematics.pose_ik import PoseIK

    r = PoseIK(twin).reach_m + REACH_SLACK_M
    x, y = twin.sensor_pos[:2]
    return (x - r, x + r, y - r, y + r)


def lattice(region, sensor_xy, spacing_m: float, max_distance_m: float) -> list[tuple[float, float]]:
    """Square lattice points of the region (centred on it), between MIN_BASE_DISTANCE_M and max_distance_m of
    the sensor horizontally."""
    x0, x1, y0, y1 = region
    xs = _axis(x0, x1, spacing_m)
    ys = _axis(y0, y1, spacing_m)
    points = [(float(x), float(y)) for x in xs for y in ys
              if MIN_BASE_DISTANCE_M <= math.hypot(x - sensor_xy[0], y - sensor_xy[1]) <= max_distance_m]
    return points


def _axis(lo: float, hi: float, step: float) -> np.ndarray:
    n = int(math.floor((hi - lo) / step + 1e-9))
    return (lo + hi) / 2 + (np.arange(n + 1) - n / 2) * step


def facing_yaw(xy, sensor_xy) -> float:
    return math.atan2(sensor_xy[1] - xy[1], sensor_xy[0] - xy[0])


def _yaws(spec: PlaceSpec, xy, sensor_xy) -> list[float]:
    if spec.yaw_range_rad is None:
        return [facing_yaw(xy, sensor_xy)]
    lo, hi = spec.yaw_range_rad
    n = int(math.floor((hi - lo) / spec.yaw_step_rad + 1e-9))
    return [lo + k * spec.yaw_step_rad for k in range(n + 1)] if n > 0 else [(lo + hi) / 2]


def _task(spec: PlaceSpec, xy, yaw, magnet: MagnetChoice, stage: str, grid, keep: bool = False) -> SetupTask:
    setup = replace(spec.setup, base=BasePose((float(xy[0]), float(xy[1])), _wrap(yaw)), tool=magnet.tool)
    order = ORDER if stage == "final" else spec.screen_order
    return SetupTask(setup, magnet.name, spec.fields_T, grid[0], grid[1], keep, stage, order)


def _wrap(angle: float) -> float:
    return float((angle + math.pi) % (2 * math.pi) - math.pi)


def screen_tasks(spec: PlaceSpec, twin) -> tuple[list[SetupTask], tuple]:
    """Stage 1's tasks and the region they cover."""
    from twin.kinematics.pose_ik import PoseIK

    region = spec.region_m or table_region(twin) or reach_region(twin)
    x0, x1, y0, y1 = region
    if not (x1 > x0 and y1 > y0):
        raise ConfigError(f"the base region x {x0 * 1e3:.0f}..{x1 * 1e3:.0f} mm, y {y0 * 1e3:.0f}..{y1 * 1e3:.0f} mm "
                          f"is empty (the table edge keeps the base {EDGE_M * 1e3:.0f} mm inside)")
    sensor_xy = twin.sensor_pos[:2]
    points = lattice(region, sensor_xy, spec.spacing_m, PoseIK(twin).reach_m + REACH_SLACK_M)
    tasks = [_task(spec, xy, yaw, m, "screen", spec.screen_grid)
             for xy in points for yaw in _yaws(spec, xy, sensor_xy) for m in spec.magnets]
    if not tasks:
        raise ConfigError(f"no base position {spec.spacing_m * 1e3:g} mm apart in the region x {x0 * 1e3:.0f}.."
                          f"{x1 * 1e3:.0f} mm, y {y0 * 1e3:.0f}..{y1 * 1e3:.0f} mm is within the arm's reach of the "
                          f"sensor: widen the region or use a finer --grid-mm")
    if len(tasks) > MAX_SETUPS:
        raise ConfigError(f"{len(tasks)} setups to screen; at most {MAX_SETUPS}: a coarser --grid-mm, a smaller "
                          f"region or fewer magnets")
    return tasks, region


def refine_tasks(spec: PlaceSpec, screened: list[SetupScore], sensor_xy, moves: np.ndarray, region) -> list[SetupTask]:
    """Stage 2: ``moves`` (refine_top, refine_samples, 3) in [-0.5, 0.5) scaled to half a lattice step in x, y
    (and half a yaw step when a yaw range is searched) around the best screened setups, kept inside the region."""
    magnets = {m.name: m for m in spec.magnets}
    best = sorted((s for s in screened if s.refused is None), key=SetupScore.rank_key)[:spec.refine_top]
    x0, x1, y0, y1 = region
    tasks = []
    for s, offsets in zip(best, moves):
        for dx, dy, dyaw in offsets:
            x = min(max(s.base_xy_mm[0] * 1e-3 + dx * spec.spacing_m, x0), x1)
            y = min(max(s.base_xy_mm[1] * 1e-3 + dy * spec.spacing_m, y0), y1)
            if spec.yaw_range_rad is None:
                yaw = facing_yaw((x, y), sensor_xy)
            else:
                yaw = math.radians(s.base_yaw_deg) + dyaw * spec.yaw_step_rad
            tasks.append(_task(spec, (x, y), yaw, magnets[s.magnet], "refine", spec.screen_grid))
    return tasks


def search(spec: PlaceSpec, workers: int | None = None, dask: str | None = None, progress=None) -> PlaceResult:
    """The three stages; ``progress(stage)`` returns a ``(done, total)`` callback per stage (or None)."""
    from twin.model.twin import Twin

    twin = Twin(spec.setup)
    sensor_xy = twin.sensor_pos[:2]
    moves = np.random.default_rng(spec.seed).uniform(-0.5, 0.5, (spec.refine_top, spec.refine_samples, 3))
    tasks, region = screen_tasks(spec, twin)
    stage = progress or (lambda name: None)
    screened = map_tasks(evaluate_setup, tasks, workers, dask, stage("place: screen"))
    refined = map_tasks(evaluate_setup, refine_tasks(spec, screened, sensor_xy, moves, region), workers, dask,
                        stage("place: refine"))
    evaluated = screened + refined
    finalists, seen = [], set()
    for s in sorted((s for s in evaluated if s.refused is None), key=SetupScore.rank_key):
        if s.identity not in seen and len(finalists) < spec.final_top:
            seen.add(s.identity)
            finalists.append(s)
    magnets = {m.name: m for m in spec.magnets}
    final = [_task(spec, (s.base_xy_mm[0] * 1e-3, s.base_xy_mm[1] * 1e-3), math.radians(s.base_yaw_deg),
                   magnets[s.magnet], "final", spec.final_grid, keep=True) for s in finalists]
    given = SetupTask(spec.setup, spec.given_magnet, spec.fields_T, *spec.final_grid, True, "given")
    scores = map_tasks(evaluate_setup, final + [given], workers, dask, stage("place: final"))
    ranked = sorted((s for s in scores if s.refused is None), key=SetupScore.rank_key)
    return PlaceResult(ranked or [scores[-1]], scores[-1], evaluated, region, spec.seed, tuple(sensor_xy), scores)
