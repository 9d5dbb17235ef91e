"""The import graph of our packages: layers only import downwards (twin at the bottom; calibration and bridge
siblings on it, neither importing the other; magtwin on top), no two files import each other through any chain, and ``import magtwin`` with its public names loads no heavy library.

Every import statement counts, at module level or inside a function; ``from package import name`` counts as an
import of ``package.name`` when that is a module of ours, else of the package."""
import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LAYERS = ["twin", "calibration", "bridge", "magtwin"]
FLOOR = {"twin": 0, "calibration": 1, "bridge": 1, "magtwin": 2}  # calibration and bridge share a floor
# twin's wings, ground floor first: each imports only the wings before it in this list (twin/__init__.py)
WINGS = ["core", "bench", "field", "model", "kinematics", "planning", "design", "studies", "placement"]


def _modules() -> dict[str, Path]:
    out = {}
    for package in LAYERS:
        for path in (ROOT / package).rglob("*.py"):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = path
    return out


def _imports(name: str, path: Path, modules: dict) -> set[str]:
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(anchor + ([base] if base else []))
            targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base for a in node.names]
        else:
            continue
        for t in targets:
            while t and t not in modules:  # import a.b.c of ours: the deepest module of ours it names
                t = t.rpartition(".")[0]
            if t and t != name:
                found.add(t)
    return found


@pytest.fixture(scope="module")
def graph():
    modules = _modules()
    return {name: _imports(name, path, modules) for name, path in modules.items()}


def _package(module: str) -> str:
    return module.split(".")[0]


def test_no_upward_or_sideways_import(graph):
    wrong = [f"{a} imports {b}" for a, deps in graph.items() for b in deps if _package(a) != _package(b)
             and FLOOR[_package(b)] >= FLOOR[_package(a)]]
    assert not wrong, "floors are twin < calibration | bridge < magtwin:\n" + "\n".join(sorted(wrong))


@pytest.mark.parametrize("package", ["bridge", "calibration"])
def test_bridge_and_calibration_keep_six_modules_at_the_top_and_say_what_their_subpackages_hold(package):
    top = sorted(p.name for p in (ROOT / package).glob("*.py") if p.name != "__init__.py")
    assert len(top) <= 6, top
    for sub in sorted(p for p in (ROOT / package).iterdir() if (p / "__init__.py").is_file()):
        doc = ast.get_docstring(ast.parse((sub / "__init__.py").read_text()))
        modules = sorted(m.stem for m in sub.glob("*.py") if m.name != "__init__.py")
        missing = [m for m in modules if f"``{m}``" not in (doc or "")]
        assert not missing, f"{package}/{sub.name}/__init__.py does not name {missing}"


def _wing(module: str) -> int | None:
    parts = module.split(".")
    return WINGS.index(parts[1]) if parts[0] == "twin" and len(parts) > 1 and parts[1] in WINGS else None


def test_twin_wings_import_only_downwards(graph):
    upward = [f"{a} imports {b}" for a, deps in graph.items() for b in deps
              if _wing(a) is not None and _wing(b) is not None and _wing(b) > _wing(a)]
    assert not upward, f"twin's wings are {' < '.join(WINGS)}:\n" + "\n".join(sorted(upward))


def test_twin_is_in_wings_each_saying_what_lives_there():
    top = sorted(p.name for p in (ROOT / "twin").glob("*.py") if p.name not in ("__init__.py", "_version.py"))
    assert len(top) <= 6, top
    wings = sorted(p.name for p in (ROOT / "twin").iterdir() if (p / "__init__.py").is_file())
    assert wings == sorted(WINGS)
    for wing in WINGS:
        tree = ast.parse((ROOT / "twin" / wing / "__init__.py").read_text())
        doc = ast.get_docstring(tree)
        assert doc and "import" in doc, f"twin/{wing}/__init__.py must say what lives there and what it imports"
        # a wing re-exports lazily or not at all: an eager re-export reads as a cycle with its own modules
        eager = [n for n in tree.body if isinstance(n, (ast.Import, ast.ImportFrom))
                 and not (isinstance(n, ast.ImportFrom) and n.module == "twin.core.lazy")]
        assert not eager, f"twin/{wing}/__init__.py imports eagerly"


def test_no_import_cycle(graph):
    index, low, stack, on_stack, cycles = {}, {}, [], set(), []

    def visit(v):  # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                cycles.append(sorted(component))

    sys.setrecursionlimit(10_000)
    for v in graph:
        if v not in index:
            visit(v)
    assert not cycles, "import cycles: " + "; ".join(" <-> ".join(c) for c in cycles)


def test_the_graph_sees_function_level_and_relative_imports(tmp_path):
    """The checker itself: an import inside a function and a relative import are edges."""
    (tmp_path / "pkg").mkdir()
    (tmp_path / "pkg" / "__init__.py").write_text("")
    (tmp_path / "pkg" / "a.py").write_text("def f():\n    from . import b\n")
    (tmp_path / "pkg" / "b.py").write_text("def g():\n    import pkg.a\n")
    modules = {"pkg": tmp_path / "pkg/__init__.py", "pkg.a": tmp_path / "pkg/a.py", "pkg.b": tmp_path / "pkg/b.py"}
    assert _imports("pkg.a", modules["pkg.a"], modules) == {"pkg.b"}
    assert _imports("pkg.b", modules["pkg.b"], modules) == {"pkg.a"}


def test_import_magtwin_and_its_names_load_neither_mujoco_nor_magpylib():
    code = ("import sys, magtwin\n"
            "[getattr(magtwin, n) for n in magtwin.__all__]\n"
            "print(' '.join(m for m in ('mujoco', 'magpylib', 'mink', 'ompl', 'rerun', 'trimesh', 'coacd') "
            "if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == ""


HEAVY = ("mujoco", "magpylib", "mink", "ompl", "rerun", "trimesh", "coacd", "matplotlib", "toppra", "dm_control",
         "qcodes", "dask", "scipy.spatial", "scipy.optimize", "scipy.integrate", "scipy.special", "scipy.sparse",
         "scipy.linalg", "scipy.signal", "scipy.interpolate")


def test_a_lab_scripts_first_line_loads_no_heavy_library():
    """``import magtwin; magtwin.VectorMagnet`` is a lab script's first line: it loads none of the libraries that
    made it take 2 s (scipy.integrate alone was 1.5 s, through the magnet's hole volume); they load when used."""
    code = ("import sys, magtwin\nmagtwin.VectorMagnet\n"
            f"print(' '.join(m for m in {HEAVY!r} if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == ""


def test_no_function_is_longer_than_sixty_lines():
    """From the signature to the last line, the docstring included: a function reads at once."""
    long = []
    for path in [*_modules().values(), *(ROOT / "tools").rglob("*.py")]:
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n = node.end_lineno - node.lineno + 1
                if n > 60:
                    long.append(f"{path.relative_to(ROOT)}:{node.lineno} {node.name} ({n} lines)")
    assert not long, "\n".join(long)


def test_a_users_calibration_py_next_to_the_script_is_named_in_one_line(tmp_path):
    """``python script.py`` puts the script's folder first on sys.path: a user's own calibration.py there would
    replace our package; import magtwin says which file to rename instead of failing deep inside."""
    (tmp_path / "calibration.py").write_text("x = 1\n")
    (tmp_path / "script.py").write_text("import magtwin\n")
    env = {**os.environ, "PYTHONPATH": ""}
    out = subprocess.run([sys.executable, "script.py"], capture_output=True, text=True, timeout=120, cwd=tmp_path,
                         env=env)
    assert out.returncode != 0
    last = out.stderr.strip().splitlines()[-1]
    assert last.startswith("ImportError: magtwin's package 'calibration' is shadowed by")
    assert str(tmp_path / "calibration.py") in last


HELPERS = {"__init__", "options", "output"}  # magtwin.cli's own plumbing, no commands


def test_each_cli_module_has_its_jobs_module_and_calls_only_it(graph):
    """``magtwin X`` is ``cli.<group>.cmd_X`` calling ``jobs.<group>``: one module of commands per module of jobs,
    named alike, each command module using only its own jobs (and the whole experiments below them)."""
    cli = {p.stem for p in (ROOT / "magtwin" / "cli").glob("*.py")} - HELPERS
    jobs = {p.stem for p in (ROOT / "magtwin" / "jobs").glob("*.py")} - {"__init__"}
    assert cli == jobs, f"cli without jobs: {sorted(cli - jobs)}; jobs without cli: {sorted(jobs - cli)}"
    wrong = [f"magtwin.cli.{g} imports {b}" for g in cli for b in graph[f"magtwin.cli.{g}"]
             if b.startswith("magtwin.jobs.") and b != f"magtwin.jobs.{g}"]
    assert not wrong, "\n".join(wrong)
    for g in cli:
        tree = ast.parse((ROOT / "magtwin" / "cli" / f"{g}.py").read_text())
        names = [n.name for n in tree.body if isinstance(n, ast.FunctionDef) and not n.name.startswith("_")]
        assert "add_commands" in names or g == "scene", f"magtwin/cli/{g}.py declares its commands in add_commands"
        odd = [n for n in names if n not in ("add_commands", "add_scene_file_commands") and not n.startswith("cmd_")]
        assert not odd, f"magtwin/cli/{g}.py: public functions are add_commands and cmd_<command>, not {odd}"


def test_workflows_and_the_instrument_stay_below_the_commands(graph):
    wrong = [f"{a} imports {b}" for a, deps in graph.items() for b in deps
             if a.startswith(("magtwin.workflows", "magtwin.instrument")) and b.startswith(("magtwin.jobs", "magtwin.cli"))]
    assert not wrong, "\n".join(sorted(wrong))


def test_no_private_name_is_imported_from_another_module():
    """A name two modules share is public in the one that defines it (``from pkg.mod import _name`` nowhere)."""
    found = []
    for name, path in _modules().items():
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and (node.module or "").split(".")[0] in LAYERS:
                found += [f"{name} imports {node.module}.{a.name}" for a in node.names
                          if a.name.startswith("_") and not a.name.startswith("__")]
    assert not found, "\n".join(found)
