"""The main job: magtwin rehearse, from the command line, and what it writes."""
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from PIL import Image

# one worker for the module: its rehearsal fixture is built once, not once per worker
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("test_rehearse")]


ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def rehearsal(tmp_path_factory):
    """The main job as the README's quick start runs it, in a fresh $MAGTWIN_HOME (its planner's roadmap learns
    from every query it answers: a fresh one makes the run the one tools/make_figures.py measured)."""
    out = tmp_path_factory.mktemp("rehearsal")
    env = {**os.environ, "MAGTWIN_HOME": str(tmp_path_factory.mktemp("fresh_home"))}
    p = subprocess.run([sys.executable, "-m", "magtwin", "rehearse", "--out", str(out)], capture_output=True,
                       text=True, timeout=900, env=env)
    assert p.returncode == 0, p.stderr
    return out, json.loads((out / "summary.json").read_text()), p


def test_the_numbers_the_readme_and_the_docs_quote_are_a_fresh_run_s(rehearsal):
    """docs/figures/rehearsal.json (tools/make_figures.py, from a real run) is what a fresh rehearsal measures,
    and the README's and the tutorial's numbers are that file's: when a change moves them, rerun the script."""
    import importlib.util

    from magtwin.workflows.report import headline, headline_markdown

    _, s, _ = rehearsal
    record = json.loads((ROOT / "docs" / "figures" / "rehearsal.json").read_text())
    assert headline(s) == record["headline"], "rerun python tools/make_figures.py"
    spec = importlib.util.spec_from_file_location("make_figures", ROOT / "tools" / "make_figures.py")
    figures = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(figures)
    assert figures.readme_block(record) in (ROOT / "README.md").read_text()
    assert (ROOT / "docs" / "figures" / "rehearsal.md").read_text() == headline_markdown(record["headline"])


def test_summary_shows_every_stage(rehearsal):
    _, s, p = rehearsal
    c = s["calibration"]
    assert c["bench"] == "real"  # every documented error source drawn (docs/budget.md section 2)
    assert abs(c["rotation_offset_deg"][1] - c["rotation_true_deg"][1]) < 3 * c["rotation_sigma_deg"][1] + 0.1
    assert abs(c["rotation_true_deg"][1] - 15) < 4  # the paper's 15 deg offset plus the mount's own error
    assert abs(c["moment_tilt_deg"] - c["moment_tilt_true_deg"]) < 0.3  # what turns with the magnet, fitted too
    assert "moment_tilt_y_rad" in c["identified"] and "joint_zero_1_rad" in c["degenerate"]
    assert c["residual_rms_after_mT"] < 0.2 * c["residual_rms_before_mT"]
    sc = s["scan"]
    assert sc["coverage"]["auto"] > sc["coverage"]["axis"]  # design recovers poses the axis cannot reach
    assert sc["run_stopped"] is None and sc["n_run"] >= 0.5 * sc["n_targets"]
    # the error budget for this bench's own sources explains the measured mean (docs/budget.md section 5)
    e = sc["expected_accuracy"]["this_bench"]
    assert e["bench_mean_deg_p05"] - 0.15 <= sc["angle_error_deg_mean"] <= e["bench_mean_deg_p95"] + 0.15
    # the default bench is a real one: its own sources are the documented ones
    assert sc["expected_accuracy"]["real_bench"]["mean_deg"] == pytest.approx(e["mean_deg"])
    nv = s["nv"]
    assert nv["adaptive"]["reached_1deg"] and nv["adaptive"]["error_deg"] < 3
    f = s["final"]
    assert f["ok"] and f["angle_to_nv_axis_deg"] < 1 and f["magnitude_error_mT"] < 0.1
    assert f["open_loop"]["angle_to_nv_axis_deg"] < 1 and "rounds" in f["finish"]
    assert "1/4 calibration run" in p.stderr and "4/4 final pose" in p.stderr  # progress per stage


def test_the_ideal_bench_is_an_option():
    from magtwin.workflows.experiment import load_experiment

    exp = load_experiment(bench="ideal")
    assert exp.bench.kind == "ideal" and load_experiment().bench.kind == "real"


def test_a_bench_source_the_budget_does_not_know_is_refused(tmp_path):
    bad = tmp_path / "exp.toml"
    bad.write_text("[bench]\nsources = { magnetisation_drift = 2.0 }\n")
    p = subprocess.run([sys.executable, "-m", "magtwin", "rehearse", "--experiment", str(bad), "--out",
                        str(tmp_path / "out")], capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and "magnetisation_drift" in p.stderr and "Traceback" not in p.stderr


def test_outputs_plans_logs_and_valid_images(rehearsal):
    out, s, _ = rehearsal
    for name in ("plan_calibration.json", "plan_scan.json", "plan_final.json", "cal.toml", "report.md",
                 "rehearsal.rrd"):
        assert (out / name).is_file(), name
    for run in ("run_calibration", "run_scan", "run_final"):
        assert (out / run / "run.jsonl").stat().st_size > 0
    for png in s["figures"]:
        img = Image.open(out / png)
        img.verify()
        assert img.size[0] > 200 and img.size[1] > 200


def test_report_numbers_equal_the_summary(rehearsal):
    out, s, _ = rehearsal
    text = (out / "report.md").read_text()
    c, sc, f = s["calibration"], s["scan"], s["final"]
    expected = [f"{c['rotation_offset_deg'][1]:.2f} +- {c['rotation_sigma_deg'][1]:.2f}",
                f"{c['polarization_scale']:.4f}", f"{sc['angle_error_deg_mean']:.2f}", f"{sc['similarity_mean']:.3f}",
                f"{100 * sc['coverage']['auto']:.0f} %", f"{f['angle_to_nv_axis_deg']:.2f}",
                f"{f['magnitude_error_mT']:.3f}", f"{s['nv']['adaptive']['error_deg']:.2f}"]
    for value in expected:
        assert value in text, value
    for png in re.findall(r"\]\(([^)]+\.png)\)", text):
        assert (out / png).is_file()


def test_recording_verifies_and_holds_the_entities(rehearsal):
    out, _, _ = rehearsal
    rerun = shutil.which("rerun") or str(Path(sys.executable).parent / "rerun")
    v = subprocess.run([rerun, "rrd", "verify", str(out / "rehearsal.rrd")], capture_output=True, text=True, timeout=120)
    assert v.returncode == 0, v.stderr
    printed = subprocess.run([rerun, "rrd", "print", str(out / "rehearsal.rrd")], capture_output=True, text=True,
                             timeout=120).stdout
    for entity in ("world/arm_link", "world/hand_link", "world/tool/magnet_tool", "world/scene/objective_0",
                   "world/field/measured", "world/field/predicted", "plots/B/x/measured", "plots/B/z/predicted",
                   "plots/joints/joint_1", "maps/design", "world/sensor"):
        assert entity in printed, entity


def test_rehearse_never_touches_files_it_did_not_write(tmp_path):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "cal.toml").write_text("my calibration")
    (out / "run_real").mkdir()
    (out / "run_real" / "run.jsonl").write_text('{"type": "start"}\n')
    p = subprocess.run([sys.executable, "-m", "magtwin", "rehearse", "--out", str(out)], capture_output=True,
                       text=True, timeout=120)
    assert p.returncode == 2 and "did not write" in p.stderr and len(p.stderr.strip().splitlines()) == 1
    assert (out / "cal.toml").read_text() == "my calibration"
    assert (out / "run_real" / "run.jsonl").read_text() == '{"type": "start"}\n'
    assert sorted(x.name for x in tmp_path.iterdir()) == ["mine"]  # nothing left beside it either


def test_a_failed_rehearsal_leaves_the_folder_as_it_was(rehearsal, tmp_path):
    import shutil

    out, _, _ = rehearsal
    again = tmp_path / "again"
    shutil.copytree(out, again)
    before = sorted(str(x.relative_to(again)) for x in again.rglob("*"))
    bad = tmp_path / "exp.toml"
    bad.write_text("[robot]\nconnection = \"127.0.0.1:1\"\n")  # nothing listens there: fails at the first stage
    p = subprocess.run([sys.executable, "-m", "magtwin", "rehearse", "--experiment", str(bad), "--out", str(again)],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert sorted(str(x.relative_to(again)) for x in again.rglob("*")) == before
    assert sorted(x.name for x in tmp_path.iterdir()) == ["again", "exp.toml"]


@pytest.mark.parametrize("content, says", [
    ("[bench]\nfoo = 1\n", "unknown key 'bench.foo'"),
    ("[targets]\nstep_deg = \"ten\"\n", "targets.step_deg"),
    ("[experiment]\nscene = \"nowhere\"\n", "experiment.scene: unknown scene 'nowhere'"),
    ("[nv]\naxis = [1, 2]\n", "nv.axis"),
    ("[nv]\naxis = [0, 0, 0]\n", "a direction cannot be zero"),
    ("[nv]\naxis = [nan, 0, 1]\n", "finite number"),
    ("[experiment]\nseed = -1\n", "experiment.seed"),
    ("[noise]\nhall_noise_mT = inf\n", "noise.hall_noise_mT: input should be a finite number"),
    ("[noise]\nodmr_counts = 1e300\n", "noise.odmr_counts"),
    ("", "holds no table"),
    ("[targets]\nstep_deg = 1e-6\n", "more than the 20000 magtwin takes"),  # was a kernel kill (memory)
    ("[targets]\nstep_deg = 0.5\n", "an octant grid of 32761 targets"),  # each axis fine, their product not
])
def test_broken_experiment_file(tmp_path, content, says):
    path = tmp_path / "exp.toml"
    path.write_text(content)
    p = subprocess.run([sys.executable, "-m", "magtwin", "rehearse", "--experiment", str(path), "--out",
                        str(tmp_path / "o")], capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and says in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert not (tmp_path / "o").exists()
