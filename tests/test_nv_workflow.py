"""The seed paper's Fig. 4 workflow in simulation, and the adaptive choice of poses."""
import numpy as np
import pytest

from calibration.nv.workflow import NVExperiment, run_adaptive
from twin import Setup, Twin
from twin.design import FieldDesigner
from twin.field.targets import direction
from twin.studies.scan import grid, run_scan


@pytest.fixture(scope="module")
def confocal():
    t = Twin(Setup(scene="confocal"))
    return t, FieldDesigner(t)


def _trajectory(fd, step_deg, count):
    qs, q = [], None
    for az in 20 + step_deg * np.arange(count):
        d = fd.auto(5e-3 * direction(np.radians(20), np.radians(az)), q)
        if d.ok:
            qs.append(d.q)
            q = d.q
    return qs


def test_trajectories_report_honest_uncertainty(confocal):
    t, fd = confocal
    rng = np.random.default_rng(4)
    q1 = _trajectory(fd, 5, 6)
    assert len(q1) == 6
    misses = 0
    for k in range(5):
        n = rng.normal(size=3)
        exp = NVExperiment(t, n, seed=k)
        fit = exp.fit([exp.measure(q) for q in q1])
        misses += exp.error(fit) > 3 * fit.sigma_cone
    assert misses <= 1


def test_adaptive_poses_reach_one_degree(confocal):
    t, fd = confocal
    scan = run_scan(t, field_T=5e-3, alpha_y=grid(0, 90, 15, "alpha_y"), alpha_z=grid(0, 90, 15, "alpha_z"))
    candidates = [p.q for p in scan.points if p.reachable]
    start = _trajectory(fd, 5, 3)
    for seed, n in enumerate(([0.4, -0.3, 0.87], [0.9, 0.1, -0.4])):
        exp = NVExperiment(t, n, seed=seed)
        meas, fits = run_adaptive(exp, candidates, start)
        assert fits[-1].sigma_cone <= np.radians(1.0)
        assert np.degrees(exp.error(fits[-1])) <= 3.0
        assert len(meas) <= 20
