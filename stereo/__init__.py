"""The multi-channel edgel stereo matcher under tuning (thesis 5.1).

Usable alone: it imports nothing else of TEACHER's.
"""
