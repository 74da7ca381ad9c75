"""Errors that are the user's to fix: the CLI prints them on one line, no traceback."""

from __future__ import annotations


class UserError(Exception):
    """A mistake in the user's input (a file, a field, a value).

    The message names the file or field and the offending value, so that it can
    be printed alone on one line.
    """
