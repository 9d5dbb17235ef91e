"""The directions a setup reaches at one |B|: the page's map, on which a click chooses a field.

A grid over the whole sphere of directions in the sensor frame, polar angle theta from +z (0..180 deg) and azimuth
phi from +x towards +y (-180..180 deg), every ``STEP_DEG``; each direction is designed exactly as Go designs it
(``FieldDesigner.design`` with the room the sag correction needs beyond the margin), so a cell marked reachable is
a field Go can make. Computed on its own twin (the instrument's is busy during a move), once per |B| asked, and
kept.
"""
from __future__ import annotations

import threading

import numpy as np

from magtwin.instrument.vector_magnet import SAG_ROOM_M
from twin.design import FieldDesigner
from twin.model.twin import Twin

STEP_DEG = 10.0
KEPT = 8  # maps kept (one per |B| asked)


def sphere_direction(polar_deg, azimuth_deg) -> np.ndarray:
    """Unit vectors (..., 3) at polar angle theta (from +z) and azimuth phi (from +x towards +y), degrees."""
    t, p = np.radians(polar_deg), np.radians(azimuth_deg)
    return np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], axis=-1)


class DirectionMap:
    """``at(B_T, q_now)``: the map at |B| = B_T (T) as JSON (``polar_deg``, ``azimuth_deg``, ``reachable`` rows
    by polar angle), designed from the joints ``q_now``."""

    def __init__(self, setup, margin_m: float, step_deg: float = STEP_DEG):
        self._setup, self.room_m, self.step_deg = setup, margin_m + SAG_ROOM_M, step_deg
        self._designer: FieldDesigner | None = None
        self._maps: dict[float, dict] = {}
        self._lock = threading.Lock()

    def at(self, B_T: float, q_now) -> dict:
        key = round(B_T * 1e4) / 1e4  # maps within 0.1 mT of each other are one
        with self._lock:
            if key not in self._maps:
                if len(self._maps) >= KEPT:
                    self._maps.pop(next(iter(self._maps)))
                self._maps[key] = self._compute(key, np.asarray(q_now, float))
            return self._maps[key]

    def _compute(self, B_T: float, q_now: np.ndarray) -> dict:
        if self._designer is None:
            self._designer = FieldDesigner(Twin(self._setup))
        polar = np.arange(0.0, 180.0 + 1e-9, self.step_deg)
        azimuth = np.arange(-180.0, 180.0 - 1e-9, self.step_deg)
        self._designer.validate_target(np.array([0.0, 0.0, B_T]))  # |B| beyond the magnet: one line, no map
        reachable = [[self._reaches(B_T * sphere_direction(t, p), q_now) for p in azimuth] for t in polar]
        cells = sum(map(len, reachable))
        return {"field_mT": B_T * 1e3, "frame": "sensor", "step_deg": self.step_deg, "polar_deg": polar.tolist(),
                "azimuth_deg": azimuth.tolist(), "reachable": reachable,
                "reachable_fraction": round(sum(map(sum, reachable)) / cells, 4)}

    def _reaches(self, B_sensor: np.ndarray, q_now: np.ndarray) -> bool:
        design = self._designer.design("auto", B_sensor, q_now, min_clearance_m=self.room_m)
        return bool(design.within_tolerance)
