"""Heavy modules imported on first use, so that ``import magtwin`` and its public names stay light.

``mujoco = lazy_module("mujoco")`` at the top of a module behaves like ``import mujoco`` except that the import
happens at the first attribute access (``mujoco.mj_step``), not when this module is imported: ``magtwin --help``
and ``import magtwin`` then cost neither MuJoCo's nor magpylib's import time. Nothing is put in ``sys.modules``
until the real import. Each attribute is looked up once, then kept on the proxy, so hot loops pay a plain
attribute access.
"""
from __future__ import annotations

import importlib


class LazyModule:
    def __init__(self, name: str):
        self.__dict__["_lazy_name"] = name

    def __getattr__(self, attr: str):
        value = getattr(importlib.import_module(self.__dict__["_lazy_name"]), attr)
        self.__dict__[attr] = value
        return value

    def __repr__(self) -> str:
        return f"<lazy module {self.__dict__['_lazy_name']!r}>"


def lazy_module(name: str) -> LazyModule:
    return LazyModule(name)
