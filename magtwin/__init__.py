"""magtwin: digital twin and hardware bridge for robotic vector-field alignment of spin-based quantum sensors.

Packages: ``twin`` (model, field, collisions), ``bridge`` (robots and sensors), ``calibration`` (fits);
this package holds the command line that ties them together.
"""
__version__ = "0.1.0"
