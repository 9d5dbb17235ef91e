"""Plans for several arms: one arm moves at a time, the others held still as obstacles (docs/two_arms.md
section 6). JSON, ``format`` = "magtwin.arms-plan", ``version`` = 1::

    {
      "format": "magtwin.arms-plan", "version": 1, "content_sha256": "...", "comment": "",
      "arm_names": ["a", "b"],
      "setup": {"arms": [<each arm's setup fingerprint, as a one-arm plan's "setup">, ...]},
      "waypoints": [                 # where every arm stops together (and the bridge reads the Hall sensor)
        {"index": 0, "label": "home", "q_rad": [[6], [6]], "target": null, "B_pred_mT": [3], "moves": []},
        {"index": 1, "label": "...", "q_rad": [[6], [6]], "target": {...}, "B_pred_mT": [3],
         "moves": [{"arm": 0, "q_rad": [[6], ...]}, {"arm": 1, "q_rad": [[6], ...]}]}
      ],
      "skipped": [{"label": "...", "reason": "..."}], "made_with": {...}
    }

A move is the moving arm's validated polyline from where it is (its configuration at the previous waypoint,
or after an earlier move of this waypoint) to its configuration at the waypoint, via points at most
``PLAN_STEP_RAD`` apart, every other arm where the waypoints before say it is. Reading is as strict as for
one-arm plans (``twin.planning.plans``): finite numbers, waypoints numbered in order, moves that chain, and a
content digest that refuses an edited file.
"""
from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, FiniteFloat, StrictStr, ValidationError

from twin.core.io import write_json
from twin.core.textfiles import read_text
from twin.planning.plans import (
    MAX_FILE_BYTES,
    PlanError,
    describe_validation_error,
    plan_envelope,
    read_plan_json,
    setup_fingerprint,
)

FORMAT = "magtwin.arms-plan"
VERSION = 1
_JOINT_TOL_RAD = 1e-9

Vec3 = Annotated[list[FiniteFloat], Field(min_length=3, max_length=3)]
Vec6 = Annotated[list[FiniteFloat], Field(min_length=6, max_length=6)]


class _Strict(BaseModel):
    model_config = ConfigDict(strict=True, extra="forbid")


class _Move(_Strict):
    arm: int = Field(ge=0)
    q_rad: Annotated[list[Vec6], Field(min_length=2)]


class _Waypoint(_Strict):
    index: int = Field(ge=0)
    label: StrictStr
    q_rad: Annotated[list[Vec6], Field(min_length=2)]
    target: dict[str, Any] | None
    B_pred_mT: Vec3
    moves: list[_Move]


class _Skipped(_Strict):
    label: StrictStr
    reason: StrictStr | None


class _File(_Strict):
    format: StrictStr
    version: int
    created_utc: StrictStr = ""
    magtwin_version: StrictStr = ""
    content_sha256: StrictStr
    comment: StrictStr = ""
    arm_names: Annotated[list[StrictStr], Field(min_length=2)]
    setup: dict[str, Any]
    waypoints: Annotated[list[_Waypoint], Field(min_length=1)]
    skipped: list[_Skipped] = []
    made_with: dict[str, Any] = {}


@dataclass(frozen=True)
class ArmMove:
    """One arm's motion: ``arm`` (index) along ``q`` (M, 6), from its start (row 0) to its end."""

    arm: int
    q: np.ndarray

    def to_json(self) -> dict:
        return {"arm": self.arm, "q_rad": np.asarray(self.q, float).tolist()}


@dataclass(frozen=True)
class ArmsWaypoint:
    """Where every arm stops: ``q`` (n_arms, 6), the field predicted there (T, sensor frame), its target, and
    the moves that reach it from the waypoint before."""

    index: int
    label: str
    q: np.ndarray
    B_pred_T: np.ndarray
    target: dict | None = None
    moves: tuple[ArmMove, ...] = ()

    @property
    def B_target_T(self) -> np.ndarray | None:
        b = (self.target or {}).get("B_target_mT")
        return None if b is None else np.asarray(b, float) * 1e-3

    def to_json(self) -> dict:
        return {"index": self.index, "label": self.label, "q_rad": np.asarray(self.q, float).tolist(),
                "target": self.target, "B_pred_mT": (np.asarray(self.B_pred_T) * 1e3).round(6).tolist(),
                "moves": [m.to_json() for m in self.moves]}


@dataclass
class ArmsPlan:
    """A plan for several arms (the module docstring has the file)."""

    arm_names: list[str]
    setup: dict
    waypoints: list[ArmsWaypoint] = field(default_factory=list)
    skipped: list[dict] = field(default_factory=list)
    made_with: dict = field(default_factory=dict)
    comment: str = ""
    source_sha256: str | None = None

    @property
    def n_targets(self) -> int:
        return max(len(self.waypoints) - 1, 0)

    def to_json(self) -> dict:
        body = {"arm_names": self.arm_names, "setup": self.setup, "waypoints": [w.to_json() for w in self.waypoints]}
        return plan_envelope(FORMAT, VERSION, body, arms_digest, self)

    @property
    def content_sha256(self) -> str:
        return self.source_sha256 or self.to_json()["content_sha256"]

    def save(self, path: Path | str) -> Path:
        return write_json(path, self.to_json())

    @classmethod
    def from_json(cls, data, where: str = "plan") -> "ArmsPlan":
        if not isinstance(data, dict) or data.get("format") != FORMAT:
            raise PlanError(f"{where} is not a magtwin plan for several arms (format {data.get('format')!r})"
                            if isinstance(data, dict) else f"{where} is not a plan")
        if data.get("version") != VERSION:
            raise PlanError(f"{where}: arms-plan version {data.get('version')!r} is not supported (this magtwin "
                            f"reads version {VERSION}): re-plan with this magtwin")
        try:
            f = _File.model_validate(data)
        except ValidationError as err:
            raise PlanError(f"{where}: {describe_validation_error(err)}") from None
        if arms_digest(data) != f.content_sha256:
            raise PlanError(f"{where}: its content does not match its content_sha256 (the file was edited after "
                            f"magtwin wrote it; only labels, the comment and the skipped list may be edited): re-plan")
        waypoints = [ArmsWaypoint(w.index, w.label, np.array(w.q_rad), np.array(w.B_pred_mT) * 1e-3, w.target,
                                  tuple(ArmMove(m.arm, np.array(m.q_rad)) for m in w.moves)) for w in f.waypoints]
        plan = cls(f.arm_names, f.setup, waypoints, [s.model_dump() for s in f.skipped], f.made_with, f.comment,
                   f.content_sha256)
        check_chain(plan, where)
        return plan

    @classmethod
    def load(cls, path: Path | str) -> "ArmsPlan":
        return cls.from_json(read_plan_json(path), str(path))


def is_arms_plan(path: Path | str) -> bool:
    """Whether ``path`` holds a plan for several arms (without checking it)."""
    try:
        data = json.loads(read_text(path, "plan file", max_bytes=MAX_FILE_BYTES))
    except (ValueError, RecursionError, Exception):  # noqa: BLE001 - anything unreadable is not one
        return False
    return isinstance(data, dict) and data.get("format") == FORMAT


def arms_digest(data: dict) -> str:
    """SHA-256 of the canonical JSON of what the plan does: arms, setup, waypoints (without labels) and moves."""
    waypoints = [{k: v for k, v in w.items() if k != "label"} if isinstance(w, dict) else w
                 for w in data.get("waypoints", [])]
    body = {"arm_names": data.get("arm_names"), "setup": data.get("setup"), "waypoints": waypoints}
    return hashlib.sha256(json.dumps(body, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def check_chain(plan: ArmsPlan, where: str = "plan") -> None:
    """PlanError unless waypoints are numbered 0..N-1 with one configuration per arm, the first has no moves, and
    each later one's moves take the arms, one at a time, from the waypoint before to it."""
    n = len(plan.arm_names)
    for k, w in enumerate(plan.waypoints):
        if w.index != k or w.q.shape != (n, 6):
            raise PlanError(f"{where}: waypoint {k} is numbered {w.index} or has {len(w.q)} configurations for "
                            f"{n} arms")
        if k == 0:
            if w.moves:
                raise PlanError(f"{where}: the first waypoint is where the run starts; it has no moves")
            continue
        q = plan.waypoints[k - 1].q.copy()
        for m in w.moves:
            if m.arm >= n or np.max(np.abs(m.q[0] - q[m.arm])) > _JOINT_TOL_RAD:
                raise PlanError(f"{where}: waypoint {k}: a move of arm {m.arm} does not start where that arm is")
            q[m.arm] = m.q[-1]
        if np.max(np.abs(q - w.q)) > _JOINT_TOL_RAD:
            raise PlanError(f"{where}: waypoint {k}: its moves do not end at its configurations")


def arms_fingerprint(arms) -> dict:
    """The setup a plan for ``arms`` is made for: every arm's one-arm fingerprint, and their names."""
    return {"arms": [{"name": name, **setup_fingerprint(t)} for name, t in zip(arms.names, arms.twins)]}


def check_arms_setup(plan: ArmsPlan, arms) -> None:
    """PlanError naming the first arm and field where the plan's setup differs from ``arms``'."""
    from twin.planning.plans import check_setup

    theirs = plan.setup.get("arms", [])
    if [a.get("name") for a in theirs] != list(arms.names):
        raise PlanError(f"plan was made for the arms {[a.get('name') for a in theirs]}, the setup has "
                        f"{list(arms.names)}: give the plan's --setup, or re-plan")
    for made_for, name, twin in zip(theirs, arms.names, arms.twins):
        try:
            check_setup({"setup": made_for}, {"name": name, **setup_fingerprint(twin)})
        except PlanError as err:
            raise PlanError(f"arm {name}: {err}") from None
