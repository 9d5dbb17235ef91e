"""The package version, in one place (read by ``pyproject.toml`` and written into plans and reports)."""
__version__ = "0.2.0"
