"""magtwin's twin: the Ned2 + magnet-tool model, the field at the sensor, collision checking.

Names are imported on first use (PEP 562), so ``import twin`` and ``import twin.errors`` stay light: MuJoCo and
magpylib load only when something that needs them is used.
"""
from __future__ import annotations

import importlib

_NAMES = {
    "CollisionChecker": "twin.collision", "CollisionReport": "twin.collision", "Contact": "twin.collision",
    "load_tool": "twin.config", "parse_tool": "twin.config",
    "AssetError": "twin.errors", "ConfigError": "twin.errors", "MagnetSpecError": "twin.errors",
    "MagtwinError": "twin.errors", "PayloadError": "twin.errors",
    "ToolField": "twin.field", "dipole_field": "twin.field", "dipole_moment_for_field": "twin.field",
    "GRADES_T": "twin.magnet", "HolderSpec": "twin.magnet", "MagnetSpec": "twin.magnet", "ToolSpec": "twin.magnet",
    "Assembly": "twin.model", "build_model": "twin.model",
    "BasePose": "twin.setup", "SensorPose": "twin.setup", "Setup": "twin.setup",
    "Twin": "twin.twin", "TwinState": "twin.twin",
}
__all__ = sorted(_NAMES)


def __getattr__(name: str):
    if name not in _NAMES:
        raise AttributeError(f"module 'twin' has no attribute {name!r}")
    value = getattr(importlib.import_module(_NAMES[name]), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return __all__
