"""One docstring style (NumPy): every function and class a user imports from ``magtwin`` (or from the namespace
that holds a name ``magtwin`` held before 0.3) documents itself in its
own docstring with a Parameters, Returns, Yields or Attributes section; every exception says what it means; every
constant is described in its module's docstring; and every example in those docstrings runs (doctest)."""
import doctest
import importlib
import inspect
import re

import pytest

import magtwin
from twin.core.moved import MOVED_NAMES

SECTIONS = ("Parameters", "Returns", "Yields", "Attributes")
PUBLIC = [("magtwin", n) for n in magtwin.__all__ if n != "__version__"] + sorted(
    tuple(target.split(":")) for old, target in MOVED_NAMES.items() if old.startswith("magtwin."))


def _where(namespace: str, name: str) -> str:
    """The module defining ``name``: a lazy namespace knows it, a module is it."""
    module = importlib.import_module(namespace)
    return module._where(name) if hasattr(module, "_where") else namespace


def _own_doc(obj) -> str:
    return (obj.__dict__.get("__doc__") if inspect.isclass(obj) else obj.__doc__) or ""


@pytest.mark.parametrize(("namespace", "name"), PUBLIC)
def test_every_public_name_documents_itself(namespace, name):
    obj = getattr(importlib.import_module(namespace), name)
    if inspect.isclass(obj) and issubclass(obj, BaseException):
        assert _own_doc(obj).strip(), f"{name}: an exception says what it means"
    elif inspect.isclass(obj) or inspect.isfunction(obj):
        doc = _own_doc(obj)
        assert any(re.search(rf"^\s*{s}\n\s*-{{3,}}\s*$", doc, re.M) for s in SECTIONS), \
            f"{name}: its own docstring needs a {', '.join(SECTIONS)} section (NumPy style)"
    else:
        module = importlib.import_module(_where(namespace, name))
        assert f"``{name}``" in (module.__doc__ or ""), f"{name}: a constant is described in its module's docstring"


def _modules() -> list[str]:
    return sorted({_where(namespace, n) for namespace, n in PUBLIC})


@pytest.mark.parametrize("module", _modules())
def test_docstring_examples_run(module):
    result = doctest.testmod(importlib.import_module(module), optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.failed == 0, f"{module}: {result.failed} of {result.attempted} doctest examples failed"
