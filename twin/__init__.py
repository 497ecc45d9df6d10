"""twin: a MuJoCo digital twin of the single-actuator pitch/roll wave simulator.

The pipeline (docs/design.md): waves -> ship model -> 10 ms motion profile ->
sequence controller at 10 kHz -> MuJoCo plant with encoder and IMU -> run folder.
Each stage is a module of its own; the numerics import no I/O or plotting.
"""

__version__ = "0.1.0"
