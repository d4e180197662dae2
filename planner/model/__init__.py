"""The mixed-integer convex model, one module per constraint family.

``assemble.build_model`` puts them together in the order of the paper's
equations; the solver driver (``planner.solve``) runs it in two stages.
"""
