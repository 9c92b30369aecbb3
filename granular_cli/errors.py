"""Errors caused by the user's input. The CLI prints their message as one line and exits 2."""


class InputError(Exception):
    """Bad input (config, checkpoint, CLI argument). The message names the file, key and problem."""


class ConfigError(InputError):
    """An experiment or sweep file that does not validate; ``lines`` holds one line per problem."""

    def __init__(self, lines: list[str]):
        self.lines = list(lines)
        super().__init__("\n".join(self.lines))


class CheckpointError(InputError):
    """A file that is not a readable granmod checkpoint."""
