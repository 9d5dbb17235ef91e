"""Collision-free field design: poses that make a target field at the sensor (seed paper Fig. 3B-E, and
beyond). One method per module, under the contract of ``base``:

* ``axis``: the axis-aligned pose;
* ``replace``: the paper's replacement algorithm (displace, dipole inverse, exact refinement, restore |B|);
* ``field_ik``: every free pose through the exact placements and the complete IK;
* ``auto``: the first of axis, field-ik, replace within tolerance;
* ``uniform``: the homogeneity objective, the candidate with the least spread over the sample;
* ``two_arms``: designs for two arms, uniform or with a chosen gradient.

``FieldDesigner`` (``designer``) runs them for a twin. The wing imports the wings below it, up to
``twin.planning``; its names load on first use (``twin.core.lazy``).
"""
from twin.core.lazy import lazy_names

__getattr__, __dir__, __all__ = lazy_names(__name__, {
    "twin.design.base": ("AMPLITUDE_TOL_T", "ANGLE_TOL_RAD", "SIMILARITY_D_T", "Candidates", "Design", "choose",
                         "similarity"),
    "twin.design.designer": ("FieldDesigner",),
    "twin.design.methods": ("METHODS", "ORDER", "AUTO"),
})
