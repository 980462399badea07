"""The Drake LeafSystems: thin wrappers over the algorithm packages (ports, state in the
Context, the call into the package)."""

POLL_PERIOD = 0.01  # s: how often perception, imagination and the planner look for new input
