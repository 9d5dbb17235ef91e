"""Two arms: seconds per two-arm design beside the single-arm design of the same targets, the octant's spread
ratio, the gradient case, and the gradient tensor's cost beside the field's."""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from benchmarks.timing import side_by_side

ROOT = Path(__file__).resolve().parents[2]
SETUP = ROOT / "examples" / "two_arms_free.toml"


def _arms():
    from twin.bench.setup_file import SetupOptions, build_setup
    from twin.model.arms import Arms

    return Arms(build_setup(SetupOptions(setup_file=str(SETUP)))[0])


def _timed(fn, items) -> tuple[list, list[float]]:
    out, times = [], []
    for item in items:
        t0 = time.perf_counter()
        out.append(fn(item))
        times.append(time.perf_counter() - t0)
    return out, times


def two_arm_design(step_deg: float = 15.0) -> dict:
    """The 10 mT octant of the free two-arm bench, 1 mm sample: seconds per target of the two-arm uniform design
    and of the first arm's single-arm design of the same targets (auto, and its most uniform candidate), the
    spread ratios; then 1 mT/mm along the sensor's x at 5 mT (B along x)."""
    from twin.design.designer import FieldDesigner
    from twin.design.two_arms import GradientGoal, TwoArmDesigner
    from twin.design.uniform import most_uniform
    from twin.field.targets import direction
    from twin.studies.scan import grid

    arms = _arms()
    two, one = TwoArmDesigner(arms, 1e-3), FieldDesigner(arms.twins[0])
    ay, az = grid(0, 90, step_deg, "alpha_y"), grid(0, 90, step_deg, "alpha_z")
    targets = [10e-3 * direction(y, z) for y in ay for z in az]
    designs, t_two = _timed(two.design, targets)
    singles, t_one = _timed(lambda B: most_uniform(one.twin, one.candidates("auto", B), 1e-3)[1], targets)
    ratios = np.array([d.spread_T / s if d.ok else np.inf for d, s in zip(designs, singles)])
    goal = GradientGoal(1.0, np.array([1.0, 0.0, 0.0]))
    t0 = time.perf_counter()
    g = two.design(5e-3 * direction(0.0, 0.0), goal)
    return {"n": len(targets), "two_arm_median_s": float(np.median(t_two)), "two_arm_max_s": float(np.max(t_two)),
            "single_arm_median_s": float(np.median(t_one)),
            "ratio_two_to_single_time": float(np.median(t_two) / np.median(t_one)),
            "designed": float(np.mean([d.within_tolerance for d in designs])),
            "spread_ratio_median": float(np.median(ratios)), "spread_ratio_le_0.1": float(np.mean(ratios <= 0.1)),
            "within_payload": all(all(x.ok for x in d.loads) for d in designs if d.ok),
            "gradient_case": {"ok": g.ok, "mT_per_mm": g.gradient_along_T_per_m, "seconds": time.perf_counter() - t0,
                              "force_N": max(float(np.linalg.norm(x.force_N)) for x in g.loads) if g.ok else None}}


def gradient_cost(n: int = 2000) -> dict:
    """The exact gradient tensor of n poses (18 field evaluations each, one batched call) beside the field of the
    same poses: the ratio is the field's time over the gradient's."""
    from twin import Twin
    from twin.field.gradient import field_gradient

    twin = Twin()
    rng = np.random.default_rng(0)
    lo, hi = twin.planning_range.T
    _, _, pos, rot = twin.magnet_poses(rng.uniform(lo, hi, (n, 6)))
    return side_by_side(n, lambda: field_gradient(twin.field, twin.sensor_pos, pos, rot),
                        lambda: twin.field.world(twin.sensor_pos, pos, rot), 5)
