"""The exception types a command turns into one line: bad input, and an installation that cannot work."""


class InputError(ValueError):
    """Bad user input: a command line prints its message as one line and exits non-zero.

    The message names what is wrong (the file, the key, the column) so that the
    user can fix it without a traceback.
    """


class SimulationDiverged(InputError):
    """MuJoCo found the plant unstable (NaN, Inf or a huge acceleration): the parameters give no physical run."""


class LeftEnvelope(SimulationDiverged):
    """The rotor left the rig's envelope mid-run (past the encoder's one turn, or a NaN state): no run to keep."""


class BrokenInstall(ImportError):
    """The Python environment cannot run twin (a MuJoCo of another major version unpacked over mujoco-core, ...).

    Raised when twin is imported (twin/install_check.py), with the one line
    that names the versions found and the command that repairs them.
    """
