"""Design over a grid of field directions: every method per target, ``auto`` as the first within tolerance."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from twin.design import Design, FieldDesigner
from twin.scan import meander
from twin.sequence import Stop
from twin.targets import direction

COVERAGE_S = 0.95
COVERAGE_ANGLE_DEG = 1.0
ORDER = ("axis", "field-ik", "replace")


@dataclass
class DesignPoint:
    alpha_y: float
    alpha_z: float
    designs: dict[str, Design]  # per method
    auto: Design

    def covered(self, d: Design) -> bool:
        return d.ok and d.similarity >= COVERAGE_S and np.degrees(d.angle_error_rad) <= COVERAGE_ANGLE_DEG


@dataclass
class DesignGrid:
    alpha_y: np.ndarray
    alpha_z: np.ndarray
    field_T: float
    points: list[DesignPoint] = field(default_factory=list)

    def summary(self) -> dict:
        methods = list(self.points[0].designs) if self.points else []
        cov = {m: float(np.mean([p.covered(p.designs[m]) for p in self.points])) for m in methods}
        cov["auto"] = float(np.mean([p.covered(p.auto) for p in self.points]))
        used: dict[str, int] = {}
        for p in self.points:
            key = p.auto.method if p.covered(p.auto) else "none"
            used[key] = used.get(key, 0) + 1
        s99 = float(np.mean([p.auto.similarity >= 0.99 for p in self.points]))
        auto_ok = [p.auto for p in self.points if p.auto.ok]
        return {"n_targets": len(self.points), "field_mT": self.field_T * 1e3, "coverage": cov,
                "auto_S_ge_0.99": s99, "auto_methods_used": used,
                "auto_angle_error_deg_max": float(max((np.degrees(d.angle_error_rad) for d in auto_ok), default=np.nan)),
                "auto_amplitude_error_mT_max": float(max((d.amplitude_error_T * 1e3 for d in auto_ok), default=np.nan)),
                "auto_clearance_mm_min": float(min((d.clearance_m * 1e3 for d in auto_ok), default=np.nan))}

    def stops(self) -> list[Stop]:
        out = []
        for p in self.points:
            d = p.auto
            label = f"ay={np.degrees(p.alpha_y):g} az={np.degrees(p.alpha_z):g}"
            target = {"alpha_y_deg": float(np.degrees(p.alpha_y)), "alpha_z_deg": float(np.degrees(p.alpha_z)),
                      "method": d.method, "similarity": d.similarity, "B_target_mT": (d.B_target * 1e3).round(6).tolist()}
            out.append(Stop(label, d.q if p.covered(d) else None, target, d.B_target,
                            None if p.covered(d) else (d.reason or f"best S {d.similarity:.3f}")))
        return out


def run_design(twin, field_T: float, alpha_y: np.ndarray, alpha_z: np.ndarray, methods=ORDER,
               designer: FieldDesigner | None = None, progress=None) -> DesignGrid:
    """B = field_T * n(alpha_y, alpha_z) in the sensor frame, polarity sign included (the field, not the magnet
    axis, is the target). Consecutive targets start from the previous solution, so a scan stays smooth."""
    designer = designer or FieldDesigner(twin)
    grid = DesignGrid(alpha_y, alpha_z, field_T)
    q_prev = None
    order = meander(alpha_y, alpha_z)
    for k, (iy, iz) in enumerate(order):
        ay, az = float(alpha_y[iy]), float(alpha_z[iz])
        B = field_T * direction(ay, az)
        designs = {}
        for m in methods:
            designs[m] = designer.design(m, B, q_prev)
        auto = next((designs[m] for m in ORDER if m in designs and designs[m].within_tolerance),
                    max(designs.values(), key=lambda d: d.similarity))
        point = DesignPoint(ay, az, designs, auto)
        if point.covered(auto):
            q_prev = auto.q
        grid.points.append(point)
        if progress:
            progress(k + 1, len(order))
    return grid


DESIGN_HEADER = ["alpha_y_deg", "alpha_z_deg", "method", "ok", "similarity", "angle_error_deg", "amplitude_error_mT",
                 "clearance_mm", *[f"q{i}_rad" for i in range(1, 7)], "bx_target_mT", "by_target_mT", "bz_target_mT",
                 "bx_mT", "by_mT", "bz_mT", "reason"]


def design_table(grid: DesignGrid) -> tuple[list[str], list[list]]:
    """One row per target of the auto choice, for people (deg, mm, mT); joints in rad."""
    rows = []
    for p in grid.points:
        d = p.auto
        q = d.q if d.ok else np.full(6, np.nan)
        rows.append([round(np.degrees(p.alpha_y), 6), round(np.degrees(p.alpha_z), 6), d.method, int(d.ok),
                     round(d.similarity, 6), round(np.degrees(d.angle_error_rad), 6),
                     round(d.amplitude_error_T * 1e3, 6), round(d.clearance_m * 1e3, 3), *np.round(q, 8),
                     *np.round(d.B_target * 1e3, 6), *np.round(d.B_achieved * 1e3, 6), d.reason or ""])
    return DESIGN_HEADER, rows
