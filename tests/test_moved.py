"""Module paths and names that moved in 0.3 still work for one release, each saying where it went."""
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CHECK_ALL = """
import importlib, warnings, sys
import magtwin, bridge, calibration
from twin.core.moved import MOVED
bad = []
for old, new in sorted(MOVED.items()):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        module = importlib.import_module(old)
    said = [str(w.message) for w in caught if issubclass(w.category, DeprecationWarning)]
    if module is not importlib.import_module(new) or not any(new in s for s in said):
        bad.append(f"{old}: {module.__name__} {said}")
print(len(MOVED), bad)
"""


def test_every_old_module_path_is_the_new_module_and_warns_once_where_it_went():
    out = subprocess.run([sys.executable, "-c", CHECK_ALL], capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    count, _, bad = out.stdout.strip().partition(" ")
    assert int(count) >= 40 and bad == "[]", out.stdout


def test_no_file_stays_at_an_old_path():
    import bridge  # noqa: F401 - each package registers its moves on import
    import calibration  # noqa: F401
    import magtwin  # noqa: F401
    from twin.core.moved import MOVED

    left = [old for old in MOVED if (ROOT / (old.replace(".", "/") + ".py")).exists()]
    assert not left, left


def test_from_an_old_path_import_a_name_works_in_a_script(tmp_path):
    script = tmp_path / "old.py"
    script.write_text("from bridge.run import execute_plan\nfrom calibration.nv_fit import fit_nv_axis\n"
                      "from magtwin.rehearsal import rehearse\nprint(execute_plan.__module__, fit_nv_axis.__module__, "
                      "rehearse.__module__)\n")
    out = subprocess.run([sys.executable, "-W", "always::DeprecationWarning", str(script)], capture_output=True,
                         text=True, timeout=120, cwd=tmp_path)
    assert out.stdout.split() == ["bridge.runs.run", "calibration.nv.axis", "magtwin.workflows.rehearsal"]
    assert out.stderr.count("DeprecationWarning") == 3 and f"{script}:1" in out.stderr


CHECK_NAMES = """
import importlib, warnings
import magtwin
from twin.core.moved import MOVED_NAMES
bad = []
for old, target in sorted(MOVED_NAMES.items()):
    package, _, name = old.rpartition(".")
    module, _, attr = target.partition(":")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        value = getattr(importlib.import_module(package), name)
    said = [str(w.message) for w in caught if issubclass(w.category, DeprecationWarning)]
    if value is not getattr(importlib.import_module(module), attr) or not any(f"{module}.{attr}" in s for s in said):
        bad.append(f"{old}: {said}")
    if name in magtwin.__all__ or name in dir(magtwin):
        bad.append(f"{old} is still listed")
print(len(MOVED_NAMES), bad)
"""


def test_every_name_magtwin_held_before_is_its_new_homes_object_and_warns_where_it_went():
    out = subprocess.run([sys.executable, "-c", CHECK_NAMES], capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    count, _, bad = out.stdout.strip().partition(" ")
    assert int(count) >= 50 and bad == "[]", out.stdout


def test_the_public_face_is_thirty_names_at_most_each_loading_quietly():
    import warnings

    import magtwin

    assert len(magtwin.__all__) <= 30
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)
        assert all(getattr(magtwin, n) is not None for n in magtwin.__all__)
