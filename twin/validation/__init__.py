"""Validation: time alignment, hardware-vs-twin comparison, calibration, motor identification, robustness, Table III, synthetic fixtures."""
