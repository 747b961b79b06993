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


class Terminated(KeyboardInterrupt):
    """SIGTERM, SIGHUP or SIGINT: the run ends as if interrupted from the keyboard (resumable)."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


# Termination signals received while a command runs.  The command line's handler raises
# Terminated wherever the signal lands; where the code there swallows it (an extension
# that clears the error it finds, say), the run loop raises it again before its next
# step (engine/run/tuning.py), so a signal always ends the run.
PENDING_SIGNALS: list[int] = []
