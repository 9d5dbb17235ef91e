"""The odmr and nv commands, run as a user runs them."""
import json
import subprocess
import sys

import numpy as np
import pytest

from calibration.nv.spin import lines_for_lab_fields
from twin.field.targets import direction

pytestmark = pytest.mark.slow  # every test runs the command line in a subprocess


def run(*args):
    return subprocess.run([sys.executable, "-m", "magtwin", *map(str, args)], capture_output=True, text=True, timeout=300)


def test_odmr_simulate_then_fit(tmp_path):
    out = tmp_path / "spectrum.csv"
    p = run("odmr", "simulate", "--B-nv-mT", 2.5, 0, 4.33, "--out", out, "--seed", 2)
    assert p.returncode == 0, p.stderr
    assert out.read_text().splitlines()[0] == "freq_MHz,signal"
    fit = json.loads(run("odmr", "fit", out, "--json").stdout)
    assert abs(fit["nu1_MHz"] - 2751.23) < 0.3 and abs(fit["nu2_MHz"] - 2993.91) < 0.3
    assert abs(fit["B_mT"] - 5.0) < 0.02 and abs(fit["theta_deg"] - 30) < 0.5


def _points(path, B_mT, nu_MHz, header="bx_mT,by_mT,bz_mT,nu1_MHz,nu2_MHz"):
    rows = [header] + [",".join(f"{x:.6f}" for x in (*b, *n)) for b, n in zip(B_mT, nu_MHz)]
    path.write_text("\n".join(rows) + "\n")


def test_nv_fit_cli_keys_and_accuracy(tmp_path):
    n = direction(np.radians(40), np.radians(-60))
    B = direction(np.radians(20), np.radians(10 + 5 * np.arange(6))) * np.linspace(4e-3, 7e-3, 6)[:, None]
    nu = lines_for_lab_fields(B, n)
    _points(tmp_path / "p.csv", B * 1e3, nu / 1e6)
    p = run("nv", "fit", tmp_path / "p.csv", "--json")
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout)
    assert {"alpha_y_deg", "alpha_z_deg", "sigma_alpha_y_deg", "sigma_alpha_z_deg", "B_mT"} <= set(out)
    assert abs(out["alpha_y_deg"] - 40) < 0.05 and abs(out["alpha_z_deg"] + 60) < 0.05
    _points(tmp_path / "swapped.csv", B * 1e3, nu[:, ::-1] / 1e6)  # the order of two lines carries no meaning
    swapped = run("nv", "fit", tmp_path / "swapped.csv", "--json")
    assert swapped.returncode == 0, swapped.stderr
    assert json.loads(swapped.stdout)["alpha_y_deg"] == pytest.approx(out["alpha_y_deg"], abs=1e-9)


def test_nv_fit_bad_data(tmp_path):
    B = direction(np.radians(20), np.radians(10 + 5 * np.arange(6))) * 5e-3
    nu = lines_for_lab_fields(B, direction(0.3, 0.4))
    _points(tmp_path / "tesla.csv", B, nu / 1e6)  # field written in T under the mT header
    _points(tmp_path / "missing.csv", B * 1e3, nu / 1e6, header="bx_mT,by_mT,bz_mT,nu1_MHz,nu2")
    _points(tmp_path / "few.csv", B[:2] * 1e3, nu[:2] / 1e6)
    (tmp_path / "nan.csv").write_text("bx_mT,by_mT,bz_mT,nu1_MHz,nu2_MHz\n1,2,nan,2800,2900\n1,2,3,2800,2900\n1,0,3,2800,2950\n")
    for name, says in (("tesla.csv", "look like tesla"), ("missing.csv", "missing column(s) nu2_MHz"),
                       ("few.csv", "at least 3"), ("nan.csv", "not a finite number")):
        p = run("nv", "fit", tmp_path / name)
        assert p.returncode == 2, (name, p.stdout, p.stderr)
        assert says in p.stderr and len(p.stderr.strip().splitlines()) == 1, (name, p.stderr)


def test_an_odmr_fit_of_pure_noise_is_refused(tmp_path):
    rng = np.random.default_rng(3)
    f = np.arange(2600, 3150, 0.5)
    noise = tmp_path / "noise.csv"
    noise.write_text("freq_MHz,signal\n" + "".join(f"{x},{1 + 0.01 * rng.normal():.6f}\n" for x in f))
    p = run("odmr", "fit", noise, "--json")
    assert p.returncode == 2 and "no resonance stands out of the noise" in p.stderr, p.stderr
    assert p.stdout == ""


def test_odmr_and_nv_refuse_nonsense_constants(tmp_path):
    out = tmp_path / "s.csv"
    for args, says in ((["--D-GHz", "0"], "--D-GHz"), (["--freq-MHz", "3000", "2000", "1"], "START < STOP"),
                       (["--freq-MHz", "2000", "3000", "1e-7"], "points")):
        p = run("odmr", "simulate", "--B-nv-mT", 1, 1, 1, "--out", out, *args)
        assert p.returncode == 2 and says in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert not out.exists()
