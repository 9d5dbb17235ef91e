"""Names and modules that moved, kept working for one release with a ``DeprecationWarning``.

A package that reorganised calls ``moved_modules(__name__, {"run": "bridge.runs.run", ...})`` in its
``__init__``: the old ``import bridge.run`` (and ``from bridge.run import execute_plan``) then loads the module
where it lives now, under its old name too, and says where it went. No file stays at the old path. ``moved_names`` is the
same for names a package's namespace used to hold (``magtwin.fit_bench``): a module-level ``__getattr__``.
"""
from __future__ import annotations

import importlib
import importlib.util
import sys
import warnings


class _MovedFinder:
    """Answers an old module path with the module at its new one: a ``sys.meta_path`` finder and its loader (the
    protocols by duck typing: ``importlib.abc`` alone would cost ``magtwin --help`` 25 ms)."""

    def __init__(self, moves: dict[str, str]):
        self.moves = moves

    def find_spec(self, fullname, path, target=None):
        if fullname not in self.moves:
            return None
        return importlib.util.spec_from_loader(fullname, self)

    def create_module(self, spec):
        new = self.moves[spec.name]
        warnings.warn(f"{spec.name} moved to {new}: import it from there (the old path goes in the next release)",
                      DeprecationWarning, stacklevel=2)  # warnings skips importlib's frames
        return importlib.import_module(new)

    def exec_module(self, module) -> None:  # the module is the new one, already executed
        pass


MOVED: dict[str, str] = {}  # every old module path a package keeps, to its new one
MOVED_NAMES: dict[str, str] = {}  # every old "package.name" a package keeps, to its "module:attr"


def moved_modules(package: str, moves: dict[str, str]) -> None:
    """Keep ``package.<old>`` importable as the module ``moves[old]`` (a full dotted name)."""
    table = {f"{package}.{old}": new for old, new in moves.items()}
    MOVED.update(table)
    sys.meta_path.insert(0, _MovedFinder(table))


def moved_names(package: str, names: dict[str, str], fallback=None):
    """A package's ``__getattr__`` for names it used to hold: ``names`` maps each to ``"module:attr"`` where it
    lives now; any other name goes to ``fallback`` (a package's own lazy ``__getattr__``), or AttributeError."""

    MOVED_NAMES.update({f"{package}.{name}": target for name, target in names.items()})

    def __getattr__(name: str):
        if name in names:
            module, _, attr = names[name].partition(":")
            warnings.warn(f"{package}.{name} moved to {module}.{attr or name}: use that (the old name goes in the "
                          f"next release)", DeprecationWarning, stacklevel=2)
            return getattr(importlib.import_module(module), attr or name)
        if fallback is not None:
            return fallback(name)
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    return __getattr__
