"""``magtwin rehearse --experiment`` for the experiments beyond the paper (``[experiment] kind``): following a
tumbling NV (``track``), turning the field with the wrist roll and running it on the simulated arm with the
Hall sensor reading every step (``sweep``), and a multi-site session (``session``). Each writes into the
rehearsal folder what its own command writes, and returns the same summary."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from bridge.runs.log import read_records
from magtwin.jobs import JobResult
from magtwin.jobs.bridge import run
from magtwin.jobs.sweep import sweep
from magtwin.workflows.session import session_job
from magtwin.workflows.track_bench import TrackBench, track_job
from twin.bench.config import load_tool
from twin.bench.setup import Setup
from twin.core.assets import asset
from twin.core.rotations import angle_between


def beyond_job(exp, out) -> JobResult:
    kind = exp.experiment.kind
    return {"track": _track, "sweep": _sweep, "session": _session}[kind](exp, Path(out))


def _track(exp, out: Path) -> JobResult:
    t = exp.track
    bench = TrackBench(exp.experiment.scene, math.radians(math.radians(t.diffusion_deg2_per_s)), t.duration_s,
                       t.odmr_s, t.odmr_noise_MHz * 1e6, tuple(f * 1e-3 for f in t.field_mT), exp.experiment.seed,
                       tuple(t.axis_deg), exp.robot.connection, exp.robot.client)
    return track_job(bench, out)


def _session(exp, out: Path) -> JobResult:
    return session_job(exp.session.file or asset("sessions", "confocal_5_sites.toml"), out)


def _sweep(exp, out: Path) -> JobResult:
    """The sweep designed and planned (out/sweep), then run through the bridge (out/run): the Hall sensor's
    reading at every step against the step's target field."""
    s = exp.sweep
    setup = Setup(scene=exp.experiment.scene, tool=load_tool(exp.tool.file or None))
    designed = sweep(setup, field_T=s.field_mT * 1e-3, plane=s.plane, range_deg=tuple(s.range_deg),
                     step_deg=s.step_deg, out=out / "sweep")
    ran = run(setup, out / "sweep" / "plan.json", robot=exp.robot.connection, client=exp.robot.client,
              hall=exp.hall.connection, out=out / "run")
    records = [r for r in read_records(Path(ran.summary["log"])) if r.get("type") == "waypoint"]
    measured = _measured(records)
    summary = designed.summary | {"run": ran.summary | measured}
    line = f"{designed.line}\n  on the simulated arm: {ran.summary['completed']} of {ran.summary['total']} steps"
    if records:
        line += (f", Hall reading within {measured['measured_max_angle_error_deg']:.2f} deg and "
                 f"{measured['measured_max_amplitude_error_mT']:.3f} mT of the targets")
    return JobResult(summary, line, out, exit_code=ran.exit_code)


def _measured(records) -> dict:
    """The Hall readings against the targets the plan carried (deg, mT)."""
    if not records:
        return {"measured_max_angle_error_deg": None, "measured_max_amplitude_error_mT": None}
    meas = np.array([r["B_meas_mT"] for r in records], float)
    target = np.array([r["target"]["B_target_mT"] for r in records], float)
    return {"measured_max_angle_error_deg": float(np.degrees(np.max(angle_between(meas, target)))),
            "measured_max_amplitude_error_mT": float(np.max(np.abs(np.linalg.norm(meas, axis=1)
                                                                  - np.linalg.norm(target, axis=1))))}
