"""Calibration: NV/ODMR model, NV orientation fit, Hall-based fit of the twin, a scene's registration to the real
table from touched points (``registration``)."""
