"""The octant scan of the seed paper's Fig. 2B: a grid of (alpha_y, alpha_z) visited as a meander, each point a
pose target at a fixed |B| or distance, solved by IK and read back through the twin (optionally perturbed by
a realistic error model, so the twin predicts what a real run will measure)."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from twin.bench.hall_model import HallModel
from twin.core.errors import ConfigError
from twin.core.parallel import map_ordered
from twin.core.rotations import frames_with_x
from twin.design.base import FieldMatch
from twin.field.targets import ALPHA_RANGES, PoseTarget, distance_for_field, distance_limits, solid_angles
from twin.kinematics.pose_ik import PoseIK
from twin.model.twin import Twin

MAX_GRID_TARGETS = 20_000  # a 1-degree whole sphere is 65 000: beyond any sensible request


@dataclass(frozen=True)
class ErrorModel:
    """The errors of a real run that ``run_scan(errors=...)`` applies.

    Attributes
    ----------
    position_sigma_m : float
        Per axis, of the magnet centre (m).
    angle_sigma_rad : float
        Tilt of the magnet axis (rad).
    polarization_tolerance : float
        The polarization is off by a uniform draw in +- this, once per run.
    hall : HallModel
        Noise and quantisation of the reading at each point.
    seed : int
        Of the draws.
    """

    position_sigma_m: float = 0.5e-3  # per axis, of the magnet centre
    angle_sigma_rad: float = math.radians(0.1)  # tilt of the magnet axis
    polarization_tolerance: float = 0.02  # the magnet's J is off by a uniform draw in +-this (one per run)
    hall: HallModel = HallModel()  # noise and quantisation of the one reading per point
    seed: int = 0


def meander(alpha_y: np.ndarray, alpha_z: np.ndarray) -> list[tuple[int, int]]:
    """Grid indices (iy, iz) in the paper's visiting order: alpha_z sweeps up, then down, row by row."""
    order = []
    for iy in range(len(alpha_y)):
        cols = range(len(alpha_z)) if iy % 2 == 0 else range(len(alpha_z) - 1, -1, -1)
        order += [(iy, iz) for iz in cols]
    return order


def grid(lo_deg: float, hi_deg: float, step_deg: float, name: str) -> np.ndarray:
    """Angles (rad) from lo to hi in steps, for ``alpha_y`` or ``alpha_z``; ConfigError when empty or outside
    the angle's allowed range."""
    allowed = np.degrees(ALPHA_RANGES[name])
    if not (math.isfinite(step_deg) and step_deg > 0):
        raise ConfigError(f"{name} step must be a positive number of degrees, got {step_deg}")
    if not (math.isfinite(lo_deg) and math.isfinite(hi_deg)) or hi_deg < lo_deg:
        raise ConfigError(f"{name} range [{lo_deg}, {hi_deg}] deg is empty: give LO <= HI")
    if lo_deg < allowed[0] - 1e-9 or hi_deg > allowed[1] + 1e-9:
        raise ConfigError(f"{name} range [{lo_deg:g}, {hi_deg:g}] deg is outside the allowed "
                          f"[{allowed[0]:g}, {allowed[1]:g}] deg")
    check_grid_size(int((hi_deg - lo_deg) / step_deg) + 1, f"{name} grid")  # before allocating it
    values = np.arange(lo_deg, hi_deg + 1e-9, step_deg)
    return np.radians(values)


def check_grid_size(n: int, what: str = "grid") -> None:
    """ConfigError when a grid of ``n`` targets is larger than MAX_GRID_TARGETS."""
    if n > MAX_GRID_TARGETS:
        raise ConfigError(f"the {what} has {n} targets, more than the {MAX_GRID_TARGETS} magtwin takes in one "
                          f"command: use a coarser --step-deg or a smaller range")


@dataclass
class ScanPoint(FieldMatch):
    """One target of a scan, visited in ``order``: reachable or why not, its joints, the designed and achieved
    fields (sensor frame, T); ``angle_error_rad`` and ``amplitude_error_T`` as any ``FieldMatch``."""

    order: int
    alpha_y: float
    alpha_z: float
    distance_m: float
    reachable: bool
    reason: str | None
    q: np.ndarray
    B_design: np.ndarray  # sensor frame, T
    B_achieved: np.ndarray  # sensor frame, T (nan when unreachable)
    detail: str = ""  # why not, in words (the contacts of a colliding pose)
    contacts: tuple = ()  # twin.model.collision.Contact of the first colliding solution

    @property
    def B_target(self) -> np.ndarray:  # FieldMatch's name for the field aimed at
        return self.B_design

    @property
    def ok(self) -> bool:
        return self.reachable


@dataclass
class DirectionGrid:
    """A grid of field directions, ``alpha_y`` x ``alpha_z`` (ndarray each, rad: the seed paper's angles,
    ``twin.field.targets``), and its ``points`` (each with its ``alpha_y`` and ``alpha_z``) in the order visited:
    what a scan and a design grid share."""

    alpha_y: np.ndarray
    alpha_z: np.ndarray

    def solid_angles(self) -> np.ndarray:
        """The solid angle (sr) each point stands for, in the order of ``points`` (docs/field.md section 9)."""
        cells = solid_angles(self.alpha_y, self.alpha_z)
        index = {(float(y), float(z)): (i, j) for i, y in enumerate(self.alpha_y) for j, z in enumerate(self.alpha_z)}
        return np.array([cells[index[(p.alpha_y, p.alpha_z)]] for p in self.points])


@dataclass
class ScanResult(DirectionGrid):
    """The octant scan of the seed paper's Fig. 2B (a ``DirectionGrid``).

    Attributes
    ----------
    points : list of ScanPoint
        One per target, in the order visited: reachable or why not, joints, designed and achieved fields.
    perturbed : bool
        Whether an ``ErrorModel`` was applied.
    """
    points: list[ScanPoint] = field(default_factory=list)
    perturbed: bool = False

    def summary(self) -> dict:
        ok = [p for p in self.points if p.reachable]
        ang = np.degrees([p.angle_error_rad for p in ok]) if ok else np.array([np.nan])
        amp = np.array([p.amplitude_error_T for p in ok]) * 1e3 if ok else np.array([np.nan])
        reasons: dict[str, int] = {}
        for p in self.points:
            if not p.reachable:
                reasons[p.reason] = reasons.get(p.reason, 0) + 1
        return {
            "n_targets": len(self.points),
            "n_reachable": len(ok),
            "angle_error_deg": {"mean": float(np.mean(ang)), "median": float(np.median(ang)), "max": float(np.max(ang))},
            "amplitude_error_mT": {"mean": float(np.mean(amp)), "max": float(np.max(amp))},
            "unreachable_reasons": reasons,
            "perturbed": self.perturbed,
        }


TABLE_HEADER = ["order", "alpha_y_deg", "alpha_z_deg", "distance_mm", "reachable", "reason",
                *[f"q{i}_rad" for i in range(1, 7)], "bx_design_mT", "by_design_mT", "bz_design_mT",
                "bx_mT", "by_mT", "bz_mT", "angle_error_deg", "amplitude_error_mT"]


def result_table(result: ScanResult) -> tuple[list[str], list[list]]:
    """One row per point, for people (deg, mm, mT); joints in rad as the bridge sends them."""
    rows = []
    for p in result.points:
        q = p.q if p.reachable else np.full(6, np.nan)
        rows.append([p.order, round(np.degrees(p.alpha_y), 6), round(np.degrees(p.alpha_z), 6),
                     round(p.distance_m * 1e3, 4), int(p.reachable), p.reason or "",
                     *np.round(q, 8), *np.round(p.B_design * 1e3, 6), *np.round(p.B_achieved * 1e3, 6),
                     round(np.degrees(p.angle_error_rad), 6), round(p.amplitude_error_T * 1e3, 6)])
    return TABLE_HEADER, rows


COLLIDING = ("scene_collision", "self_collision")


def collision_summary(result: ScanResult) -> dict:
    """Fig. 3A counts: free (a collision-free IK solution), colliding (solutions exist, all collide), or
    unreachable (no kinematic solution), and which scene components the colliding poses hit."""
    colliding = [p for p in result.points if p.reason in COLLIDING]
    hits: dict[str, int] = {}
    for p in colliding:
        for comp in {_component(c) for c in p.contacts}:
            hits[comp] = hits.get(comp, 0) + 1
    n = len(result.points)
    n_free = sum(p.reachable for p in result.points)
    return {"n_targets": n, "n_free": n_free, "n_colliding": len(colliding),
            "n_unreachable": n - n_free - len(colliding), "free_fraction": n_free / n if n else 0.0,
            "colliding_with": dict(sorted(hits.items(), key=lambda kv: -kv[1]))}


def _component(contact) -> str:
    """The scene-side part of a contact, without its coacd part index (``objective_0`` -> ``objective``)."""
    if contact.self_collision:
        return "robot itself"
    head, _, tail = contact.scene_part.rpartition("_")
    return head if tail.isdigit() and head else contact.scene_part


class Perturber:
    """Draws the errors of one run: magnet pose per point, polarization once, Hall noise and LSB per reading."""

    def __init__(self, model: ErrorModel):
        self.model = model
        self.rng = np.random.default_rng(model.seed)
        self.polarization_scale = 1 + self.rng.uniform(-1, 1) * model.polarization_tolerance

    def poses(self, pos: np.ndarray, rot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Perturbed magnet poses for (N,3) positions and (N,3,3) rotations."""
        m, n = self.model, len(pos)
        axis = self.rng.normal(size=(n, 3))
        axis /= np.linalg.norm(axis, axis=1, keepdims=True)
        tilt = Rotation.from_rotvec(axis * self.rng.normal(0, m.angle_sigma_rad, (n, 1))).as_matrix()
        return pos + self.rng.normal(0, m.position_sigma_m, (n, 3)), tilt @ rot

    def readings(self, B: np.ndarray) -> np.ndarray:
        """Hall readings of true fields B (N,3): noise, then quantisation to the LSB."""
        return self.model.hall.reading(B, 1, self.rng)


PARALLEL_MIN_TARGETS = 2000  # a target's IK takes ~1 ms and a worker ~2 s to start: smaller grids stay here


def _pose_candidates(ik: PoseIK, target):
    return ik.candidates(*target)


def _scan_distance(twin: Twin, field_T: float | None, distance_m: float | None) -> float:
    """The targets' distance (m): for the on-axis |B| asked, or the distance asked, within the tool's range."""
    limits = distance_limits(twin.setup.tool)
    if field_T is not None:
        return distance_for_field(twin.field, field_T, limits)
    if not (limits.min_m <= distance_m <= limits.max_m):
        raise ConfigError(f"distance {distance_m * 1e3:.1f} mm is outside {limits.min_m * 1e3:.1f}-"
                          f"{limits.max_m * 1e3:.0f} mm (magnet face clear of the sensor, within reach)")
    return distance_m


def _achieved_fields(twin: Twin, solutions, errors: ErrorModel | None) -> np.ndarray:
    """The field (N, 3, sensor frame, T) of each reached solution in one batch, through the error model if
    given; NaN where a target was not reached."""
    B_achieved = np.full((len(solutions), 3), np.nan)
    reached = np.array([s.ok for s in solutions])
    if not reached.any():
        return B_achieved
    states = twin.states(np.array([s.q for s, ok in zip(solutions, reached) if ok]))
    if errors is None:
        B_achieved[reached] = states.B_sensor
    else:
        background = twin.sensor_rot.T @ twin.field.background_T  # sensor frame
        perturber = Perturber(errors)
        B_magnet = twin.field_at_sensor(*perturber.poses(states.magnet_pos, states.magnet_rot))[0] - background
        B_achieved[reached] = perturber.readings(B_magnet * perturber.polarization_scale + background)
    return B_achieved


def run_scan(twin: Twin, *, field_T: float | None = None, distance_m: float | None = None,
             alpha_y: np.ndarray, alpha_z: np.ndarray, errors: ErrorModel | None = None,
             ik: PoseIK | None = None, progress=None, workers: int | None = 1) -> ScanResult:
    """Scan a grid of pose targets at a fixed on-axis |B| or distance.

    Parameters
    ----------
    twin : Twin
        The twin scanned.
    field_T, distance_m : float, optional
        The on-axis |B| (T) or distance (m) of every target; one of them.
    alpha_y, alpha_z : ndarray
        The grid's angles (rad).
    errors : ErrorModel, optional
        A real run's errors, applied to each reachable point.
    ik : PoseIK, optional
        The pose IK.
    progress : callable, optional
        Told of each target.
    workers : int or None
        Local processes for the IK candidates (None: all cores); the result is the same for any count.

    Returns
    -------
    ScanResult
        Designed fields in the sensor frame.
    """
    if (field_T is None) == (distance_m is None):
        raise ConfigError("give exactly one of a field magnitude or a distance")
    twin.setup.tool.require_axial("the octant scan")
    r = _scan_distance(twin, field_T, distance_m)
    ik = ik or PoseIK(twin)
    check_grid_size(len(alpha_y) * len(alpha_z), "alpha_y x alpha_z grid")  # before any work on it
    order = meander(alpha_y, alpha_z)
    targets = [PoseTarget(twin.sensor_pos, float(alpha_y[iy]), float(alpha_z[iz]), r) for iy, iz in order]
    found = map_ordered(twin.setup, PoseIK.for_setup, _pose_candidates,
                        [(t.magnet_position, t.axis) for t in targets], workers, ik, progress,
                        min_items_per_worker=PARALLEL_MIN_TARGETS)
    solutions, q_prev = [], None
    for cands in found:  # in order: each target's pose is chosen from the previous waypoint's
        sol = ik.choose(cands, q_start=q_prev)
        q_prev = sol.q if sol.ok else q_prev
        solutions.append(sol)
    # Designed: the field of the ideal pose (exact model), along +-n with the magnitude at r; one batch.
    ideal_pos = np.array([t.magnet_position for t in targets])
    ideal_rot = frames_with_x([t.axis for t in targets])
    B_design = twin.field_at_sensor(ideal_pos, ideal_rot)[0]
    B_achieved = _achieved_fields(twin, solutions, errors)
    result = ScanResult(alpha_y, alpha_z, perturbed=errors is not None)
    for k, (target, sol) in enumerate(zip(targets, solutions)):
        contacts = tuple(sol.collision.contacts) if (sol.collision and not sol.ok) else ()
        result.points.append(ScanPoint(k, target.alpha_y, target.alpha_z, r, sol.ok, sol.reason, sol.q,
                                       B_design[k], B_achieved[k], sol.detail, contacts))
    return result
