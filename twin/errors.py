"""The one exception type that means "the user gave bad input"."""


class InputError(ValueError):
    """Bad user input: a command line prints its message as one line and exits non-zero.

    The message names what is wrong (the file, the key, the column) so that the
    user can fix it without a traceback.
    """


class SimulationDiverged(InputError):
    """MuJoCo found the plant unstable (NaN, Inf or a huge acceleration): the parameters give no physical run."""
