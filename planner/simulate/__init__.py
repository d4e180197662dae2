"""Physics rollouts of plans: MuJoCo, a whole-body controller, a tracking report.

``simulate(plan, terrain, robot) -> Report``; see :mod:`planner.simulate.rollout`,
:mod:`planner.simulate.model` (the MuJoCo model), :mod:`planner.simulate.reference`
(the plan at the control rate) and :mod:`planner.wbc` (the controller).
"""

from planner.simulate.rollout import Report, simulate

__all__ = ["Report", "simulate"]
