"""Error and warning types shared by every part of quadgen.

The CLI turns a :class:`QuadgenError` into one line on stderr and exit status 2; any other
exception is a bug and keeps its traceback.
"""

import json
import math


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
        shown = "" if value is NO_VALUE else f" = {toml_literal(value)}"
        super().__init__(f"{where}{shown}: {reason}")


def toml_literal(value) -> str:
    """A value as a parameter file writes it (TOML): ``true``, ``"3 m/s"``, ``4``, ``2.0``,
    ``["3 m/s", 0]``; messages show values this way, as the user typed them."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)  # a TOML basic string: the same escapes
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(toml_literal(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{k} = {toml_literal(v)}" for k, v in value.items()) + " }"
    if isinstance(value, float) and not math.isfinite(value):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf")
    return repr(value)


class _NoValue:
    """Marks a key that has no value (missing, or the file as a whole)."""

    def __repr__(self):
        return "<none>"


NO_VALUE = _NoValue()


class QuadgenWarning(UserWarning):
    """Data that disagree with themselves, or a request beyond a stated limit; not fatal."""
