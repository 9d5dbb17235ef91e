"""magtwin benchmarks: each entry is measured side by side with its bare-library baseline in the same run.

    python tools/bench.py [NAME ...]      # all entries by default; one JSON object on stdout, keyed by name

Benchmarks are not tests: nothing here asserts a time. Rates are medians over repeats.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path
from typing import Callable

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402


def _median_time(fn: Callable[[], object], repeats: int) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def _side_by_side(n: int, twin_fn, bare_fn, repeats: int) -> dict:
    t_twin, t_bare = _median_time(twin_fn, repeats), _median_time(bare_fn, repeats)
    return {"n": n, "twin_per_s": n / t_twin, "bare_per_s": n / t_bare, "ratio": t_bare / t_twin,
            "repeats": repeats}


def field_throughput(n: int = 10_000, repeats: int = 7) -> dict:
    """B at the sensor for n magnet poses: the twin's batched field vs a bare magpylib getB of the same magnet
    (Collection of outer cylinder and hole) on a path of the same poses."""
    import magpylib as magpy
    from scipy.spatial.transform import Rotation

    from twin import Twin

    twin = Twin()
    rng = np.random.default_rng(0)
    pos = twin.sensor_pos + rng.normal(size=(n, 3)) * 0.05 + [-0.12, 0, 0]
    rot = Rotation.random(n, random_state=1).as_matrix()

    m, src = twin.setup.tool.magnet, twin.field.sources
    parts = [magpy.magnet.Cylinder(dimension=tuple(d), polarization=tuple(p), position=tuple(x),
                                   orientation=Rotation.from_matrix(r))
             for d, p, x, r in zip(src.dimensions, src.polarizations, src.positions, src.rotations)]
    magnet = magpy.Collection(*parts)
    magnet.position = pos
    magnet.orientation = Rotation.from_matrix(rot)
    sensor = magpy.Sensor(position=twin.sensor_pos)

    def twin_fn():
        return twin.field_at_sensor(pos, rot)

    def bare_fn():
        return magpy.getB(magnet, sensor, sumup=True)

    np.testing.assert_allclose(twin_fn()[1], np.squeeze(bare_fn()), rtol=1e-7, atol=1e-12)  # same work
    out = _side_by_side(n, twin_fn, bare_fn, repeats)
    # For information: whole configurations (forward kinematics + field) per second through twin.states.
    Q = rng.uniform(*twin.joint_range.T, size=(n, 6))
    out["configurations_per_s"] = n / _median_time(lambda: twin.states(Q), max(1, repeats // 2))
    out["magnet"] = f"D{m.diameter_m * 1e3:g} x {m.length_m * 1e3:g} mm, hole {m.hole}"
    return out


def collision_rate(n: int = 10_000, repeats: int = 5, scene: str = "free") -> dict:
    """Configurations per second through the twin's collision check vs a bare mj_kinematics + mj_collision
    loop on the same model and configurations."""
    import mujoco

    from twin import CollisionChecker, Setup, Twin

    twin = Twin(Setup(scene=scene))
    checker = CollisionChecker(twin.assembly)
    model, data = twin.model, mujoco.MjData(twin.model)
    Q = np.random.default_rng(0).uniform(*twin.joint_range.T, size=(n, 6))
    adr = twin.assembly.joint_qpos

    def bare_fn():
        free = 0
        for q in Q:
            data.qpos[adr] = q
            mujoco.mj_kinematics(model, data)
            mujoco.mj_collision(model, data)
            free += data.ncon == 0
        return free

    out = _side_by_side(n, lambda: checker.free_mask(Q), bare_fn, repeats)
    out["free_fraction"] = float(checker.free_mask(Q).mean())
    out["scene"] = scene
    out["ngeom"] = int(model.ngeom)
    return out


def collision_rate_confocal() -> dict:
    return collision_rate(scene="confocal")


def plan_time(n: int = 200, timeout_s: float = 1.0) -> dict:
    """200 random pairs of free configurations in the confocal scene, planned by each planner (in process,
    with simplification and dense re-validation). Baseline: the bare collision checks the problems need
    (straight-line validity of each pair), to put the times in scale."""
    from twin import CollisionChecker, Setup, Twin
    from twin.planning import PLANNERS, first_collision, plan_path

    twin = Twin(Setup(scene="confocal"))
    checker = CollisionChecker(twin.assembly)
    rng = np.random.default_rng(7)
    lo, hi = twin.planning_range.T
    configs = []
    while len(configs) < 2 * n:
        q = rng.uniform(lo, hi)
        if checker.is_free(q):
            configs.append(q)
    pairs = list(zip(configs[::2], configs[1::2]))
    t0 = time.perf_counter()
    straight = np.array([first_collision(checker, np.stack(p)) is None for p in pairs])
    straight_ms = (time.perf_counter() - t0) / n * 1e3
    out = {"n": n, "timeout_s": timeout_s, "straight_line_free": int(straight.sum()),
           "straight_line_check_mean_ms": straight_ms}
    for planner in PLANNERS:
        ms, ok = [], 0
        for a, b in pairs:
            r = plan_path(checker, twin.planning_range, a, b, planner, timeout_s)
            ms.append(r.planning_time_s * 1e3)
            ok += r.ok and r.planning_time_s <= timeout_s * 1.05
        ms = np.array(ms)
        out[planner] = {"success_rate": ok / n, "median_ms": float(np.median(ms)), "p95_ms": float(np.percentile(ms, 95)),
                        "median_ms_when_the_straight_line_collides": float(np.median(ms[~straight]))}
    return out


def _fk_targets(twin, checker, n, seed=0):
    """Targets made by FK of random collision-free configurations inside the planning range (the joint range
    less the safety gate's margin): reachable by construction."""
    rng = np.random.default_rng(seed)
    lo, hi = twin.planning_range.T
    out = []
    while len(out) < n:
        q = rng.uniform(lo, hi)
        if checker.is_free(q):
            s = twin.state(q)
            out.append((s.magnet_pos, s.magnet_axis))
    return out


def _bare_mink_solve(twin, target_pos, target_axis, iterations=60):
    """Baseline: mink alone, one seed (home), same tasks and tolerance, no collision re-check."""
    import mink

    from twin.ned2 import HOME
    from twin.model import MAGNET_SITE

    cfg = mink.Configuration(twin.model, HOME.copy())
    pos = mink.FrameTask(MAGNET_SITE, "site", position_cost=1.0, orientation_cost=0.0)
    axis = mink.AxisAlignTask(MAGNET_SITE, "site", axis=(1.0, 0.0, 0.0), cost=1.0)
    pos.set_target(mink.SE3.from_translation(target_pos))
    axis.set_target(target_axis)
    limits = [mink.ConfigurationLimit(twin.model)]
    sid = twin.assembly.magnet_site
    for _ in range(iterations):
        v = mink.solve_ik(cfg, [pos, axis], dt=1.0, solver="daqp", damping=1e-6, limits=limits)
        cfg.integrate_inplace(v, 1.0)
        a = cfg.data.site_xmat[sid].reshape(3, 3)[:, 0]
        if np.linalg.norm(cfg.data.site_xpos[sid] - target_pos) < 1e-5 and np.arccos(min(1.0, a @ target_axis)) < 1e-5:
            return True
    return False


def ik_success(n: int = 1000) -> dict:
    """Pose IK (multi-seed, collision re-checked) on n FK-made targets vs bare single-seed mink."""
    from twin import CollisionChecker, Twin
    from twin.ik import PoseIK

    twin = Twin()
    ik = PoseIK(twin)
    targets = _fk_targets(twin, CollisionChecker(twin.assembly), n)
    times, ok = [], 0
    for p, a in targets:
        t0 = time.perf_counter()
        ok += ik.solve(p, a).ok
        times.append(time.perf_counter() - t0)
    bare_times, bare_ok = [], 0
    for p, a in targets:
        t0 = time.perf_counter()
        bare_ok += _bare_mink_solve(twin, p, a)
        bare_times.append(time.perf_counter() - t0)
    ms = np.array(times) * 1e3
    bare_ms = np.array(bare_times) * 1e3
    return {"n": n, "success_rate": ok / n, "median_ms": float(np.median(ms)), "p95_ms": float(np.percentile(ms, 95)),
            "bare_success_rate": bare_ok / n, "bare_median_ms": float(np.median(bare_ms)),
            "bare_p95_ms": float(np.percentile(bare_ms, 95)), "ratio": float(np.median(bare_ms) / np.median(ms))}


def scan_time(step_deg: float = 5.0) -> dict:
    """A 19 x 19 octant scan at 5 mT end to end (targets, IK, collision checks, field) vs the bare mink IK of
    the same poses from one seed."""
    from twin import Twin
    from twin.scan import grid, run_scan
    from twin.targets import PoseTarget

    twin = Twin()
    ay, az = grid(0, 90, step_deg, "alpha_y"), grid(0, 90, step_deg, "alpha_z")
    t0 = time.perf_counter()
    result = run_scan(twin, field_T=5e-3, alpha_y=ay, alpha_z=az)
    t_twin = time.perf_counter() - t0
    n = len(result.points)
    r = result.points[0].distance_m
    t0 = time.perf_counter()
    for p in result.points:
        target = PoseTarget(twin.sensor_pos, p.alpha_y, p.alpha_z, r)
        _bare_mink_solve(twin, target.magnet_position, target.axis)
    t_bare = time.perf_counter() - t0
    return {"n": n, "twin_poses_per_s": n / t_twin, "bare_poses_per_s": n / t_bare, "ratio": t_bare / t_twin,
            "n_reachable": result.summary()["n_reachable"]}


def design_time(n: int = 12) -> dict:
    """Seconds per target for each design method on n octant targets in the confocal scene; baseline: the
    plain axis-aligned pose IK of the same targets (what the paper's pipeline starts from)."""
    from twin import Setup, Twin
    from twin.design import FieldDesigner
    from twin.targets import direction

    twin = Twin(Setup(scene="confocal"))
    fd = FieldDesigner(twin)
    rng = np.random.default_rng(3)
    targets = [5e-3 * direction(*rng.uniform(0, np.pi / 2, 2)) for _ in range(n)]
    out = {"n": n, "scene": "confocal"}
    for method in ("axis", "replace", "field-ik", "auto"):
        times, ok = [], 0
        for B in targets:
            t0 = time.perf_counter()
            ok += fd.design(method, B).within_tolerance
            times.append(time.perf_counter() - t0)
        out[method] = {"median_s": float(np.median(times)), "max_s": float(np.max(times)), "within_tolerance": ok / n}
    return out


def coverage(step_deg: float = 15.0) -> dict:
    """Octant coverage (S >= 0.95, <= 1 deg) per method and for auto, in both lab scenes (the cryostat in its
    free top/back octant and in the +x +y -z one)."""
    from twin import Setup, Twin
    from twin.design_run import run_design
    from twin.scan import grid

    out = {"step_deg": step_deg, "field_mT": 5.0}
    for scene, az in (("confocal", (0, 90)), ("cryostat", (90, 180)), ("cryostat", (0, 90))):
        twin = Twin(Setup(scene=scene))
        t0 = time.perf_counter()
        res = run_design(twin, 5e-3, grid(0, 90, step_deg, "alpha_y"), grid(*az, step_deg, "alpha_z"))
        s = res.summary()
        s["seconds"] = time.perf_counter() - t0
        out[f"{scene} az {az[0]}-{az[1]}"] = s
    # The acceptance grid of the field-IK alone: the paper's 10 deg octant in the confocal scene.
    twin = Twin(Setup(scene="confocal"))
    t0 = time.perf_counter()
    res = run_design(twin, 5e-3, grid(0, 90, 10, "alpha_y"), grid(0, 90, 10, "alpha_z"), methods=("field-ik",))
    s = res.summary()
    s["within_0.5deg_0.05mT"] = float(np.mean([p.designs["field-ik"].within_tolerance for p in res.points]))
    s["seconds"] = time.perf_counter() - t0
    out["confocal field-ik 10 deg"] = s
    return out


BENCHMARKS: dict[str, Callable[[], dict]] = {
    "field_throughput": field_throughput,
    "collision_rate": collision_rate,
    "collision_rate_confocal": collision_rate_confocal,
    "ik_success": ik_success,
    "scan_time": scan_time,
    "plan_time": plan_time,
    "design_time": design_time,
    "coverage": coverage,
}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("names", nargs="*", help=f"entries to run (default all): {', '.join(BENCHMARKS)}")
    args = parser.parse_args(argv)
    unknown = [n for n in args.names if n not in BENCHMARKS]
    if unknown:
        parser.exit(2, f"bench.py: error: unknown benchmark {', '.join(unknown)}; known: {', '.join(BENCHMARKS)}\n")
    report = {name: BENCHMARKS[name]() for name in (args.names or BENCHMARKS)}
    report["_machine"] = {"python": platform.python_version(), "cpu_count": os.cpu_count(),
                          "platform": platform.platform()}
    print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
