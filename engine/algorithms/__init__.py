"""The algorithms TEACHER tunes (stereo, sgbm, analytic, a user's callable) and one builder."""
