"""An installed wheel finds its assets (not only a checkout does)."""
import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from twin.core import native

pytestmark = pytest.mark.slow  # subprocesses, emulators or the rehearsal: not in the quick loop

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def wheel(tmp_path_factory):
    pytest.importorskip("hatchling")
    out = tmp_path_factory.mktemp("dist")
    subprocess.run([sys.executable, "-m", "hatchling", "build", "-t", "wheel", "-d", str(out)], cwd=ROOT,
                   check=True, capture_output=True, timeout=300)
    (whl,) = out.glob("magtwin-*.whl")
    return whl


def test_wheel_carries_the_assets(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    for required in ("twin/assets/mjcf/ned2.xml", "twin/assets/mjcf/magnet_tool.xml", "twin/assets/scenes/free.xml",
                     "twin/assets/tools/default.toml", "magtwin/cli/__init__.py", "bridge/__init__.py",
                     "calibration/__init__.py", "twin/assets/parts/post_holder_50.step",
                     "twin/assets/scenes/confocal.toml", "twin/assets/scenes/confocal/stage.stl",
                     "twin/field/native/magnet_field.c", "twin/kinematics/native/magnet_ik.c"):
        assert required in names
    ours = ("twin/assets/scenes/", "twin/assets/parts/")  # the scene files' parts, made by tools/ here
    assert not any(n.endswith((".stl", ".STL", ".dae")) and not n.startswith(ours) for n in names)  # no Niryo mesh


def test_installed_wheel_runs_away_from_the_checkout(wheel, tmp_path):
    site = tmp_path / "site"
    zipfile.ZipFile(wheel).extractall(site)
    env = {**os.environ, "PYTHONPATH": str(site)}
    p = subprocess.run([sys.executable, "-m", "magtwin", "info", "--json"], cwd=tmp_path, env=env,
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    info = json.loads(p.stdout)
    assert info["tool"]["mass_kg"] > 0
    if native.compiler():  # the native parts build from the wheel's own sources
        assert info["ik_engine"] == "native" and info["field_engine"] == "plugin"
    where = subprocess.run([sys.executable, "-c", "import twin.core.assets as a; print(a.assets_dir())"], cwd=tmp_path,
                           env=env, capture_output=True, text=True, timeout=60).stdout.strip()
    assert Path(where) == site / "twin" / "assets"
