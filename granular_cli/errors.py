"""Errors the CLI reports as one line without a traceback.

``InputError``: the user's input (config, checkpoint, data file, CLI argument) is bad; exit code 2.
``SimulationError``: a valid input whose run cannot go on (time step above the stability bound,
blow-up); exit code 3, so that scripts can tell "fix the input" from "the run failed".
"""


class InputError(Exception):
    """Bad input (config, checkpoint, CLI argument). The message names the file, key and problem."""


class ConfigError(InputError):
    """An experiment or sweep file that does not validate; ``lines`` holds one line per problem."""

    def __init__(self, lines: list[str]):
        self.lines = list(lines)
        super().__init__("\n".join(self.lines))


class CheckpointError(InputError):
    """A file that is not a readable granmod checkpoint."""


class SimulationError(RuntimeError):
    """A run that cannot go on (unstable time step, blow-up); the message says why.

    ``cause`` is ``"time step"`` (refused before the run), ``"non-finite"`` or ``"energy"``
    (a blow-up); ``step`` is the MD or strain step at which it was detected (None if before).
    """

    def __init__(self, message: str, cause: str = "", step: int | None = None):
        super().__init__(message)
        self.cause = cause
        self.step = step
