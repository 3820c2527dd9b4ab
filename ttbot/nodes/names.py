"""The nodes of the loop, in the order a frame passes through them (`ttbot.nodes`), by name alone: a
command line checks one without loading a node or its config."""

NODE_NAMES = ("perception", "predictor", "planner")
