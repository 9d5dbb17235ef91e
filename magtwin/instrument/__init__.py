"""The instrument: the robot, its magnet and the calibrated twin seen as a three-axis vector magnet.

* ``vector_magnet``: ``VectorMagnet`` (``set_field(B_T, frame=...)``, ``get_field``), its results and errors.

The QCoDeS driver over it is ``magtwin.qcodes``.
"""
from __future__ import annotations

from twin.core.lazy import lazy_names

__getattr__, __dir__, __all__ = lazy_names(__name__, {
    "magtwin.instrument.vector_magnet": ("VectorMagnet", "FieldResult", "FieldReading", "FieldLimits",
                                         "FieldUnreachable", "FieldCheckFailed", "FRAMES", "ANGLE_TOL_DEG",
                                         "MAGNITUDE_TOL_T", "FEED_FORWARD_RANGE_RAD", "SAG_ROOM_M", "HALL_SAMPLES",
                                         "MAX_HALL_SAMPLES"),
})
