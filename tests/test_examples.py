"""Every script in examples/ and every ```python block of the README runs as written, each in an empty folder of
its own (a block whose first line is ``# needs a real Ned2`` is skipped: no hardware here)."""
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = sorted((ROOT / "examples").glob("*.py"))
HARDWARE = "# needs a real Ned2"


def _readme_blocks() -> list[str]:
    return re.findall(r"^```python\n(.*?)^```", (ROOT / "README.md").read_text(), flags=re.S | re.M)


def _run(args, cwd: Path, home: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "MAGTWIN_HOME": str(home)}
    return subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True, timeout=600)


def test_there_are_examples_and_a_python_first_readme():
    assert len(EXAMPLES) >= 4
    readme = (ROOT / "README.md").read_text()
    first_python = readme.index("```python")
    assert first_python < readme.index("## Commands") and first_python < readme.index("## Tutorial")
    assert "VectorMagnet" in _readme_blocks()[0]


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


@pytest.mark.parametrize("index", range(len(_readme_blocks())))
def test_readme_python_block_runs(index, tmp_path):
    block = _readme_blocks()[index]
    if block.startswith(HARDWARE):
        pytest.skip("needs a real Ned2")
    (tmp_path / "work").mkdir()
    script = tmp_path / "block.py"
    script.write_text(block)
    out = _run([sys.executable, str(script)], tmp_path / "work", tmp_path / "home")
    assert out.returncode == 0, f"README block {index}:\n{block}\n{out.stderr[-2000:]}"
