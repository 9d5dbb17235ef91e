"""Every script in examples/ and every ```python block of the README and the tutorials runs as written, each in
an empty folder of its own (a block whose first line is ``# needs a real Ned2`` is skipped: no hardware here); the
README is a front door (at most 12 kB, the quick start near the top)."""
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = sorted((ROOT / "examples").glob("*.py"))
HARDWARE = "# needs a real Ned2"


DOCUMENTS = [ROOT / "README.md", *sorted((ROOT / "docs" / "tutorials").glob("*.md"))]


def _blocks(path: Path) -> list[str]:
    return re.findall(r"^```python\n(.*?)^```", path.read_text(), flags=re.S | re.M)


def _readme_blocks() -> list[str]:
    return _blocks(ROOT / "README.md")


BLOCKS = [(path, i) for path in DOCUMENTS for i in range(len(_blocks(path)))]


def _run(args, cwd: Path, home: Path) -> subprocess.CompletedProcess:
    """Run with $MAGTWIN_HOME and the temp folder beside ``cwd``, and check that nothing was written to the
    temp folder the rest of the suite uses (an example run without an output folder writes into its own temp)."""
    outside = Path(tempfile.gettempdir())
    before = set(outside.iterdir())
    temp = cwd.parent / "temp"
    temp.mkdir(exist_ok=True)
    env = {**os.environ, "MAGTWIN_HOME": str(home), "TMPDIR": str(temp)}
    done = subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True, timeout=600)
    assert set(outside.iterdir()) == before, f"written outside the test's folder: {set(outside.iterdir()) - before}"
    left = [p.name for p in temp.iterdir() if p.name.startswith("magtwin-")]
    assert not left, f"left behind in the temp folder: {left}"  # an example's own temporary folder goes with it
    return done


def test_there_are_examples_and_a_readme_that_is_a_front_door():
    assert len(EXAMPLES) >= 4
    readme = (ROOT / "README.md").read_text()
    assert len(readme.encode()) <= 12_000
    assert "## Quick start" in readme.splitlines()[:40]
    assert "VectorMagnet" in _readme_blocks()[0]


@pytest.mark.slow
@pytest.mark.parametrize("script", EXAMPLES, ids=[p.name for p in EXAMPLES])
def test_example_runs(script, tmp_path):
    if "qcodes" in script.name:
        pytest.importorskip("qcodes")
    if "emulator" in script.name:
        pytest.importorskip("pyniryo")
    (tmp_path / "work").mkdir()
    out = _run([sys.executable, str(script)], tmp_path / "work", tmp_path / "home")
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip()


@pytest.mark.slow
@pytest.mark.parametrize("path, index", BLOCKS, ids=[f"{p.stem}-{i}" for p, i in BLOCKS])
def test_documented_python_block_runs(path, index, tmp_path):
    block = _blocks(path)[index]
    if block.startswith(HARDWARE):
        pytest.skip("needs a real Ned2")
    (tmp_path / "work").mkdir()
    script = tmp_path / "block.py"
    script.write_text(block)
    out = _run([sys.executable, str(script)], tmp_path / "work", tmp_path / "home")
    assert out.returncode == 0, f"{path.name} block {index}:\n{block}\n{out.stderr[-2000:]}"


LONG_COMMANDS = [
    ["design", "--sphere", "octant", "--step-deg", "45", "--field-mT", "5", "--out", "design"],
    ["scan", "--step-deg", "45", "--out", "scan"],
    ["track", "--scene", "free", "--diffusion-deg2-per-s", "0.1", "--duration-s", "6", "--out", "track"],
    ["calibrate", "plan", "--out", "calibration_plan.json"],
    ["place", "--region", "100", "250", "-50", "50", "--step-deg", "45", "--grid-mm", "150", "--workers", "1",
     "--fields-mT", "10", "--out", "place"],
]


def _listing(folder: Path) -> set:
    return {(str(p.relative_to(folder)), p.stat().st_mtime_ns) for p in folder.rglob("*")} if folder.is_dir() else set()


@pytest.mark.slow
def test_the_long_commands_write_only_where_they_are_told(tmp_path):
    """With $HOME, $MAGTWIN_HOME, the XDG folders and the temp folder pointed into the test's folder, the long
    commands (their caches, logs and libraries' droppings included) leave the suite's home and temp untouched."""
    watched = [Path(tempfile.gettempdir()), Path(os.environ["HOME"])]
    before = [_listing(folder) for folder in watched]
    work, home = tmp_path / "work", tmp_path / "home"
    work.mkdir()
    env = {**os.environ, "MAGTWIN_HOME": str(tmp_path / "magtwin_home"), "TMPDIR": str(tmp_path / "temp"),
           "HOME": str(home), "XDG_CONFIG_HOME": str(home / ".config"), "XDG_CACHE_HOME": str(home / ".cache"),
           "XDG_DATA_HOME": str(home / ".local" / "share"), "XDG_STATE_HOME": str(home / ".local" / "state")}
    (tmp_path / "temp").mkdir()
    for command in LONG_COMMANDS:
        done = subprocess.run([sys.executable, "-m", "magtwin", *command, "--quiet"], cwd=work, env=env,
                              capture_output=True, text=True, timeout=600)
        assert done.returncode == 0, (command, done.stderr[-1000:])
    for folder, listing in zip(watched, before):
        assert _listing(folder) == listing, f"{folder}: {sorted(_listing(folder) ^ listing)[:5]}"
    assert {p.name for p in work.iterdir()} == {"design", "scan", "track", "calibration_plan.json", "place"}
