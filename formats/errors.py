"""One base class for every error a user can cause and fix.

The command line catches `BoreBenchError` once and shows its message, which is one line
naming the file, the field and what was expected, with exit code 1.
"""

from __future__ import annotations


class BoreBenchError(Exception):
    """An error a user can fix; the message is one line naming the file and the field."""


class InputError(BoreBenchError):
    """A file or value given to BoreBench that is missing or not what it should be."""
