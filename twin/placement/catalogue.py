"""Magnet catalogues for the setup search (``magtwin place --magnets``): named tools a lab can buy.

A catalogue is a TOML file of ``[[magnet]]`` tables, each a tool file's ``[magnet]`` table with a ``name``, and an
optional ``[holder]`` table shared by all. Every entry is checked as a tool (sizes, grade, payload) when read, so
a magnet the arm cannot carry is refused by name before any search starts.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from twin.bench.config import parse_tool
from twin.bench.magnet import ToolSpec
from twin.core.assets import asset
from twin.core.errors import ConfigError, MagtwinError
from twin.core.textfiles import read_toml

MAX_ENTRIES = 64


@dataclass(frozen=True)
class MagnetChoice:
    name: str
    tool: ToolSpec


def default_catalogue() -> list[MagnetChoice]:
    """The built-in catalogue (``assets/magnets/catalogue.toml``): four cylinders within the payload."""
    return read_catalogue(asset("magnets", "catalogue.toml"))


def read_catalogue(path: Path | str) -> list[MagnetChoice]:
    data = read_toml(path, "magnet catalogue")
    unknown = set(data) - {"magnet", "holder"}
    if unknown:
        raise ConfigError(f"{path}: unknown table {sorted(unknown)[0]!r}; a catalogue has [[magnet]] entries and an "
                          f"optional [holder]")
    entries, holder = data.get("magnet"), data.get("holder", {})
    if not isinstance(entries, list) or not entries or not all(isinstance(e, dict) for e in entries):
        raise ConfigError(f"{path}: a catalogue needs at least one [[magnet]] table")
    if len(entries) > MAX_ENTRIES:
        raise ConfigError(f"{path}: {len(entries)} magnets; a catalogue holds at most {MAX_ENTRIES}")
    choices = [_entry(path, k, dict(e), holder) for k, e in enumerate(entries)]
    seen: set[str] = set()
    for k, c in enumerate(choices):
        if c.name in seen:  # the search reports setups by magnet name: two of one name would be told apart by nothing
            raise ConfigError(f"{path}: magnet #{k + 1} is named {c.name!r} like an earlier one: names must differ")
        seen.add(c.name)
    return choices


def _entry(path, k: int, entry: dict, holder) -> MagnetChoice:
    name = entry.pop("name", None)
    if not isinstance(name, str) or not name.strip() or len(name) > 120:
        raise ConfigError(f"{path}: magnet #{k + 1} needs a name (text of 1-120 characters)")
    try:
        tool = parse_tool({"magnet": entry, "holder": holder}, where=f"{path} magnet {name!r}")
    except MagtwinError as err:
        message = str(err)
        raise ConfigError(message if name in message else f"{path} magnet {name!r}: {message}") from None
    return MagnetChoice(name.strip(), tool)
