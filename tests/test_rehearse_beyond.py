"""``magtwin rehearse --experiment`` for the experiments beyond the paper: the three example files are valid, and
each kind runs its experiment end to end on the simulated bench (short versions: the full ones are benchmarks)."""
import json
import shutil
import subprocess
import sys

import pytest

from magtwin.workflows.experiment import load_experiment
from twin.core.assets import asset
from twin.core.errors import ConfigError

pytestmark = pytest.mark.slow  # subprocesses, emulators or the rehearsal: not in the quick loop

MAGTWIN = [shutil.which("magtwin")] if shutil.which("magtwin") else [sys.executable, "-m", "magtwin"]


def _rehearse(experiment, out):
    p = subprocess.run([*MAGTWIN, "rehearse", "--experiment", str(experiment), "--out", str(out), "--json"],
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    return json.loads(p.stdout)


@pytest.mark.parametrize("name, kind", [("sweep", "sweep"), ("track", "track"), ("session", "session"),
                                        ("default", "paper")])
def test_the_example_experiments_are_valid(name, kind):
    exp = load_experiment(asset("experiments", f"{name}.toml"))
    assert exp.experiment.kind == kind
    if kind == "sweep":
        assert exp.tool.file.endswith("transverse_bar.toml")
    if kind == "session":
        assert exp.session.file.endswith("confocal_5_sites.toml")


def test_the_sweep_rehearsal_turns_the_field_on_the_simulated_arm(tmp_path):
    s = _rehearse(asset("experiments", "sweep.toml"), tmp_path / "r")
    assert s["n_segments"] == 1 and s["n_reached"] == s["n_steps"] == 28
    run = s["run"]
    assert run["completed"] == run["total"] == 28
    # the Hall reading: 0.1 mT noise averaged, 0.13 mT steps, at 5 mT
    assert run["measured_max_angle_error_deg"] < 3.0 and run["measured_max_amplitude_error_mT"] < 0.3
    assert (tmp_path / "r" / "sweep" / "sweep.png").is_file() and (tmp_path / "r" / "run" / "run.jsonl").is_file()


def test_the_track_and_session_kinds_run_their_experiments(tmp_path):
    session = tmp_path / "one_site.toml"
    session.write_text('[session]\nscene = "free"\nfield_mT = 5.0\nseed = 1\n\n[[site]]\nname = "only"\n'
                       'sensor_mm = [380.0, 80.0, 100.0]\n')
    exp = tmp_path / "session.toml"
    exp.write_text('[experiment]\nkind = "session"\n\n[session]\nfile = "one_site.toml"\n')
    s = _rehearse(exp, tmp_path / "s")
    assert [site["name"] for site in s["sites"]] == ["only"] and s["sites"][0]["axis_error_deg"] < 1.0
    exp = tmp_path / "track.toml"
    exp.write_text('[experiment]\nkind = "track"\nscene = "free"\nseed = 3\n\n[track]\nduration_s = 12.0\n')
    t = _rehearse(exp, tmp_path / "t")
    assert {"mean_angle_deg", "p95_angle_deg", "hold_mean_angle_deg", "refit_mean_angle_deg",
            "cone_coverage_2sigma"} <= set(t)


def test_a_missing_file_of_an_experiment_is_refused_by_key(tmp_path):
    exp = tmp_path / "e.toml"
    exp.write_text('[experiment]\nkind = "session"\n\n[session]\nfile = "nowhere.toml"\n')
    with pytest.raises(ConfigError, match="session.file: nowhere.toml does not exist"):
        load_experiment(exp)


def test_the_paper_rehearsal_runs_with_a_transverse_bar(tmp_path):
    """The paper's whole experiment with the bar: the calibration arc from across the field, the octant by field
    design, the NV and the final field, every pose with its roll set by the moment."""
    exp = tmp_path / "bar.toml"
    exp.write_text(f'[experiment]\nscene = "free"\n\n[tool]\nfile = "{asset("tools", "transverse_bar.toml")}"\n'
                   '\n[targets]\nstep_deg = 45.0\n')  # the octant's corners and middles: the short version
    s = _rehearse(exp, tmp_path / "r")
    c = s["calibration"]
    assert abs(c["rotation_offset_deg"][1] - c["rotation_true_deg"][1]) < 0.5  # the paper's 15 deg and the mount's
    assert s["scan"]["coverage"]["auto"] == 1.0 and s["scan"]["angle_error_deg_mean"] < 1.5
    assert s["final"]["ok"] and s["final"]["angle_to_nv_axis_deg"] < 2.0
