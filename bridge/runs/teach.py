"""Teach mode (the seed paper's hand-guided teaching): torque off, the twin follows the arm, the field is
watched; on each record, torque back on and the pose, the measured and the predicted field are kept.

The session's output is a plan (``plan.json``, the recorded poses joined by planned, validated motions) that
``magtwin run`` accepts, and ``teach.csv`` (q1..q6 in rad, bx_mT, by_mT, bz_mT) that ``magtwin calibrate fit``
accepts.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bridge.runs.log import HALL_CSV_HEADER
from twin.core.errors import ConfigError
from twin.core.io import write_csv


@dataclass
class TeachSession:
    twin: object
    robot: object
    hall: object
    warn_clearance_m: float = 0.02
    records: list[dict] = field(default_factory=list)

    def __post_init__(self) -> None:
        from twin.design import FieldDesigner

        self._designer = FieldDesigner(self.twin)

    def start(self) -> None:
        self.robot.set_learning_mode(True)

    def stop(self) -> None:
        """Torque back on: the arm holds where the hand left it."""
        self.robot.set_learning_mode(False)

    def poll(self) -> dict:
        """The arm's joints mirrored into the twin, its clearance to the scene and a warning when close."""
        q = self.robot.joints()
        state = self.twin.state(q)
        clearance = self._designer.clearance(q)
        warning = None
        if clearance < self.warn_clearance_m:
            warning = f"{clearance * 1e3:.0f} mm from the scene"
        return {"q": q, "B_pred_T": state.B_sensor, "clearance_m": clearance, "warning": warning}

    def record(self, label: str | None = None) -> dict:
        self.robot.set_learning_mode(False)  # torque on: the arm holds this pose
        q = self.robot.joints()
        reading = self.hall.read(16)
        rec = {"label": label or f"taught {len(self.records) + 1}", "q": q,
               "B_meas_T": reading.B_T, "B_pred_T": self.twin.state(q).B_sensor}
        self.records.append(rec)
        self.robot.set_learning_mode(True)  # back to hand-guiding for the next pose
        return rec

    def finish(self, out_dir: Path | str) -> tuple[Path, Path]:
        from twin.planning.sequence import Stop, plan_sequence

        self.stop()
        if not self.records:
            raise ConfigError("no pose was recorded: nothing to write")
        out_dir = Path(out_dir)
        rows = [[*np.round(r["q"], 9), *np.round(r["B_meas_T"] * 1e3, 5)] for r in self.records]
        data = write_csv(out_dir / "teach.csv", HALL_CSV_HEADER, rows)
        stops = [Stop(r["label"], r["q"], {"taught": True, "B_meas_mT": (r["B_meas_T"] * 1e3).round(5).tolist()},
                      None) for r in self.records]
        plan = plan_sequence(self.twin, stops, q_home=self.records[0]["q"])
        return plan.save(out_dir / "plan.json"), data
