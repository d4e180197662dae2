"""Physics rollouts of plans: MuJoCo, a whole-body controller, a tracking report.

``simulate(plan, terrain, robot) -> Report``; see :mod:`planner.simulate.rollout`,
:mod:`planner.simulate.model` (the MuJoCo model), :mod:`planner.simulate.reference`
(the plan at the control rate), :mod:`planner.simulate.render` (frames, video) and
:mod:`planner.wbc` (the controller).

MuJoCo picks its OpenGL backend for offscreen rendering once, when it is first
imported, from ``MUJOCO_GL``. When that is not set, this package sets it before
importing MuJoCo: ``egl`` if the EGL library is installed, else ``osmesa`` if
OSMesa is, else nothing (rendering then needs a display). Physics never needs it.
"""

import ctypes.util
import os
import sys

if "mujoco" not in sys.modules and not os.environ.get("MUJOCO_GL") and sys.platform.startswith("linux"):
    if ctypes.util.find_library("EGL"):
        os.environ["MUJOCO_GL"] = "egl"
    elif ctypes.util.find_library("OSMesa"):
        os.environ["MUJOCO_GL"] = "osmesa"
GL_BACKEND = os.environ.get("MUJOCO_GL", "").lower().strip()
"""The OpenGL backend MuJoCo was imported with ('' = its default, GLFW, which needs a display)."""

from planner.simulate.rollout import Report, simulate  # noqa: E402

__all__ = ["GL_BACKEND", "Report", "simulate"]
