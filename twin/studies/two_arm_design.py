"""Two-arm design over a grid of field directions, each target beside the best single-arm design of it (the first
arm alone, ``--objective uniform``): how much the second arm gains across the sample."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from twin.design.designer import FieldDesigner
from twin.design.two_arms import GradientGoal, TwoArmDesign, TwoArmDesigner
from twin.design.uniform import most_uniform
from twin.field.targets import direction
from twin.studies.scan import DirectionGrid, check_grid_size, meander


@dataclass
class TwoArmPoint:
    alpha_y: float
    alpha_z: float
    design: TwoArmDesign
    single_arm_spread_T: float  # the first arm alone, its most uniform design (NaN: none)

    @property
    def covered(self) -> bool:
        return self.design.within_tolerance

    @property
    def spread_ratio(self) -> float:
        d = self.design
        return d.spread_T / self.single_arm_spread_T if d.ok and self.single_arm_spread_T > 0 else float("nan")


@dataclass
class TwoArmGrid(DirectionGrid):
    field_T: float
    objective: str
    sample_size_m: float
    goal: GradientGoal | None = None
    points: list[TwoArmPoint] = field(default_factory=list)

    def summary(self) -> dict:
        ok = [p for p in self.points if p.covered]
        ratios = np.array([p.spread_ratio for p in self.points])
        finite = ratios[np.isfinite(ratios)]
        out = {"n_targets": len(self.points), "field_mT": self.field_T * 1e3, "objective": self.objective,
               "sample_size_mm": self.sample_size_m * 1e3, "arms": 2,
               "coverage_targets": round(len(ok) / len(self.points), 6) if self.points else 0.0,
               "spread_ratio_median": round(float(np.median(finite)), 6) if len(finite) else None,
               "spread_ratio_le_0.1_fraction": round(float(np.mean(np.nan_to_num(ratios, nan=np.inf) <= 0.1)), 6)
               if self.points else 0.0,
               "spread_ratio_le_0.1_solid_angle": self._solid_angle_fraction(np.nan_to_num(ratios, nan=np.inf) <= 0.1),
               "spread_mT_median": _median([p.design.spread_T * 1e3 for p in ok]),
               "single_arm_spread_mT_median": _median([p.single_arm_spread_T * 1e3 for p in self.points]),
               "within_payload": all(all(x.ok for x in p.design.loads) for p in ok),
               "max_force_N": max((float(np.linalg.norm(x.force_N)) for p in ok for x in p.design.loads), default=None)}
        if self.goal is not None:
            errors = [abs(p.design.gradient_along_T_per_m / self.goal.T_per_m - 1) for p in ok]
            out.update({"gradient_mT_per_mm": self.goal.T_per_m, "gradient_direction_sensor":
                        self.goal.direction_sensor.round(9).tolist(),
                        "gradient_error_max": round(max(errors), 6) if errors else None,
                        "gradient_within_10pc_fraction": round(float(np.mean([e <= 0.1 for e in errors])), 6)
                        if errors else 0.0})
        return out


    def stops(self) -> list:
        """Each target as a stop of every arm (``twin.planning.arms_sequence.ArmsStop``), in the order visited."""
        from twin.planning.arms_sequence import ArmsStop

        out = []
        for p in self.points:
            d = p.design
            label = f"ay={np.degrees(p.alpha_y):g} az={np.degrees(p.alpha_z):g}"
            target = {"alpha_y_deg": float(np.degrees(p.alpha_y)), "alpha_z_deg": float(np.degrees(p.alpha_z)),
                      "method": d.method, "B_target_mT": (d.B_target * 1e3).round(6).tolist(),
                      "spread_mT": round(d.spread_T * 1e3, 6)}
            covered = p.covered
            out.append(ArmsStop(label, d.q if covered else None, target, d.B_target,
                                None if covered else (d.reason or "not within tolerance")))
        return out

    def _solid_angle_fraction(self, hit) -> float:
        """The fraction of the grid's solid angle (``twin.field.targets.solid_angles``, docs/field.md section 9)
        whose targets ``hit`` (in the order visited)."""
        if not self.points:
            return 0.0
        w = self.solid_angles()
        return round(float(np.dot(w, hit) / w.sum()), 6)


def _median(values) -> float | None:
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    return round(float(np.median(v)), 6) if len(v) else None


def run_two_arm_design(arms, field_T: float, alpha_y, alpha_z, *, objective: str = "uniform",
                       sample_size_m: float = 1e-3, goal: GradientGoal | None = None, progress=None) -> TwoArmGrid:
    """Design every field of a grid of directions with two arms (``twin.design.two_arms``), each beside the
    first arm's most uniform single-arm design.

    Parameters
    ----------
    arms : Arms
        A bench of two arms.
    field_T : float
        |B| of every target (T).
    alpha_y, alpha_z : ndarray
        The grid's angles (rad).
    objective : {"uniform", "gradient"}
    sample_size_m : float
        The sample's edge (m).
    goal : GradientGoal, optional
        The gradient of ``objective="gradient"``.
    progress : callable, optional
        ``progress(done, total)`` after each target.
    """
    check_grid_size(len(alpha_y) * len(alpha_z), "alpha_y x alpha_z grid")
    designer = TwoArmDesigner(arms, sample_size_m)
    single = FieldDesigner(arms.twins[0])
    grid = TwoArmGrid(alpha_y, alpha_z, field_T, objective, sample_size_m, goal)
    for iy, iz in meander(alpha_y, alpha_z):
        B = field_T * direction(float(alpha_y[iy]), float(alpha_z[iz]))
        design = designer.design(B, goal if objective == "gradient" else None)
        alone = float("nan")
        if np.linalg.norm(B) <= single.limits.field_range_T(single.twin.field)[1]:
            alone = most_uniform(single.twin, single.candidates("auto", B), sample_size_m)[1]
        grid.points.append(TwoArmPoint(float(alpha_y[iy]), float(alpha_z[iz]), design, alone))
        if progress is not None:
            progress(len(grid.points), len(alpha_y) * len(alpha_z))
    return grid


TWO_ARM_HEADER = ["alpha_y_deg", "alpha_z_deg", "method", "ok", "similarity", "angle_error_deg", "amplitude_error_mT",
                  "clearance_mm", *[f"q{i}_rad" for i in range(1, 7)], "bx_target_mT", "by_target_mT", "bz_target_mT",
                  "bx_mT", "by_mT", "bz_mT", "reason", *[f"q{i}_rad" for i in range(7, 13)], "spread_mT",
                  "single_arm_spread_mT", "spread_ratio", "gradient_along_mT_per_mm", "max_force_N"]


def two_arm_table(grid: TwoArmGrid) -> tuple[list[str], list[list]]:
    """One row per target: today's design.csv columns (the first arm's joints as q1..q6), then the second arm's
    q7..q12, the spread (mT) beside the single-arm design's, and the largest force between the magnets (N)."""
    rows = []
    for p in grid.points:
        d = p.design
        qa, qb = d.q if d.ok else (np.full(6, np.nan), np.full(6, np.nan))
        force = max((float(np.linalg.norm(x.force_N)) for x in d.loads), default=float("nan"))
        angle = np.degrees(d.angle_error_rad)
        rows.append([round(np.degrees(p.alpha_y), 6), round(np.degrees(p.alpha_z), 6), d.method, int(d.ok),
                     round(d.similarity, 6), round(angle, 6), round(d.amplitude_error_T * 1e3, 6),
                     round(d.clearance_m * 1e3, 3),
                     *np.round(qa, 8), *np.round(d.B_target * 1e3, 6), *np.round(d.B_achieved * 1e3, 6),
                     d.reason or "", *np.round(qb, 8), round(d.spread_T * 1e3, 6),
                     round(p.single_arm_spread_T * 1e3, 6), round(p.spread_ratio, 6),
                     round(d.gradient_along_T_per_m, 6), round(force, 6)])
    return TWO_ARM_HEADER, rows
