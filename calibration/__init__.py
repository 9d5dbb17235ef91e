"""Calibration: NV/ODMR model, NV orientation fit, Hall-based fit of the twin."""
