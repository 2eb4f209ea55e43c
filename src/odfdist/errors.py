"""One error root for odfdist.

Every error that odfdist raises on purpose derives from :class:`OdfdistError`; the
command line catches that (and only that) and prints its message on one line.  Anything
else that escapes is a bug in odfdist, not a usage error, and keeps its traceback.

:class:`InputError` is a bad value given by a user (an option, a file's field, a
message's field); its message names the option or field and the value.  The numerics name a
parameter as a library call wrote it, in backquotes (```lat_deg```: ...); the command line
prints its flag there instead (:mod:`odfdist.cli.flags`).  It is also a
``ValueError`` so that library callers may catch either.
"""

from __future__ import annotations


class OdfdistError(Exception):
    """The root of every error odfdist raises on purpose."""


class InputError(OdfdistError, ValueError):
    """A value given to odfdist is invalid; the message names where it came from and the value."""


class NumericalError(OdfdistError, ArithmeticError):
    """A computation has no valid answer for the given (valid) inputs: no stabilizing solution,
    an unstable closed loop.  The message says which system and why."""
