"""The rig: the MJCF plant, the AS5048A encoder, the sequence controller and its gains, the 10 kHz loop (Python and compiled), its tracking metrics."""
