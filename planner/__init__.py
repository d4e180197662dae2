"""gaitplan: simultaneous contact, gait and motion planning for quadrupeds.

A mixed-integer convex program after Aceituno-Cabezas et al. (RA-L 2018),
solved with HiGHS (MILP stage) and Clarabel (conic stage), checked by an
independent verifier.
"""

__version__ = "0.1.0"
