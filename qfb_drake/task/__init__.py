"""The task: the desired path, its placement relative to the hand's start, and the search for
a start pose from which the whole task is feasible."""
