"""Ways in besides the command line: the Gymnasium environment (:mod:`.gym`)."""
