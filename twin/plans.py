"""Plan files: what the bridge runs. JSON, versioned (``format`` = "magtwin.plan", ``version`` = 1).

    {
      "format": "magtwin.plan", "version": 1, "created_utc": "...", "magtwin_version": "0.1.0",
      "setup": {                      # what the plan was made for; the bridge refuses any other setup
        "scene": "confocal", "scene_sha256": "...", "tool": {...}, "sensor_position_m": [x, y, z],
        "sensor_rotation": [[...], [...], [...]], "margin_m": 0.005, "background_T": [...], "calibration": null
      },
      "limits": {"velocity_rad_s": [6], "acceleration_rad_s2": [6]},
      "waypoints": [                  # where the arm stops (and the bridge reads the Hall sensor)
        {"index": 0, "label": "home", "q_rad": [6], "t_s": 0.0, "target": null, "B_pred_mT": [3]},
        {"index": 1, "label": "ay=0 az=0", "q_rad": [6], "t_s": 2.1,
         "target": {"alpha_y_deg": 0, "alpha_z_deg": 0, "distance_mm": 98.9, "B_target_mT": [3]}, "B_pred_mT": [3]}
      ],
      "segments": [                   # the validated polyline from each waypoint to the next
        {"from": 0, "to": 1, "q_rad": [[6], ...], "t_s": [...]}
      ],
      "skipped": [{"label": "...", "reason": "..."}]
    }

Fields are SI (rad, s, m) except the B fields, in mT as their names say. B_target and B_pred are in the sensor
frame.
"""
from __future__ import annotations

import hashlib
import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from twin.assets import scene_path
from twin.errors import MagtwinError
from twin.io import write_json

FORMAT = "magtwin.plan"
VERSION = 1


class PlanError(MagtwinError):
    """A plan file is unreadable, of another format or version, or made for another setup."""


def setup_fingerprint(twin, calibration: str | None = None) -> dict:
    """Everything a plan depends on, in the form stored in the plan file."""
    setup = twin.setup
    return {
        "scene": Path(str(setup.scene)).stem if str(setup.scene).endswith(".xml") else str(setup.scene),
        "scene_sha256": hashlib.sha256(scene_path(setup.scene).read_bytes()).hexdigest(),
        "tool": json.loads(json.dumps(asdict(setup.tool))),
        "sensor_position_m": np.round(twin.sensor_pos, 9).tolist(),
        "sensor_rotation": np.round(twin.sensor_rot, 9).tolist(),
        "margin_m": setup.margin_m,
        "background_T": list(setup.background_T),
        "calibration": calibration if calibration is not None else setup.calibration,
    }


def _first_difference(a, b, path=""):
    """Path and values of the first difference between two JSON-like values (numbers to 1e-9 relative)."""
    if isinstance(a, dict) and isinstance(b, dict):
        for key in sorted(set(a) | set(b)):
            diff = _first_difference(a.get(key), b.get(key), f"{path}.{key}" if path else key)
            if diff:
                return diff
        return None
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        if len(a) != len(b):
            return path, a, b
        for k, (x, y) in enumerate(zip(a, b)):
            diff = _first_difference(x, y, f"{path}[{k}]")
            if diff:
                return path, a, b
        return None
    if isinstance(a, (int, float)) and isinstance(b, (int, float)) and not isinstance(a, bool):
        return None if np.isclose(a, b, rtol=1e-9, atol=1e-12) else (path, a, b)
    return None if a == b else (path, a, b)


def check_setup(plan: dict, fingerprint: dict) -> None:
    """PlanError naming the first field where the plan's setup differs from ``fingerprint``."""
    made_for = plan.get("setup", {})
    for key, value in fingerprint.items():
        diff = _first_difference(made_for.get(key), value, key)
        if diff:
            where, theirs, ours = diff
            what = {"scene_sha256": "scene geometry", "tool": "magnet tool"}.get(key, key.replace("_", " "))
            if key == "scene_sha256":
                theirs, ours = theirs[:12] if theirs else theirs, ours[:12]
            raise PlanError(f"plan was made for another {what} ({where}: plan {theirs}, current setup {ours}); "
                            f"re-plan for this setup")


@dataclass
class Plan:
    setup: dict
    waypoints: list[dict] = field(default_factory=list)
    segments: list[dict] = field(default_factory=list)
    skipped: list[dict] = field(default_factory=list)
    limits: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        from magtwin import __version__

        return {"format": FORMAT, "version": VERSION, "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                "magtwin_version": __version__, "setup": self.setup, "limits": self.limits,
                "waypoints": self.waypoints, "segments": self.segments, "skipped": self.skipped}

    def save(self, path: Path | str) -> Path:
        return write_json(path, self.to_json())


def load_plan(path: Path | str) -> dict:
    path = Path(path)
    try:
        plan = json.loads(path.read_text())
    except FileNotFoundError:
        raise PlanError(f"plan file {path} does not exist") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise PlanError(f"plan file {path} is not valid JSON ({err})") from None
    if not isinstance(plan, dict) or plan.get("format") != FORMAT:
        raise PlanError(f"{path} is not a magtwin plan (format {plan.get('format') if isinstance(plan, dict) else None!r})")
    if plan.get("version") != VERSION:
        raise PlanError(f"{path}: plan version {plan.get('version')!r} is not supported (this magtwin reads {VERSION})")
    for key in ("setup", "waypoints", "segments"):
        if key not in plan:
            raise PlanError(f"{path}: plan has no {key!r}")
    return plan
