"""One twin run: every parameter in one object, the profile driven through the rig and the IMU, kept in memory or written as a run folder."""
