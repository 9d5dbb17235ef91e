"""Motion planning and arm time: the planners on random pairs, the octant's and the session's arm time."""
from __future__ import annotations

import math
import os
import time
from pathlib import Path

import numpy as np


def _free_pairs(checker, joint_range, n, seed):
    rng = np.random.default_rng(seed)
    lo, hi = np.asarray(joint_range).T
    configs = []
    while len(configs) < 2 * n:
        q = rng.uniform(lo, hi)
        if checker.is_free(q):
            configs.append(q)
    return list(zip(configs[::2], configs[1::2]))


def _plan_stats(checker, joint_range, pairs, straight, planner, timeout_s) -> dict:
    from twin.planning.paths import first_collision, plan_path

    ms, ok = [], 0
    for a, b in pairs:
        r = plan_path(checker, joint_range, a, b, planner, timeout_s)
        ms.append(r.planning_time_s * 1e3)
        valid = r.ok and first_collision(checker, r.path) is None  # checked again here, outside the timing
        ok += valid and r.planning_time_s <= timeout_s
    ms = np.array(ms)
    hard = ms[~straight]
    return {"planner": planner, "success_rate": ok / len(pairs), "median_ms": float(np.median(ms)),
            "p95_ms": float(np.percentile(ms, 95)),
            "median_ms_when_the_straight_line_collides": float(np.median(hard)) if len(hard) else None,
            "p95_ms_when_the_straight_line_collides": float(np.percentile(hard, 95)) if len(hard) else None,
            "n_when_the_straight_line_collides": int(len(hard)), "max_ms": float(ms.max())}


def plan_time(n: int = 200, timeout_s: float = 1.0) -> dict:
    """200 random pairs of free configurations in the confocal scene, planned by each planner in process, the
    time including dense re-validation. ``default`` is the planner ``magtwin plan`` uses (the scene's roadmap)
    from a cold cache (its build timed apart); ``default_warm`` the same roadmap on 200 new pairs after these
    (what a session that has planned before sees); RRTConnect and LBKPIECE1 on the same pairs are the baseline."""
    import tempfile

    from twin import CollisionChecker, Setup, Twin
    from twin.planning import paths as planning
    from twin.planning.paths import first_collision
    from twin.planning.planners import DEFAULT_PLANNER, SAMPLING_PLANNERS

    twin = Twin(Setup(scene="confocal"))
    checker = CollisionChecker(twin.assembly)
    pairs = _free_pairs(checker, twin.planning_range, n, 7)
    straight = np.array([first_collision(checker, np.stack(p)) is None for p in pairs])
    out = {"n": n, "timeout_s": timeout_s, "straight_line_free": int(straight.sum())}
    with tempfile.TemporaryDirectory() as home:
        old = os.environ.get("MAGTWIN_HOME")
        os.environ["MAGTWIN_HOME"] = home
        planning._ROADMAPS.clear()
        try:
            t0 = time.perf_counter()
            planning.roadmap_for(checker, twin.planning_range)
            out["roadmap_build_s"] = time.perf_counter() - t0
            out["default"] = _plan_stats(checker, twin.planning_range, pairs, straight, DEFAULT_PLANNER, timeout_s)
            more = _free_pairs(checker, twin.planning_range, n, 8)
            more_straight = np.array([first_collision(checker, np.stack(p)) is None for p in more])
            out["default_warm"] = _plan_stats(checker, twin.planning_range, more, more_straight, DEFAULT_PLANNER,
                                              timeout_s)
        finally:
            planning._ROADMAPS.clear()
            if old is None:
                os.environ.pop("MAGTWIN_HOME", None)
            else:
                os.environ["MAGTWIN_HOME"] = old
    for planner in SAMPLING_PLANNERS:
        out[planner] = _plan_stats(checker, twin.planning_range, pairs, straight, planner, timeout_s)
    base, ours = (out[k]["median_ms_when_the_straight_line_collides"] for k in ("RRTConnect", "default"))
    out["default"]["ratio_to_RRTConnect"] = base / ours if base and ours else None
    return out


def motion(step_deg: float = 10.0, field_mT: float = 5.0) -> dict:
    """Arm time of the 10-degree octant at 5 mT (``magtwin design --method auto``'s targets), run on the simulated
    arm: ``rest_to_rest_arm_s`` in the grid's meander (the paper's order) stopping at every via point (the
    bridge's rest-to-rest moves), ``arm_s`` in the least-time order (``plan_sequence(order="tour")``) with each
    segment one time-optimal motion (``Tolerances(motion="smooth")``, ``twin.planning.smoothing``). Both count
    moving and settling, not the measurement's dwell, under the same speed cap; both plans pass the safety
    gate's dense check before they run, and every smooth curve is checked densely again before it is sent.
    ``unfree_samples``: how often the simulated arm, sampled every 25 physics steps, was inside the margin.
    Also ``track_move_median_s`` (``_track_moves``) and the 5-site session's arm time (``_session_arm_time``)."""
    import tempfile

    from bridge.hall import SimHall
    from bridge.links.sim import SimRobot
    from bridge.runs.run import Tolerances, execute_plan
    from twin import Setup, Twin
    from twin.planning.sequence import plan_sequence
    from twin.studies.design_grid import run_design
    from twin.studies.scan import grid

    ay, az = grid(0, 90, step_deg, "alpha_y"), grid(0, 90, step_deg, "alpha_z")
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        for scene in ("free", "confocal"):
            twin = Twin(Setup(scene=scene))
            stops = run_design(twin, field_mT * 1e-3, ay, az, ("axis",), workers=None).stops()
            entry = {}
            for key, order, how in (("rest_to_rest_arm_s", "given", "stops"), ("arm_s", "tour", "smooth")):
                plan = plan_sequence(twin, stops, order=order)
                robot = SimRobot(twin.setup)
                t0 = time.perf_counter()
                execute_plan(plan, twin, robot, SimHall(twin, robot), Path(tmp) / f"{scene}_{order}",
                             tolerances=Tolerances(motion=how))
                entry[key], entry["targets"] = robot.sim_time_s, plan.n_targets
                entry[f"{key}_unfree_samples"] = robot.unfree_samples
                entry[f"{key}_wall_s"] = time.perf_counter() - t0
            entry["ratio"] = entry["arm_s"] / entry["rest_to_rest_arm_s"]
            out[scene] = entry
    out.update(_track_moves())
    out["session"] = _session_arm_time()
    return out


def _session_arm_time() -> dict:
    """The 5-site confocal session (``assets/sessions/confocal_5_sites.toml``): the arm's time over all sites and
    whether every fitted axis is within 1 deg, with the VectorMagnet's smooth motions (``arm_s``) and with its
    rest-to-rest moves (``stops_arm_s``) in the same run."""
    import tempfile

    from bridge.runs.log import RunLog
    from magtwin.workflows.session import load_session, run_session
    from twin.core.assets import asset

    spec = load_session(asset("sessions", "confocal_5_sites.toml"))
    out = {}
    for key, motion in (("arm_s", "smooth"), ("stops_arm_s", "stops")):
        with tempfile.TemporaryDirectory() as tmp:
            log = RunLog(Path(tmp) / "session.jsonl")
            try:
                s = run_session(spec, Path(tmp), [], log, motion=motion)
            finally:
                log.close()
        out[key] = s["arm_s_total"]
        out[f"{key}_all_axes_within_1deg"] = s["all_axes_within_1deg"]
    out["ratio"] = out["arm_s"] / out["stops_arm_s"]
    return out


def _track_moves(duration_s: float = 600.0) -> dict:
    """``motion.track_move_median_s``: over the moves of the bench's ``track`` run (confocal, D = 0.1 deg^2/s,
    seed 0) whose field turns by at most 5 deg at unchanged |B|, the median time from the command to the
    settled arm (sag correction included); beside it the same run with rest-to-rest moves and no sag
    feed-forward (``VectorMagnet(motion="stops")``), the baseline."""
    import tempfile

    from magtwin.jobs.rehearse import track as track_job
    from magtwin.workflows.track_bench import TrackBench

    out = {}
    for key, motion in (("track_move_median_s", "smooth"), ("track_move_median_s_stops", "stops")):
        bench = TrackBench("confocal", math.radians(math.radians(0.1)), duration_s, motion=motion)
        with tempfile.TemporaryDirectory() as tmp:
            s = track_job(bench, Path(tmp) / "track").summary
        out[key] = s["move_s_median_small_turns"]
        out[f"{key}_n_moves"] = s["n_small_turns"]
        out[f"{key}_track_mean_angle_deg"] = s["mean_angle_deg"]
        out[f"{key}_improvement_over_hold"] = s["improvement_over_hold"]
    return out
