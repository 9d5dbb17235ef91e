"""The NV centre: its spin, its ODMR lines, its axis, and the field finished or kept on it.

* ``spin``: the ground-state spin model (``transition_frequencies``, ``simulate_spectrum``; frequencies in Hz);
* ``odmr``: ``fit_resonances``, the two lines of a spectrum with their standard errors;
* ``axis``: ``fit_nv_axis``, the NV's orientation from lines at known fields;
* ``finish``: ``nv_finish``, the closed-loop finish with the NV itself;
* ``motion``: ``RotatingNV``, a tumbling NV (rotational diffusion and drift);
* ``tracker``: ``AxisTracker``, the particle filter following a moving axis;
* ``workflow``: the seed paper's Fig. 4 workflow in simulation (``NVExperiment``).

``calibration.nv`` was the spin model's module until 0.3: its names are still here.
"""
from __future__ import annotations

from twin.core.lazy import lazy_names

__getattr__, __dir__, __all__ = lazy_names(__name__, {
    "calibration.nv.spin": ("hamiltonian", "transition_frequencies", "nv_frame", "lines_for_lab_fields",
                            "field_magnitude", "polar_angle", "parallel_perpendicular", "contrast", "lorentzian_dips",
                            "simulate_spectrum", "GAMMA_HZ_PER_T", "D_HZ", "PAPER_D_HZ", "PAPER_PI_HZ", "SX", "SY",
                            "SZ", "CONTRAST_BC_T"),
    "calibration.nv.odmr": ("fit_resonances", "ResonanceFit", "read_spectrum"),
    "calibration.nv.axis": ("fit_nv_axis", "NVFit", "read_nv_points", "angular_error"),
    "calibration.nv.finish": ("nv_finish", "NVFinish"),
    "calibration.nv.motion": ("RotatingNV",),
    "calibration.nv.tracker": ("AxisTracker",),
    "calibration.nv.workflow": ("NVExperiment", "Measurement", "run_adaptive"),
})
