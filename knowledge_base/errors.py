"""Errors a user can cause and fix, each carrying the exit status the CLI uses.

A TeacherError's message is one line that names the offending thing and says
what to do; the command line prints it without a traceback.
"""

from __future__ import annotations


class TeacherError(Exception):
    """A problem the user can fix; exit status 1 (runtime)."""

    exit_status = 1


class UsageError(TeacherError):
    """A bad argument, file or value given by the user; exit status 2."""

    exit_status = 2
