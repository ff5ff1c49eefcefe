"""The errors flowahead reports to a user as one ``error: ...`` line (see docs/architecture.md).

Only these classes are user errors: they are raised where an input (a file, an option, a
setting, a data array) is checked, and their message names the problem. The command line
prints any other exception with its traceback, as the bug it is.
"""


class FlowaheadError(Exception):
    """Base class for every error flowahead reports to a user."""


class InvalidParameterError(FlowaheadError, ValueError):
    """An option or setting has an impossible value (the message names it and the choices).

    >>> raise InvalidParameterError("grid must be COLSxROWS, got 'x'")
    Traceback (most recent call last):
    ...
    flowahead.errors.InvalidParameterError: grid must be COLSxROWS, got 'x'
    """


class DataError(FlowaheadError, ValueError):
    """Input data cannot be used: NaN where numbers are needed, a dimension mismatch."""


class RecordingError(FlowaheadError, ValueError):
    """A Recording file is missing, malformed or inconsistent (the message names the dataset)."""


class BagError(FlowaheadError, ValueError):
    """A ROS bag cannot be imported (missing topic, unknown encoding, truncated file)."""


class TubError(FlowaheadError, ValueError):
    """A donkeycar tub cannot be imported (missing manifest, bad catalog line, missing image)."""


class InputNotFoundError(FlowaheadError, FileNotFoundError):
    """An input file (an image, a ``.flo`` file, a model) does not exist; the message names it.

    It is a FileNotFoundError too, so ``except FileNotFoundError`` still catches it.
    """


class RecordingNotFoundError(RecordingError, InputNotFoundError):
    """A Recording file does not exist (``recording not found: PATH``).

    >>> err = RecordingNotFoundError("recording not found: run.h5")
    >>> isinstance(err, RecordingError), isinstance(err, FileNotFoundError)
    (True, True)
    """
