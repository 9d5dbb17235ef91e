"""Design over a grid of field directions: every method per target, ``auto`` as the first within tolerance."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from twin.core.parallel import map_ordered
from twin.design import Design, FieldDesigner, choose
from twin.design.base import Candidates
from twin.design.methods import ORDER
from twin.design.uniform import design_spreads, most_uniform
from twin.field.targets import direction
from twin.planning.sequence import Stop
from twin.studies.scan import DirectionGrid, check_grid_size, meander

COVERAGE_S = 0.95
COVERAGE_ANGLE_DEG = 1.0


@dataclass
class DesignPoint:
    alpha_y: float
    alpha_z: float
    designs: dict[str, Design]  # per method
    auto: Design
    primary: str = "auto"  # the method whose designs the grid's plan and table use
    spread_T: float = float("nan")  # the chosen design's spread over the sample (T), when a sample is given
    default_spread_T: float = float("nan")  # the default choice's spread, for the gain of --objective uniform

    @property
    def chosen(self) -> Design:
        return self.auto if self.primary == "auto" else self.designs[self.primary]

    def covered(self, d: Design) -> bool:
        return d.ok and d.similarity >= COVERAGE_S and np.degrees(d.angle_error_rad) <= COVERAGE_ANGLE_DEG


@dataclass
class DesignGrid(DirectionGrid):
    """The designs of a grid of field directions (a ``DirectionGrid``).

    Attributes
    ----------
    field_T : float
        |B| of every target (T).
    points : list of DesignPoint
        One per target, in the order visited (a meander).
    """
    field_T: float
    points: list[DesignPoint] = field(default_factory=list)
    objective: str = "default"
    sample_size_m: float | None = None  # the sample the spread is reported over (None: not reported)

    def coverage(self, method: str | None = "auto") -> float:
        """The covered fraction of the solid angle the grid spans, by ``method`` (``auto``, one of the methods
        run, or None for each point's chosen design)."""
        w = self.solid_angles()
        hit = [p.covered(p.chosen if method is None else p.auto if method == "auto" else p.designs[method])
               for p in self.points]
        return round(float(np.dot(w, hit) / w.sum()), 12) if self.points else 0.0  # all covered: exactly 1

    def summary(self) -> dict:
        methods = list(self.points[0].designs) if self.points else []
        cov = {m: self.coverage(m) for m in [*methods, "auto"]}
        rows = {m: float(np.mean([p.covered(p.auto if m == "auto" else p.designs[m]) for p in self.points]))
                for m in cov}
        used: dict[str, int] = {}
        for p in self.points:
            key = p.auto.method.removeprefix("auto:") if p.covered(p.auto) else "none"
            used[key] = used.get(key, 0) + 1
        s99 = float(np.mean([p.auto.similarity >= 0.99 for p in self.points]))
        auto_ok = [p.auto for p in self.points if p.auto.ok]
        return {"n_targets": len(self.points), "field_mT": self.field_T * 1e3, "coverage": cov, "coverage_rows": rows,
                "auto_S_ge_0.99": s99, "auto_methods_used": used,
                "auto_angle_error_deg_max": float(max((np.degrees(d.angle_error_rad) for d in auto_ok), default=np.nan)),
                "auto_amplitude_error_mT_max": float(max((d.amplitude_error_T * 1e3 for d in auto_ok), default=np.nan)),
                "auto_clearance_mm_min": float(min((d.clearance_m * 1e3 for d in auto_ok), default=np.nan)),
                **self.spread_summary()}

    def spread_summary(self) -> dict:
        """The objective, and with a sample the medians of the spread (mT) and of the default choice's over it."""
        if self.sample_size_m is None:
            return {} if self.objective == "default" else {"objective": self.objective}
        chosen = np.array([p.spread_T for p in self.points])
        default = np.array([p.default_spread_T for p in self.points])
        ok = np.isfinite(chosen) & np.isfinite(default) & (chosen > 0)
        return {"objective": self.objective, "sample_size_mm": self.sample_size_m * 1e3,
                "spread_mT_median": _median(chosen * 1e3), "default_spread_mT_median": _median(default * 1e3),
                "spread_gain_median": _median(default[ok] / chosen[ok])}

    def stops(self) -> list[Stop]:
        out = []
        for p in self.points:
            d = p.chosen
            label = f"ay={np.degrees(p.alpha_y):g} az={np.degrees(p.alpha_z):g}"
            target = {"alpha_y_deg": float(np.degrees(p.alpha_y)), "alpha_z_deg": float(np.degrees(p.alpha_z)),
                      "method": d.method, "similarity": d.similarity, "B_target_mT": (d.B_target * 1e3).round(6).tolist()}
            out.append(Stop(label, d.q if p.covered(d) else None, target, d.B_target,
                            None if p.covered(d) else (d.reason or f"best S {d.similarity:.3f}")))
        return out


def _median(values) -> float | None:
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    return round(float(np.median(v)), 6) if len(v) else None


def _designer(setup):
    from twin.model.twin import Twin

    return FieldDesigner(Twin(setup))


def _candidates(designer, job):
    """The requested methods' candidates for one target, and auto's (reusing them): the part of a grid that
    parallelises."""
    B, methods = job
    found = {m: designer.candidates(m, B) for m in methods}
    found["auto"] = designer.methods["auto"].candidates(B, dict(found))
    return found


def run_design(twin, field_T: float, alpha_y: np.ndarray, alpha_z: np.ndarray, methods=("axis",),
               designer: FieldDesigner | None = None, progress=None, workers: int | None = 1,
               primary: str = "auto", objective: str = "default", sample_size_m: float | None = None) -> DesignGrid:
    """Design every field of a grid of directions, B = field_T n(alpha_y, alpha_z) (sensor frame, the field itself the
    target), visited as a meander.

    Parameters
    ----------
    twin : Twin
        The twin to design for.
    field_T : float
        |B| of every target (T).
    alpha_y, alpha_z : ndarray
        The grid's angles (rad).
    methods : tuple of str
        Methods run on every target for comparison (``auto`` is always run, as far as needed).
    designer : FieldDesigner, optional
        The designer (default: a new one).
    progress : callable, optional
        Told of each target.
    workers : int or None
        Local processes for the candidates (None: all cores); the result is the same for any count.
    primary : str
        The method whose designs the grid's plan uses.
    objective : {"default", "uniform"}
        How each target's design is chosen among its candidates: clearance and travel, or the least spread over
        the sample (``twin.design.uniform``).
    sample_size_m : float, optional
        The sample's edge: each point's spread (and the default choice's) is reported over it.

    Returns
    -------
    DesignGrid
        Each target's designs.
    """
    designer = designer or FieldDesigner(twin)
    if primary != "auto" and primary not in methods:
        raise ValueError(f"the primary method {primary!r} must be one of the methods run")
    for m in methods:
        if m not in ORDER:
            raise ValueError(f"a design grid runs the methods {', '.join(ORDER)}, not {m!r}")
    check_grid_size(len(alpha_y) * len(alpha_z), "alpha_y x alpha_z grid")  # before any work on it
    if objective == "uniform" and sample_size_m is None:
        raise ValueError("the uniform objective needs a sample size")
    order = meander(alpha_y, alpha_z)
    targets = [field_T * direction(float(alpha_y[iy]), float(alpha_z[iz])) for iy, iz in order]
    found = map_ordered(twin.setup, _designer, _candidates, [(designer.validate_target(B), tuple(methods))
                                                             for B in targets], workers, designer, progress)
    grid = DesignGrid(alpha_y, alpha_z, field_T, objective=objective, sample_size_m=sample_size_m)
    _choose_all(grid, designer, order, found, methods, primary)
    return grid


def _choose_all(grid: DesignGrid, designer, order, found, methods, primary: str) -> None:
    """Each target's choices in the order visited (each from the last covered one), into ``grid.points``."""
    q_prev = None
    for (iy, iz), cands in zip(order, found):
        designs = {m: choose(cands[m], q_prev) for m in methods}
        auto = choose(cands["auto"], q_prev)
        point = DesignPoint(float(grid.alpha_y[iy]), float(grid.alpha_z[iz]), designs, auto, primary)
        if grid.sample_size_m is not None:
            pool = Candidates(primary, cands[primary].B_target, [d for c in cands.values() for d in c.designs])
            _with_spread(designer.twin, point, pool, grid.objective, grid.sample_size_m, q_prev)
        if point.covered(point.chosen):
            q_prev = point.chosen.q
        grid.points.append(point)


def _with_spread(twin, point: DesignPoint, cands, objective: str, size_m: float, q_prev) -> None:
    """The point's spread over the sample, and its default choice's; under ``uniform`` its chosen design becomes
    the most uniform of ``cands`` (every method's candidates that were run)."""
    point.default_spread_T = float(design_spreads(twin, [point.chosen], size_m)[0])
    point.spread_T = point.default_spread_T
    if objective == "uniform" and cands.designs:
        best, point.spread_T = most_uniform(twin, cands, size_m, q_prev)
        if point.primary == "auto":
            point.auto = best
        else:
            point.designs[point.primary] = best


DESIGN_HEADER = ["alpha_y_deg", "alpha_z_deg", "method", "ok", "similarity", "angle_error_deg", "amplitude_error_mT",
                 "clearance_mm", *[f"q{i}_rad" for i in range(1, 7)], "bx_target_mT", "by_target_mT", "bz_target_mT",
                 "bx_mT", "by_mT", "bz_mT", "reason"]


def design_table(grid: DesignGrid) -> tuple[list[str], list[list]]:
    """One row per target of the auto choice, for people (deg, mm, mT); joints in rad."""
    rows = []
    spread = grid.sample_size_m is not None
    for p in grid.points:
        d = p.chosen
        q = d.q if d.ok else np.full(6, np.nan)
        rows.append([round(np.degrees(p.alpha_y), 6), round(np.degrees(p.alpha_z), 6), d.method, int(d.ok),
                     round(d.similarity, 6), round(np.degrees(d.angle_error_rad), 6),
                     round(d.amplitude_error_T * 1e3, 6), round(d.clearance_m * 1e3, 3), *np.round(q, 8),
                     *np.round(d.B_target * 1e3, 6), *np.round(d.B_achieved * 1e3, 6), d.reason or ""]
                    + ([round(p.spread_T * 1e3, 6), round(p.default_spread_T * 1e3, 6)] if spread else []))
    return DESIGN_HEADER + (["spread_mT", "default_spread_mT"] if spread else []), rows
