"""Error and warning types shared by every part of quadgen.

The CLI turns a :class:`QuadgenError` into one line on stderr and exit status 2; any other
exception is a bug and keeps its traceback.
"""


class QuadgenError(Exception):
    """A user-facing error: bad input, an infeasible request, a failed build step."""


class ParameterError(QuadgenError):
    """A parameter file, or one key of it, is invalid.

    The message names the file, the key and the value, and says what would be valid.
    """

    def __init__(self, source: str, key: str, value, reason: str):
        self.source = source
        self.key = key
        self.value = value
        self.reason = reason
        where = f"{source}: {key}" if key else source
        shown = "" if value is NO_VALUE else f" = {value!r}"
        super().__init__(f"{where}{shown}: {reason}")


class _NoValue:
    """Marks a key that has no value (missing, or the file as a whole)."""

    def __repr__(self):
        return "<none>"


NO_VALUE = _NoValue()


class QuadgenWarning(UserWarning):
    """Data that disagree with themselves, or a request beyond a stated limit; not fatal."""
