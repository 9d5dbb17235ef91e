"""Collision-free field design: poses that make a target field at the sensor (seed paper Fig. 3B-E, and
beyond). One method per module, under the contract of ``base``:

* ``axis``: the axis-aligned pose;
* ``replace``: the paper's replacement algorithm (displace, dipole inverse, exact refinement, restore |B|);
* ``field_ik``: every free pose through the exact placements and the complete IK;
* ``auto``: the first of axis, field-ik, replace within tolerance.

``FieldDesigner`` (``designer``) runs them for a twin.
"""
from twin.design.base import (AMPLITUDE_TOL_T, ANGLE_TOL_RAD, SIMILARITY_D_T, Candidates, Design, choose,
                              similarity)
from twin.design.designer import METHODS, FieldDesigner

__all__ = ["AMPLITUDE_TOL_T", "ANGLE_TOL_RAD", "SIMILARITY_D_T", "Candidates", "Design", "FieldDesigner",
           "METHODS", "choose", "similarity"]
