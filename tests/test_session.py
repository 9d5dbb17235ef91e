"""Multi-site sessions: the file is validated, the visiting order is optimal, the confidence rule is the 2-D
Gaussian's, and a session of two sites finds both axes, aligns the field and resumes after a stop."""
import itertools
import json
import math
import shutil
import subprocess
import sys

import numpy as np
import pytest

from magtwin.workflows.session import CONE_TARGET_RAD, REQUIREMENT_RAD, hidden_axes, load_session
from twin.core.errors import ConfigError
from twin.planning.tour import best_order
from twin.planning.tour import tour_seconds as order_motion_s

pytestmark = pytest.mark.slow  # subprocesses, emulators or the rehearsal: not in the quick loop

MAGTWIN = [shutil.which("magtwin")] if shutil.which("magtwin") else [sys.executable, "-m", "magtwin"]
TWO_SITES = """[session]
scene = "free"
field_mT = 5.0
seed = 1

[[site]]
name = "near"
sensor_mm = [380.0, 80.0, 100.0]

[[site]]
name = "far"
sensor_mm = [370.0, 70.0, 100.0]
"""


def test_best_order_is_the_shortest():
    rng = np.random.default_rng(0)
    pts = rng.uniform(size=(6, 2))
    cost = np.linalg.norm(pts[:, None] - pts[None], axis=2)
    start = np.linalg.norm(pts - [0.5, 0.5], axis=1)
    order = best_order(cost, start)
    best = min(order_motion_s(list(p), cost, start) for p in itertools.permutations(range(6)))
    assert order_motion_s(order, cost, start) == pytest.approx(best)


def test_many_sites_on_a_line_are_visited_end_to_end():
    x = np.random.default_rng(1).permutation(np.linspace(0, 1, 12))
    cost = np.abs(x[:, None] - x[None])
    order = best_order(cost, np.abs(x - 0.0))  # starting next to the lowest
    assert np.all(np.diff(x[order]) > 0)


def test_confidence_rule_is_the_2d_gaussians():
    """A 2-D Gaussian error of radial RMS CONE_TARGET stays within 1 deg 99 % of the time."""
    e = np.random.default_rng(2).normal(0, CONE_TARGET_RAD / math.sqrt(2), (200_000, 2))
    assert np.mean(np.linalg.norm(e, axis=1) <= REQUIREMENT_RAD) == pytest.approx(0.99, abs=0.002)


def test_hidden_axes_are_seeded_unit_vectors():
    a = hidden_axes(5, 3)
    assert np.allclose(np.linalg.norm(a, axis=1), 1) and np.array_equal(a, hidden_axes(5, 3))
    assert not np.array_equal(a, hidden_axes(5, 4))


@pytest.mark.parametrize("text, words", [
    ("[session]\nscene = 'free'\n", "site"),
    (TWO_SITES.replace('name = "far"', 'name = "near"'), "unique"),
    (TWO_SITES.replace("370.0", "nan"), "finite"),
    (TWO_SITES + "\n[extra]\nx = 1\n", "extra"),
    (TWO_SITES.replace('name = "far"', 'name = "../far"'), "pattern"),
])
def test_bad_session_files_are_refused(tmp_path, text, words):
    path = tmp_path / "s.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=words):
        load_session(path)


def _session(path, out, *extra):
    return subprocess.run([*MAGTWIN, "session", str(path), "--out", str(out), "--json", *extra], capture_output=True,
                          text=True, timeout=900)


def test_two_sites_found_aligned_and_resumed(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(TWO_SITES)
    out = tmp_path / "run"
    r = _session(path, out)
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert {x["name"] for x in s["sites"]} == {"near", "far"} and len(s["order"]) == 2
    for site in s["sites"]:
        assert site["axis_error_deg"] <= 1.0 and site["field_angle_deg"] <= 1.0
        assert site["sigma_cone_deg"] <= math.degrees(CONE_TARGET_RAD)
    assert s["motion_s"] <= s["listed_order_motion_s"] + 1e-9
    log = out / "session.jsonl"
    lines = log.read_text().splitlines()
    log.write_text("\n".join(lines[:2]) + "\n")  # stopped after the first site
    (out / "session.json").unlink()
    r = _session(path, out, "--resume")
    assert r.returncode == 0, r.stderr
    again = json.loads(r.stdout)
    assert again["resumed_sites"] == 1 and again["order"] == s["order"]
    assert again["sites"][0] == s["sites"][0]  # the logged site is kept as it was
    path.write_text(TWO_SITES.replace("seed = 1", "seed = 2"))
    r = _session(path, out, "--resume")
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1  # another session's log
