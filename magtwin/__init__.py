"""magtwin: digital twin and hardware bridge for robotic vector-field alignment of spin-based quantum sensors.

Packages: ``twin`` (model, field, collisions, IK, design, planning, plans), ``calibration`` (fits),
``bridge`` (robots and sensors); this package ties them together for people: the command line, the jobs it
runs, the rehearsal.
"""
from twin._version import __version__

__all__ = ["__version__"]
