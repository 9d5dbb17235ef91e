"""The documentation site builds with every warning an error, from a clean tree: the command reference and an
API page per wing and package come out of the build itself."""
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
WINGS = ["core", "bench", "field", "model", "kinematics", "planning", "design", "studies", "placement"]


@pytest.mark.slow
def test_the_site_builds_with_warnings_as_errors(tmp_path):
    pytest.importorskip("sphinx")
    p = subprocess.run([sys.executable, str(ROOT / "tools" / "build_docs.py"), str(tmp_path / "site")],
                       capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert p.returncode == 0, (p.stdout + p.stderr)[-3000:]
    site = tmp_path / "site"
    assert (site / "index.html").is_file()
    for wing in WINGS:
        page = (site / "api" / f"twin_{wing}.html").read_text()
        assert f"twin.{wing}" in page and "sig-name" in page  # the wing's modules, with their documented members
    commands = (site / "commands.html").read_text()
    assert "magtwin calibrate plan" in commands and "--poses" in commands  # generated from the parsers


def test_the_tutorials_scene_file_is_the_examples_own():
    """Issue 35, item 9b: the tutorial's excerpt and examples/scenes/breadboard.toml had drifted apart. The excerpt
    is the example's sample and first parts (their features included), the files named beside it."""
    import re
    import tomllib

    text = (ROOT / "docs" / "tutorials" / "scene_from_cad.md").read_text()
    excerpt = tomllib.loads(re.search(r"```toml\n(.*?)```", text, re.S).group(1))
    example = tomllib.loads((ROOT / "examples" / "scenes" / "breadboard.toml").read_text())
    assert excerpt["sample"] == example["sample"]
    for mine, theirs in zip(excerpt["part"], example["part"], strict=False):
        assert Path(theirs["file"]).name == mine["file"]
        assert {k: v for k, v in mine.items() if k != "file"} == {k: v for k, v in theirs.items() if k != "file"}


def test_every_number_block_in_the_docs_is_what_its_record_renders():
    """Issue 35, item 7: the docs quoted numbers of earlier runs (budget.md's calibrated mode 1.38 deg where a fresh
    run gives 1.62). Every measured table and sentence is a block rendered from a record of a real run under
    docs/figures/ (tools/make_figures.py writes both): a block edited by hand, or a record made again without
    its blocks, fails here and names the block."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("doc_numbers", ROOT / "tools" / "doc_numbers.py")
    numbers = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(numbers)
    assert numbers.stale() == [] and numbers.unmarked() == []


def test_every_derivation_the_code_cites_exists():
    """'docs/X.md section N' in the code and the docs names a file and a numbered section that are there."""
    import re

    cited = set()
    for path in [*ROOT.glob("*/**/*.py"), *(ROOT / "docs").rglob("*.md")]:
        if ".venv" in path.parts or "site" in path.parts:
            continue
        cited |= {(m[0], int(m[1])) for m in re.findall(r"docs/([\w/]+\.md)`? section (\d+)", path.read_text())}
    missing = []
    for doc, n in sorted(cited):
        text = (ROOT / "docs" / doc).read_text() if (ROOT / "docs" / doc).is_file() else ""
        if not re.search(rf"^## {n}\. ", text, re.M):
            missing.append(f"docs/{doc} section {n}")
    assert not missing, missing
