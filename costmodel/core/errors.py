"""Errors that Terrex raises for bad input.

Every error a user can cause (a malformed file, a map that does not fit a model, an unknown
robot) is a :class:`TerrexError`. The CLI prints its message on one line and exits non-zero;
the service turns it into a 4xx problem-details response. Anything else is a bug.
"""


class TerrexError(Exception):
    """Bad input from the user: the message says what is wrong and where."""


class FormatError(TerrexError):
    """A file or payload that does not follow the documented format."""


class MapError(TerrexError):
    """A map that is malformed or does not fit what is asked of it."""


class NoTrainingSamples(TerrexError):
    """Runs that give a training not one usable sample window (every pose's window leaves the map
    or sees too many unknown cells): :func:`no_training_samples` words it."""


def no_training_samples(runs: int, dropped: object, what: str = "run(s)") -> NoTrainingSamples:
    """The error of ``runs`` runs (``what`` they are) whose samples were all ``dropped`` (by kind)."""
    return NoTrainingSamples(f"no usable training samples in {runs} {what} (dropped: {dropped}); "
                             "check the maps cover the trajectories")


class ModelError(TerrexError):
    """A model artifact that is malformed, untrusted or does not fit the input."""
