"""The synthetic cameras' modes (`sim.cameras`, the fidelities of DESIGN.md), by name alone: a command line
or a config checks one without loading the cameras."""

MODES = ("projected", "drawn", "rendered")
