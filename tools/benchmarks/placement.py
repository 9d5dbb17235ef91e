"""The setup search: setups per second on one and two worker processes."""
from __future__ import annotations

import os
import time


def _place_tasks(n: int):
    """n setups of the confocal screen (5 mT octant, 15-degree grid, default catalogue) whose base stands free of
    the scene (a refused setup costs nothing), spread over the lattice."""
    from magtwin.jobs.place import place_spec
    from twin.bench.setup import Setup
    from twin.model.twin import Twin
    from twin.placement.catalogue import default_catalogue
    from twin.placement.score import base_overlap
    from twin.placement.search import screen_tasks

    spec = place_spec(Setup(scene="confocal"), default_catalogue(), step_deg=7.5)
    tasks, _ = screen_tasks(spec, Twin(spec.setup))
    free = [t for t in tasks if base_overlap(Twin(t.setup)) is None]
    return free[::max(1, len(free) // n)][:n]


def _spin(n: int = 20_000_000) -> float:
    t0 = time.perf_counter()
    total = 0
    for i in range(n):
        total += i
    return time.perf_counter() - t0


def _cpu_ceiling() -> float:
    """The machine's own ratio for two CPU-bound processes against one (what 2 workers can give at best)."""
    import multiprocessing as mp

    alone = _spin()
    with mp.get_context("spawn").Pool(2) as pool:
        t0 = time.perf_counter()
        pool.map(_spin, [20_000_000, 20_000_000])
        both = time.perf_counter() - t0
    return 2 * alone / both


def place_scaling(n: int = 32) -> dict:
    """Setups evaluated per second by ``magtwin place``'s task pool on 1 and 2 local worker processes (the same n
    confocal setups, screened on a 15-degree octant at 5 mT; the results must be identical), and on a local Dask
    cluster of 2 worker processes."""
    from twin.placement.score import evaluate_setup
    from twin.placement.task_pool import map_tasks

    tasks = _place_tasks(n)
    rates, results = {}, {}
    for workers in (1, 2):
        # one worker is one core: this process as a worker (the field plugin's batches then use one thread)
        os.environ["MAGTWIN_IN_WORKER"] = "1" if workers == 1 else ""
        t0 = time.perf_counter()
        results[workers] = map_tasks(evaluate_setup, tasks, workers=workers)
        rates[workers] = len(tasks) / (time.perf_counter() - t0)
    os.environ.pop("MAGTWIN_IN_WORKER")
    same = [(r.coverage, r.clearance_mm) for r in results[1]] == [(r.coverage, r.clearance_mm) for r in results[2]]
    out = {"n_setups": len(tasks), "setups_per_s_1": rates[1], "setups_per_s_2": rates[2],
           "ratio": rates[2] / rates[1], "identical": same, "machine_ratio_2_processes": _cpu_ceiling()}
    try:
        from distributed import LocalCluster
    except ImportError:
        return out
    with LocalCluster(n_workers=2, threads_per_worker=1, host="127.0.0.1", dashboard_address=None) as cluster:
        t0 = time.perf_counter()
        dask_results = map_tasks(evaluate_setup, tasks, dask=cluster.scheduler_address)
        out["setups_per_s_dask_2"] = len(tasks) / (time.perf_counter() - t0)
    out["dask_identical"] = [r.coverage for r in dask_results] == [r.coverage for r in results[1]]
    return out
