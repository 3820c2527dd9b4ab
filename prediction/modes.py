"""The predictor's modes (`prediction.predictor`), by name alone: a command line or a config checks one
without loading the predictor (and torch)."""

MODES = ("physics", "lstm", "hybrid")
