"""Data for filter work: datasets of many runs, the baseline filters, exports for ROS 2 (MCAP) and MATLAB (.mat)."""
