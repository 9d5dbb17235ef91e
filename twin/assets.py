"""Where the model files live, in a checkout and in an installed wheel.

A wheel carries ``assets/`` inside the ``twin`` package (``pyproject.toml``, ``force-include``); a checkout or an
editable install has it at the repository root.
"""
from __future__ import annotations

from pathlib import Path

from twin.errors import AssetError

_PACKAGE = Path(__file__).resolve().parent


def assets_dir() -> Path:
    for candidate in (_PACKAGE / "assets", _PACKAGE.parent / "assets"):
        if (candidate / "mjcf" / "ned2.xml").is_file():
            return candidate
    raise AssetError(f"magtwin assets not found next to {_PACKAGE} (expected assets/mjcf/ned2.xml)")


def asset(*parts: str) -> Path:
    path = assets_dir().joinpath(*parts)
    if not path.exists():
        raise AssetError(f"asset {'/'.join(parts)} not found in {assets_dir()}")
    return path


def scene_path(scene: str | Path) -> Path:
    """A built-in scene by name (``free``) or a path to a scene XML."""
    as_path = Path(scene)
    if as_path.suffix == ".xml":
        if not as_path.is_file():
            raise AssetError(f"scene file {as_path} does not exist")
        return as_path.resolve()
    path = assets_dir() / "scenes" / f"{scene}.xml"
    if not path.is_file():
        known = sorted(p.stem for p in (assets_dir() / "scenes").glob("*.xml"))
        raise AssetError(f"unknown scene {scene!r}; built-in scenes: {', '.join(known)} (or a path to a .xml)")
    return path
