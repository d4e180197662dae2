"""Problem definition: terrain, robot, start, goal, gait and options.

A :class:`Problem` is everything :func:`planner.plan` needs. Build it with
:func:`make_problem`, which takes what the terrain file's ``task`` says for
every argument you leave out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

from .errors import InvalidInputError
from .robot import Robot, load_robot
from .terrain import Pose2D, Terrain, load_terrain

if TYPE_CHECKING:
    from .body_reference import BodyReference, ContinuedReference
    from .guide import Guide
    from .rejoin import JoinState
    from .state import StartState

GAITS: tuple[str, ...] = ("walk", "trot", "free")


@dataclass(frozen=True)
class Weights:
    """Cost weights of eq. (1)–(3). Each term is summed over knots.

    Attributes:
        com_acceleration: per (m/s²) in the MILP (L1), per (m/s²)² in the conic stage.
        force: per N (L1) / per N² (quadratic), applied to the tangential and normal force.
        margin: reward per N of friction-cone margin α at each knot (enters with a minus sign).
        min_margin: conic stage: reward per N of the smallest α over the plan (the
            robustness of the weakest knot; without it the optimizer lets one stance
            leg go unloaded in walk's three-leg phases, α = 0 there).
        time: per slot index of each step (free gait: finishing early is better).
        goal: per m (L1) / per m² (quadratic) of final CoM distance to the goal.
        goal_yaw: per rad (L1) / rad² of final yaw error.
        angular_momentum: per N·m·s (L1) / (N·m·s)² of angular momentum about the CoM.
    """

    com_acceleration: float = 1.0
    force: float = 1e-4
    margin: float = 2e-3
    min_margin: float = 0.1
    time: float = 0.05
    goal: float = 200.0
    goal_yaw: float = 20.0
    angular_momentum: float = 0.01


@dataclass(frozen=True)
class Options:
    """Planner options. ``None`` means "derive from the robot and the terrain".

    Attributes:
        footsteps: number of footsteps N_f to plan (a multiple of 4 for free gait;
            of 2 for trot). None: estimated from the goal distance and the robot's reach.
        dt: knot spacing of the conic stage and of the plan, seconds.
        swing_duration_s: duration of one swing phase, seconds (None: 1.25·sqrt(h/g)).
        shift_duration_s: four-leg support phase before each swing, seconds
            (None: 2·sqrt(h/g) for walk and free, 0.6·sqrt(h/g) for trot).
        final_duration_s: standing phase at the end, seconds (None: shift duration).
        replan_window_footsteps: a replan with the goal unchanged plans this many footsteps
            and rejoins the previous plan after them (:mod:`planner.rejoin`), when the previous
            plan has more left (0 or None: the whole rest of the plan, always). Tried first; a window
            that gives no verified plan falls back to the whole rest.
        milp_swing_knots: knots per swing phase in the MILP stage (coarse then fine).
        time_limit_s: wall-clock limit for the MILP solve, seconds.
        total_time_limit_s: wall-clock limit for the whole plan or replan, seconds (None, the
            default: none): every MILP and conic solve gets at most the seconds left, no further
            attempt (footstep count, stage-1 round, deviation bounds, a replan's reference or
            fallback) starts once they are spent, and the plan is then ``timeout`` with the
            message saying where the limit was reached (:mod:`planner.deadline`). A torque
            repair starts no round after it. The verification of a plan found in time still
            runs (a plan is never returned unverified), and cvxpy's compilation of a problem
            is not interrupted, so a plan may end a few tenths of a second after the limit. A
            robot replanning while it walks sets it to the time it can wait for an answer.
        milp_improve_s: once the MILP has a plan (the relax-and-round start), at most
            this many more seconds to improve it or prove ``mip_gap``, seconds; None:
            up to ``time_limit_s``. The two-stage plan re-optimizes every continuous
            variable afterwards, so the MILP's job is mainly the integer choices. 2 s:
            measured, the 3 s used before never improved the start of a walk row that
            reached it (Exp. 4, gap_30cm, slope, Go1 stairs and stones), where HiGHS's
            root bound stays weak (the margin reward); 1 s cut Exp. 2 walk before it
            closed (HiGHS needs 1.5 s there) and its plan's margin fell from 97 to 9 N.
        milp_stall_s: once the MILP has a plan, stop when HiGHS has found no better one for
            this many seconds, s (None, the default: no such stop). Measured on the paper rows:
            1 s ends Exp. 4 walk, trot and free 0.6–1.2 s sooner with the same plans (HiGHS never
            improves their start), but stopped Exp. 2 before its better plan in one run of three
            (its margin 76 → 3 N); 1.5 s saved next to nothing (HiGHS reports the start again as
            an improving solution after presolve). Off by default, for the plans' sake. When set,
            stage 2 does not run beside HiGHS's search (the stall check is a Python callback
            that needs the planner's thread; see :func:`planner.highs_milp.solve_milp`).
        milp_stop_with_stage2: when stage 2 for the MIP start runs beside HiGHS's search
            (two cores, no ``milp_stall_s``), the search stops once that stage 2 has ended
            (within ``milp_improve_s`` still); when HiGHS has bettered the start by then, its
            incumbent gets a stage 2 of its own and the plan is the one of the two with the
            lower conic objective (``stats.milp_plan_from``: "start" or "search", with
            ``objective_conic_start`` and ``objective_conic_search``). Measured over 154 plans
            (the paper rows and the three sets of ``benchmarks/capability_sweep.py``, 2026-12-24):
            in 60 HiGHS never bettered its start and the plan waited up to ``milp_improve_s``
            for it; in 15 it did, and the two stage-2 plans (before any torque repair) compare:
            HiGHS's worse in 6 (conic objective up to 2.2 higher), equal in 3, better in 6 (up
            to 1.6 lower), 4 of which HiGHS found after the start's stage 2 had ended, the plans
            this stop forgoes. False: the search runs for ``milp_improve_s`` and its
            incumbent's plan is the plan.
        mip_gap: relative MIP gap at which HiGHS stops.
        mip_abs_gap: absolute MIP gap (objective units) at which HiGHS stops; the
            objective mixes rewards and costs and can be near zero, where a relative
            gap alone never closes.
        goal_tolerance_m: the final CoM must be within this distance of the goal (x, y).
        max_yaw_step_rad: largest change of the yaw deviation per slot, rad.
        max_yaw_deviation_rad: largest deviation of the body yaw from the reference yaw
            (:mod:`planner.body_reference`), rad; the kinematic polytopes shrink by the
            rotation it allows. With both deviation bounds at their defaults, a route whose
            widest gap is more than a foot's stride at them is planned with 0.02 rad each and
            the long-stride polytopes (:data:`planner.solve.WIDE_STEP_YAW_DEVIATION_RAD`,
            ``stats.deviation_bounds``), and so is a problem the MILP proves has no plan at
            the defaults.
        max_tilt_deviation_rad: largest deviation of the body roll and pitch from the
            reference (conic stage), rad: the body may sway about the reference so that
            its angular momentum is that of its own rotation; the polytopes shrink by
            the linearization error it allows.
        long_stride: constrain the feet to the long-stride reach polytopes
            (:attr:`planner.robot.Robot.stride_polytopes`: HyQ 0.72 m along x at the nominal
            height, against 0.50 m; little vertical room at their ends, so worse on stairs)
            instead of the standard ones. Set with the small deviation bounds for a route
            across a wide gap (see ``max_yaw_deviation_rad``).
        tilt_acceleration_rad_s2: bound on the angular acceleration of that sway, rad/s² (None:
            none). Long courses set it (:data:`planner.long_course.WINDOW_TILT_ACCELERATION_RAD_S2`)
            so that the sway's rate does not reverse between two knots where windows are joined.
        swing_height_m: apex of a swing above the higher of lift-off and touch-down
            (None: 0.25 × nominal CoM height).
        torque_limit_fraction: fraction of the URDF effort limit the approximate
            torque constraint J*ᵀλ ≤ τ_max may use (the exact torques at IK
            configurations differ from the nominal-Jacobian estimate).
        payload_kg: extra mass carried at the CoM, kg (changes gravity load and torques).
        scp_iterations: maximum sequential linearizations of the bilinear angular
            dynamics in the conic stage.
        milp_angular: angular dynamics in the MILP stage: "none" (left to the conic
            stage, the default: measured faster at equal plan quality, see the README)
            or "mccormick" (McCormick envelopes of every lever × force product, bounds
            from the kinematic boxes and the force limits; fixed gaits only).
        verify: run the independent verifier on the result.
        weights: cost weights.
    """

    footsteps: int | None = None
    dt: float = 0.05
    swing_duration_s: float | None = None
    shift_duration_s: float | None = None
    final_duration_s: float | None = None
    milp_swing_knots: int = 1
    time_limit_s: float = 30.0
    total_time_limit_s: float | None = None
    replan_window_footsteps: int | None = 4
    milp_improve_s: float | None = 2.0
    milp_stall_s: float | None = None
    milp_stop_with_stage2: bool = True
    mip_gap: float = 1e-2
    mip_abs_gap: float = 0.1
    goal_tolerance_m: float = 0.03
    max_yaw_step_rad: float = math.pi / 8
    max_yaw_deviation_rad: float = 0.1
    max_tilt_deviation_rad: float = 0.05
    long_stride: bool = False
    tilt_acceleration_rad_s2: float | None = None
    swing_height_m: float | None = None
    torque_limit_fraction: float = 0.9
    payload_kg: float = 0.0
    scp_iterations: int = 8
    milp_angular: str = "none"
    verify: bool = True
    weights: Weights = field(default_factory=Weights)


@dataclass(frozen=True)
class Problem:
    """One planning query.

    Attributes:
        terrain: validated terrain.
        robot: robot model from its URDF.
        start: start pose of the CoM (x, y metres; yaw rad); the robot stands in its
            nominal stance there.
        goal: goal pose of the CoM.
        gait: "walk", "trot" or "free".
        options: planner options.
        start_state: the robot's state to plan from (:class:`planner.state.StartState`;
            None: standing at rest in the nominal stance at ``start``). With a state,
            ``start`` is its CoM position and yaw.
        reference: the body's reference pose over time (a
            :class:`planner.body_reference.BodyReference` whose ``time_s`` starts at 0; None:
            computed from the terrain, the start and the goal). Replanning passes the previous
            plan's reference from the cut on (a :class:`planner.body_reference.ContinuedReference`,
            which the plan starts at the state's deviation from), or its orientation for a plan
            file without one. A :class:`planner.guide.Guide` (anything with a
            ``reference(times_s, motion_end_s)`` method) is stretched to the plan's motion.
        surface_ids: the surfaces the footsteps may use (None: every surface); a guide path
            prunes the candidates to the surfaces its legs reach near the route.
        end_state: the state the plan ends in instead of at rest at the goal (a
            :class:`planner.rejoin.JoinState`; conic stage only): a replan that rejoins the
            previous plan (see :mod:`planner.rejoin`).
        start_seam: the plan is a window of a longer plan, kept after another from its knot 0 on
            (:mod:`planner.long_course`): knot 0's I ω is tied by the forward difference to knot 1
            (the stitched plan's central difference there mixes both windows), not taken as the
            start state's own angular velocity.
    """

    terrain: Terrain
    robot: Robot
    start: Pose2D
    goal: Pose2D
    gait: str
    options: Options
    start_state: StartState | None = None
    reference: BodyReference | Guide | ContinuedReference | None = None
    surface_ids: frozenset[str] | None = None
    end_state: JoinState | None = None
    start_seam: bool = False

    def start_record(self) -> dict[str, Any]:
        """The plan's ``start`` field: CoM xy and yaw, and the state planned from (if any)."""
        out: dict[str, Any] = {"xy": list(self.start.xy), "yaw": self.start.yaw}
        if self.start_state is not None:
            out["state"] = self.start_state.to_dict()
        return out

    def with_options(self, **changes: Any) -> Problem:
        return replace(self, options=replace(self.options, **changes))

    def __repr__(self) -> str:
        return (f"Problem(terrain={self.terrain.name!r}, robot={self.robot.name!r}, "
                f"gait={self.gait!r}, start={self.start.xy}, goal={self.goal.xy}, "
                f"footsteps={self.options.footsteps}, from_state={self.start_state is not None})")


def _pose(value: Any, field_name: str) -> Pose2D:
    if isinstance(value, Pose2D):
        pose = value
    else:
        try:
            if isinstance(value, dict):
                xy = value["xy"]
                yaw = value.get("yaw", 0.0)
            else:
                seq = list(value)
                xy, yaw = seq[:2], (seq[2] if len(seq) > 2 else 0.0)
            pose = Pose2D(xy=(float(xy[0]), float(xy[1])), yaw=float(yaw))
        except (KeyError, TypeError, ValueError, IndexError):
            raise InvalidInputError("<arguments>", field_name,
                                    "expected (x, y[, yaw]) or {\"xy\": [x, y], \"yaw\": yaw}") from None
    if not all(math.isfinite(v) for v in (*pose.xy, pose.yaw)):
        raise InvalidInputError("<arguments>", field_name, "contains NaN or infinite values")
    return pose


def make_problem(
    terrain: Terrain | str,
    robot: Robot | str | None = None,
    start: Any = None,
    goal: Any = None,
    gait: str | None = None,
    options: Options | None = None,
    start_state: Any = None,
    reference: BodyReference | None = None,
    **option_overrides: Any,
) -> Problem:
    """Build a Problem; missing pieces come from the terrain's ``task``.

    Args:
        terrain: a Terrain, a terrain file path or a bundled terrain name.
        robot: a Robot, "hyq", "go1" or a robot TOML path (default: the task's robot).
        start, goal: Pose2D, (x, y[, yaw]) or {"xy": [x, y], "yaw": yaw}.
        gait: "walk", "trot" or "free" (default: the task's gait, else "walk").
        options: Options; keyword overrides are applied on top (e.g. footsteps=8).
        start_state: plan from this state (a :class:`planner.state.StartState` or its dict
            form; walk and trot); ``start`` is then taken from it.
        reference: the body's reference pose over time (see :class:`Problem`).
    """
    terr = terrain if isinstance(terrain, Terrain) else load_terrain(terrain)
    task = terr.task
    robot_ref = robot if robot is not None else (task.robot if task and task.robot else None)
    if robot_ref is None:
        raise InvalidInputError(terr.source, "task.robot", "no robot given and the terrain's task names none")
    rob = robot_ref if isinstance(robot_ref, Robot) else load_robot(robot_ref)
    start_v = start if start is not None else (task.start if task else None)
    goal_v = goal if goal is not None else (task.goal if task else None)
    if start_v is None:
        raise InvalidInputError(terr.source, "task.start", "no start given and the terrain's task has none")
    if goal_v is None:
        raise InvalidInputError(terr.source, "task.goal", "no goal given and the terrain's task has none")
    g = gait if gait is not None else (task.gait if task and task.gait else "walk")
    if g not in GAITS:
        raise InvalidInputError("<arguments>", "gait", f"{g!r} is not one of {', '.join(GAITS)}")
    opts = options or Options()
    if task and task.footsteps and opts.footsteps is None and "footsteps" not in option_overrides:
        opts = replace(opts, footsteps=task.footsteps)
    if option_overrides:
        unknown = set(option_overrides) - set(Options.__dataclass_fields__)
        if unknown:
            raise InvalidInputError("<arguments>", ", ".join(sorted(unknown)), "unknown option")
        opts = replace(opts, **option_overrides)
    _check_options(opts, g)
    state = None
    if start_state is not None:
        from .state import start_state_from

        state = start_state_from(start_state, g)
        start_v = Pose2D(xy=(state.com_m[0], state.com_m[1]), yaw=state.yaw_rad)
    return Problem(terrain=terr, robot=rob, start=_pose(start_v, "start"), goal=_pose(goal_v, "goal"),
                   gait=g, options=opts, start_state=state, reference=reference)


def _check_options(o: Options, gait: str) -> None:
    def bad(name: str, why: str) -> None:
        raise InvalidInputError("<options>", name, why)

    if o.footsteps is not None:
        if int(o.footsteps) != o.footsteps or o.footsteps < 1:
            bad("footsteps", f"must be a positive integer, got {o.footsteps}")
        if o.footsteps > 64:
            bad("footsteps", f"{o.footsteps} is more than the supported 64 per plan; plan in pieces")
        if gait == "trot" and o.footsteps % 2:
            bad("footsteps", f"trot moves legs in pairs: use an even number, got {o.footsteps}")
        if gait == "free" and o.footsteps % 4:
            bad("footsteps", "free gait plans the same number of steps per leg: "
                f"use a multiple of 4, got {o.footsteps}")
    for name in ("dt", "time_limit_s", "goal_tolerance_m", "max_yaw_step_rad", "max_yaw_deviation_rad",
                 "torque_limit_fraction"):
        v = getattr(o, name)
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            bad(name, f"must be a positive finite number, got {v!r}")
    if not 0.005 <= o.dt <= 0.2:
        bad("dt", f"{o.dt} s is outside the supported 0.005–0.2 s")
    if o.total_time_limit_s is not None and not (isinstance(o.total_time_limit_s, (int, float))
                                                 and math.isfinite(o.total_time_limit_s) and o.total_time_limit_s > 0):
        bad("total_time_limit_s", f"must be a positive number of seconds or None, got {o.total_time_limit_s!r}")
    w = o.replan_window_footsteps
    if w is not None and not (isinstance(w, int) and not isinstance(w, bool) and (w == 0 or w >= 4)):
        bad("replan_window_footsteps", f"must be a whole number of footsteps, at least 4 (0 or None: replan the "
            f"whole rest), got {w!r}")
    if o.tilt_acceleration_rad_s2 is not None and not (math.isfinite(o.tilt_acceleration_rad_s2)
                                                       and o.tilt_acceleration_rad_s2 > 0):
        bad("tilt_acceleration_rad_s2",
            f"must be a positive number of rad/s² or None, got {o.tilt_acceleration_rad_s2!r}")
    if not (math.isfinite(o.max_tilt_deviation_rad) and 0 <= o.max_tilt_deviation_rad <= 0.2):
        bad("max_tilt_deviation_rad", f"must be in [0, 0.2] rad, got {o.max_tilt_deviation_rad}")
    if o.max_yaw_deviation_rad > 0.5:
        bad("max_yaw_deviation_rad", f"{o.max_yaw_deviation_rad} rad is more than the supported 0.5 rad")
    if not isinstance(o.long_stride, bool):
        bad("long_stride", f"must be true or false, got {o.long_stride!r}")
    if not 0 <= o.mip_gap < 1:
        bad("mip_gap", f"must be in [0, 1), got {o.mip_gap}")
    if o.milp_swing_knots < 1:
        bad("milp_swing_knots", "must be at least 1")
    if o.milp_improve_s is not None and not (math.isfinite(o.milp_improve_s) and o.milp_improve_s > 0):
        bad("milp_improve_s", f"must be a positive number of seconds or None, got {o.milp_improve_s!r}")
    if o.milp_stall_s is not None and not (math.isfinite(o.milp_stall_s) and o.milp_stall_s > 0):
        bad("milp_stall_s", f"must be a positive number of seconds or None, got {o.milp_stall_s!r}")
    if not isinstance(o.milp_stop_with_stage2, bool):
        bad("milp_stop_with_stage2", f"must be true or false, got {o.milp_stop_with_stage2!r}")
    if o.milp_angular not in ("none", "mccormick"):
        bad("milp_angular", f"must be 'none' or 'mccormick', got {o.milp_angular!r}")
    if o.milp_angular == "mccormick" and gait == "free":
        bad("milp_angular", "McCormick angular dynamics are built for fixed gaits (walk, trot) only")
    if o.payload_kg < 0 or not math.isfinite(o.payload_kg):
        bad("payload_kg", f"must be >= 0, got {o.payload_kg}")
    for name in ("swing_duration_s", "shift_duration_s", "final_duration_s", "swing_height_m"):
        v = getattr(o, name)
        if v is not None and not (math.isfinite(v) and v > 0):
            bad(name, f"must be positive, got {v}")
