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

    np.testing.assert_allclose(twin_fn()[1], np.squeeze(bare_fn()), rtol=1e-9, atol=1e-15)  # same work
    out = _side_by_side(n, twin_fn, bare_fn, repeats)
    # For information: whole configurations (forward kinematics + field) per second through twin.states.
    Q = rng.uniform(*twin.joint_range.T, size=(n, 6))
    out["configurations_per_s"] = n / _median_time(lambda: twin.states(Q), max(1, repeats // 2))
    out["magnet"] = f"D{m.diameter_m * 1e3:g} x {m.length_m * 1e3:g} mm, hole {m.hole}"
    return out


def collision_rate(n: int = 10_000, repeats: int = 5) -> dict:
    """Configurations per second through the twin's collision check vs a bare mj_kinematics + mj_collision
    loop on the same model and configurations."""
    import mujoco

    from twin import CollisionChecker, Twin

    twin = Twin()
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
    return out


BENCHMARKS: dict[str, Callable[[], dict]] = {
    "field_throughput": field_throughput,
    "collision_rate": collision_rate,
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
