"""Components: what lattune re-simulates in closed loop, one module per controller or planner.

A component names its parameters, its state and its step, and carries a reference
implementation that its compiled kernel is checked against.
"""
