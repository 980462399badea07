"""The Drake LeafSystems: thin wrappers over the algorithm packages (ports, state in the
Context, the call into the package)."""

POLL_PERIOD = 0.01  # s: how often perception, imagination and the planner look for new input
# A periodic update that finds nothing new returns EventStatus.DidNothing(): the Simulator
# then neither copies that system's state back nor invalidates what is computed from it (the
# same state either way, at a fraction of the cost of each of the hundreds of polls a
# simulated second; test_systems: test_polls_that_find_nothing_new_change_no_state,
# test_perception: test_perception_system_captures_on_request).
