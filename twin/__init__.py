"""magtwin's twin: the Ned2 and its magnet tool as a MuJoCo model, the field at the sensor, collisions,
kinematics, planning, field design and the studies made of them. SI units inside (m, T, rad).

The package is in wings, each a subpackage whose docstring says what lives there and what it may import; a wing
imports only the wings below it (``tests/test_layering.py``), from the ground floor up:

* ``twin.core``: rotations, errors, assets, text files, output folders, worker pools, imports on first use;
* ``twin.bench``: the Ned2's facts, the magnet tool, the setup, its files, the Hall chip's model;
* ``twin.field``: the field's sources, the MuJoCo plugin, placements, pose targets;
* ``twin.model``: the MJCF assembly, scenes, collision and clearance, the ``Twin``, recordings;
* ``twin.kinematics``: the closed-form magnet IK, the pose IK, the field task;
* ``twin.planning``: paths, roadmaps, sequences, tours, plan files;
* ``twin.design``: collision-free field design, one method per module;
* ``twin.studies``: scans, design grids, ramps, sweeps, workspace maps, figures;
* ``twin.placement``: where to bolt the robot and which magnet to buy.

The names below load on first use (``twin.core.lazy``), so ``import twin`` stays light: MuJoCo and magpylib
load only when something that needs them is used.
"""
from __future__ import annotations

import os

from twin.core.lazy import lazy_names

if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
    # before MuJoCo is imported: pictures render off-screen without a display, from Python as from the command line
    os.environ.setdefault("MUJOCO_GL", "egl")

__getattr__, __dir__, __all__ = lazy_names(__name__, {
    "twin.model.collision": ("CollisionChecker", "CollisionReport", "Contact"),
    "twin.bench.config": ("load_tool", "parse_tool"),
    "twin.core.errors": ("AssetError", "ConfigError", "MagnetSpecError", "MagtwinError", "PayloadError"),
    "twin.field.sources": ("ToolField", "dipole_field", "dipole_moment_for_field"),
    "twin.bench.magnet": ("GRADES_T", "HolderSpec", "MagnetSpec", "ToolSpec", "MagnetSeat"),
    "twin.model.assembly": ("Assembly", "build_model"),
    "twin.bench.setup": ("BasePose", "SensorPose", "Setup", "ArmCorrection"),
    "twin.model.twin": ("Twin", "TwinState"),
})
