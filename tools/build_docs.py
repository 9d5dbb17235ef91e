"""Build magtwin's documentation site: ``python tools/build_docs.py OUT_DIR`` writes ``OUT_DIR/index.html``.

The Markdown of ``docs/`` is the source; two kinds of pages are made here, at every build, so that they cannot
go stale: the command reference (``commands.md``, from the argparse parsers of ``magtwin.cli``) and the API
reference (``api/``, one page per wing of ``twin`` and per package, from the docstrings). Sphinx (myst-parser,
autodoc, napoleon) turns every warning into an error.
"""
from __future__ import annotations

import argparse
import importlib
import os
import pkgutil
import shutil
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("MUJOCO_GL", "egl")

WINGS = ["core", "bench", "field", "model", "kinematics", "planning", "design", "studies", "placement"]
PACKAGES = [*(f"twin.{w}" for w in WINGS), "calibration", "calibration.nv", "calibration.bench", "calibration.budget",
            "bridge", "bridge.links", "bridge.emulators", "bridge.runs", "magtwin", "magtwin.instrument",
            "magtwin.workflows", "magtwin.cli", "magtwin.jobs", "magtwin.env"]


def command_reference() -> str:
    """Every command of ``magtwin`` with its help (the parsers' own text)."""
    from magtwin.cli import build_parser

    parser = build_parser()
    lines = ["# Command reference", "", "Generated from the parsers at every build of these pages "
             "(`tools/build_docs.py`). Every command prints one line and exits with status 2 on bad input.", ""]
    for name, sub in _subcommands(parser):
        lines += [f"## `magtwin {name}`", "", "```text", sub.format_help().rstrip(), "```", ""]
    return "\n".join(lines)


def _subcommands(parser, prefix: str = ""):
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                full = f"{prefix}{name}"
                nested = [a for a in sub._actions if isinstance(a, argparse._SubParsersAction)]
                if nested:
                    yield from _subcommands(sub, full + " ")
                else:
                    yield full, sub


def modules_of(package: str) -> list[str]:
    """A package's own modules (not its subpackages, which have pages of their own), each imported here: a
    module first imported from inside autodoc's attribute walk of a lazy package made pydantic fail to build
    a model's schema, so every documented module is loaded before Sphinx starts."""
    pkg = importlib.import_module(package)
    names = [f"{package}.{info.name}" for info in sorted(pkgutil.iter_modules(pkg.__path__), key=lambda m: m.name)
             if not (info.ispkg or info.name.startswith("_") or info.name == "__main__")]
    for name in names:
        importlib.import_module(name)
    return names


def api_page(package: str) -> str:
    """A package's page: its docstring, then every module of it with its documented members."""
    lines = [f"# `{package}`", "", *_autodoc(package, ":no-members:")]
    for module in modules_of(package):
        lines += [f"## `{module}`", "", *_autodoc(module, ":members:")]
    return "\n".join(lines)


def _autodoc(module: str, option: str) -> list[str]:
    """autodoc writes reStructuredText: inside MyST it runs in an eval-rst block."""
    return ["```{eval-rst}", f".. automodule:: {module}", f"   {option}", "```", ""]


def api_index() -> str:
    lines = ["# API reference", "", "One page per wing of `twin` and per package, from the docstrings (NumPy style). "
             "The names a user imports are those of `magtwin` (`magtwin.__all__`).", "", "```{toctree}",
             ":maxdepth: 1", ""]
    lines += [p.replace(".", "_") for p in PACKAGES]
    return "\n".join(lines + ["```", ""])


def build(out: Path) -> Path:
    from sphinx.cmd.build import build_main

    with tempfile.TemporaryDirectory() as tmp:
        src = Path(tmp) / "src"
        shutil.copytree(ROOT / "docs", src)
        (src / "commands.md").write_text(command_reference())
        (src / "api").mkdir()
        (src / "api" / "index.md").write_text(api_index())
        for package in PACKAGES:
            (src / "api" / f"{package.replace('.', '_')}.md").write_text(api_page(package))
        os.environ["MAGTWIN_ROOT"] = str(ROOT)
        code = build_main(["-W", "--keep-going", "-q", "-b", "html", "-d", str(Path(tmp) / "doctrees"), str(src),
                           str(out)])
    if code:
        raise SystemExit(f"build_docs: sphinx failed (exit {code}); its warnings are above")
    return out / "index.html"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("out", type=Path, help="the folder the site is written to (OUT/index.html)")
    args = p.parse_args(argv)
    print(build(args.out.resolve()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
