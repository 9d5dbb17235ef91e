"""tools/bench.py's entries run (on tiny sizes: the figures themselves are the benchmark's, not the tests'), so
a move or a rename inside the project cannot leave a benchmark broken until someone needs its numbers."""
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow  # the planners and the mink baseline, a minute in all: not in the quick loop

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
import bench  # noqa: E402


def test_plan_time_runs_and_reports_the_keys_other_checks_read():
    out = bench.plan_time(n=12, timeout_s=0.3)
    for planner in ("default", "default_warm", "RRTConnect", "LBKPIECE1"):
        assert 0 <= out[planner]["success_rate"] <= 1 and out[planner]["median_ms"] > 0
    assert "median_ms_when_the_straight_line_collides" in out["default"] and out["roadmap_build_s"] > 0


def test_ik_success_compares_the_kernel_with_the_numpy_path():
    out = bench.ik_success(n=20, n_batch=200)
    assert out["success_rate"] == 1.0
    assert out["numpy_path"]["median_ms"] > 0 and out["median_ms"] > 0
    assert out["engine"] in ("native", "python")
