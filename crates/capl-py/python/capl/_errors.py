"""The exceptions capl raises. Every one carries the Rust message, which names the argument,
field, file or sample and says what to do."""


class Error(Exception):
    """Base of every capl error."""


class InputError(Error, ValueError):
    """Bad input: a shape, dtype, NaN or infinite value, option, or a robot mismatch."""


class DataError(Error):
    """A file that cannot be read, decoded or written (a corrupted or foreign recording, a
    model file of another format or version)."""


class FitError(Error):
    """The data do not determine the model (too few samples, no excitation, no clear
    eigenvalue gap, rank-deficient normal equations)."""


class RoundNeeded(InputError):
    """Statistics files lack a round (a pass over the recordings) the task takes: map each
    recording again with `recording_stats(..., after=files)`, then merge all rounds' files."""
