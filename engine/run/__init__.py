"""One run from seeds to Selected: the tuning loop, its plan of stages, resume by replay."""
