"""The one exception the stereo package raises for input a user can fix."""

from __future__ import annotations


class StereoInputError(ValueError):
    """Unusable input: an unreadable or mismatched image, bad ground truth, a bad option.

    The message is one line naming the file (or option) and what to do about it.
    """
