"""Gait matrix and time grid (seed 003, "B. Gait Sequence").

Time is split into N_t slots. Each slot starts with a four-leg support phase
(the CoM shifts toward the next support polygon) and ends with a swing phase in
which the legs that step in that slot are in the air; the plan ends with a
standing phase. The gait matrix is kept per leg and slot, ``swing[j, l] = 1``
when leg l steps in slot j (the paper's T_ij = 1 for the footstep i of leg l in
slot j; a leg's footsteps are in increasing slots by construction).

- walk: one leg per slot in a fixed crawl order that starts with a front leg
  (LF, RH, RF, LH) — a front-first order reached the optimum in measurements
  where hind-first orders lost the margin; the gait matrix is data, so the
  big-M terms of "force zero in swing" and "current foothold" vanish.
- trot: diagonal pairs (LF+RH, RF+LH) alternate, one pair per slot; data too.
- free: the gait matrix is a matrix of binaries chosen by the solver, with N_t
  equal to the walk's slot count (so walk is a special case) and safety rules:
  every leg steps the same number of times; at most two legs per slot, and two
  only as a diagonal pair (never both legs of one side or one end).

Each knot carries the index of the foothold a leg stands on (or lifts off
from): footholds 0..3 are the initial stance, the others are variables.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cvxpy as cp
import numpy as np

from ..plan import LEGS

CRAWL_ORDER = (0, 3, 1, 2)  # LF, RH, RF, LH
TROT_PAIRS = ((0, 3), (1, 2))  # (LF, RH), (RF, LH)
DIAGONAL = {0: 3, 3: 0, 1: 2, 2: 1}
# pairs of legs that must never swing together in the free gait (same side or same end)
FORBIDDEN_PAIRS = ((0, 1), (2, 3), (0, 2), (1, 3))


@dataclass(frozen=True)
class Timing:
    """Phase durations in seconds and knot counts of one model stage."""

    shift_s: float
    swing_s: float
    final_s: float
    shift_knots: int
    swing_knots: int
    final_knots: int
    # the first slot may be cut short (a plan that starts from a state in the middle of a walk):
    # what is left of its support phase and of its swing, and their knots (None: a full slot)
    first_shift_s: float | None = None
    first_swing_s: float | None = None
    first_shift_knots: int | None = None
    first_swing_knots: int | None = None

    def slot_phases(self, j: int) -> tuple[float, int, float, int]:
        """(shift s, shift knots, swing s, swing knots) of slot ``j``."""
        if j == 0 and self.first_shift_s is not None:
            assert self.first_shift_knots is not None and self.first_swing_s is not None
            assert self.first_swing_knots is not None
            return self.first_shift_s, self.first_shift_knots, self.first_swing_s, self.first_swing_knots
        return self.shift_s, self.shift_knots, self.swing_s, self.swing_knots


@dataclass
class Schedule:
    """The time grid of one stage and, for fixed gaits, the gait matrix as data.

    Attributes:
        gait: walk, trot or free.
        n_slots: N_t.
        steps_per_leg: (4,) footsteps of each leg.
        swing_const: (N_t, 4) 0/1 gait matrix for fixed gaits, None for free.
        time: (K,) knot times, s.
        dt: (K-1,) knot intervals, s.
        slot: (K,) slot of each knot (N_t for the final phase).
        in_swing_phase: (K,) knot lies in a swing phase.
        n_footholds: 4 initial + variable footholds.
        foothold_at: (4, K) index of the foothold leg l stands on / lifts off from at knot k.
        foothold_leg: (n_footholds,) the leg owning each foothold.
        foothold_slot: (n_footholds,) slot at whose end the foothold is reached (-1 initial).
        target_foothold: (4, K) foothold the leg is flying to at swing knots (-1 otherwise).
    """

    gait: str
    n_slots: int
    steps_per_leg: np.ndarray
    swing_const: np.ndarray | None
    timing: Timing
    time: np.ndarray
    dt: np.ndarray
    slot: np.ndarray
    in_swing_phase: np.ndarray
    n_footholds: int
    foothold_at: np.ndarray
    foothold_leg: np.ndarray
    foothold_slot: np.ndarray
    target_foothold: np.ndarray
    after: np.ndarray  # (N_t+1, 4) foothold of each leg after slot j-1 (row 0: initial)
    slot_start: np.ndarray  # (N_t+1,) start time of each slot (the last: end of the last swing), s
    phase: int = 0  # the gait cycle's slot that slot 0 is (walk: crawl-order index; trot: pair)

    @property
    def n_knots(self) -> int:
        return int(self.time.shape[0])

    @property
    def fixed(self) -> bool:
        return self.swing_const is not None

    def swing_of_knot(self, swing: np.ndarray | cp.Expression) -> np.ndarray | cp.Expression:
        """(K, 4) 1 where leg l is in the air at knot k, from the slot gait matrix."""
        sel = np.zeros((self.n_knots, self.n_slots))
        idx = np.nonzero(self.in_swing_phase)[0]
        sel[idx, self.slot[idx]] = 1.0
        if isinstance(swing, np.ndarray):
            return sel @ swing
        return sel @ swing


def slot_count(gait: str, footsteps: int) -> int:
    if gait == "trot":
        return footsteps // 2
    return footsteps


def fixed_gait_matrix(gait: str, footsteps: int, phase: int = 0) -> np.ndarray:
    """(N_t, 4) 0/1 gait matrix for walk and trot; slot 0 is slot ``phase`` of the gait cycle."""
    n_slots = slot_count(gait, footsteps)
    m = np.zeros((n_slots, 4))
    for j in range(n_slots):
        if gait == "walk":
            m[j, CRAWL_ORDER[(j + phase) % 4]] = 1
        elif gait == "trot":
            for leg in TROT_PAIRS[(j + phase) % 2]:
                m[j, leg] = 1
        else:
            raise ValueError(gait)
    return m


def make_timing(swing_s: float, shift_s: float, final_s: float, dt: float,
                swing_knots: int | None, first_slot: tuple[float, float] | None = None) -> Timing:
    """Knot counts: with swing_knots None, every phase gets duration/dt knots (fine grid).

    ``first_slot``: (support s, swing s) left of a first slot that starts part way (a
    support phase of 0 s starts the plan in that slot's swing).
    """
    spacing = dt if swing_knots is None else swing_s / swing_knots
    if swing_knots is None:
        n_sw = max(1, round(swing_s / dt))
        n_sh = max(1, round(shift_s / dt))
        n_fi = max(1, round(final_s / dt))
    else:  # coarse grid: about the same spacing everywhere, swing_s / swing_knots
        n_sw = swing_knots
        n_sh = max(1, round(shift_s / spacing))
        n_fi = max(1, round(final_s / spacing))
    first: dict[str, float | int] = {}
    if first_slot is not None:
        f_shift, f_swing = (float(v) for v in first_slot)
        # the first slot's phases have the fine grid's spacing dt, on the coarse grid too: a
        # coarse knot over what is left of a swing would carry the state's velocity unchanged
        # to the touchdown (explicit Euler steps), far from where the motion can be when the
        # feet land at their targets (HyQ trotting, cut mid-swing: no MILP plan at any count).
        # On the fine grid both are multiples of dt (a state taken at a knot of a plan with the same dt)
        k_shift = 0 if f_shift <= 1e-9 else max(1, round(f_shift / dt))
        k_swing = max(1, round(f_swing / dt))
        if swing_knots is None:
            f_shift, f_swing = k_shift * dt, k_swing * dt
        first = {"first_shift_s": f_shift, "first_swing_s": f_swing, "first_shift_knots": k_shift,
                 "first_swing_knots": k_swing}
    return Timing(shift_s=shift_s, swing_s=swing_s, final_s=final_s, shift_knots=n_sh,
                  swing_knots=n_sw, final_knots=n_fi, **first)  # type: ignore[arg-type]


def build_schedule(gait: str, footsteps: int, timing: Timing,
                   swing_matrix: np.ndarray | None = None, phase: int = 0) -> Schedule:
    """Time grid and foothold bookkeeping for a gait.

    ``swing_matrix`` fixes the gait matrix (walk/trot, or a free gait found by the
    MILP and handed to the conic stage); None with gait "free" leaves it to binaries.
    ``phase``: the gait cycle's slot that slot 0 is (a plan from a state mid-walk).
    """
    n_slots = slot_count(gait, footsteps)
    if swing_matrix is None and gait != "free":
        swing_matrix = fixed_gait_matrix(gait, footsteps, phase)
    steps = np.full(4, footsteps // 4) if gait == "free" else None
    if swing_matrix is not None:
        steps = swing_matrix.sum(axis=0).astype(int)
    assert steps is not None

    # knot times
    times: list[float] = []
    slots: list[int] = []
    swing_phase: list[bool] = []
    t = 0.0
    slot_start = []
    for j in range(n_slots):
        slot_start.append(t)
        shift_s, shift_knots, swing_s, swing_knots = timing.slot_phases(j)
        for i in range(shift_knots):
            times.append(t + i * shift_s / shift_knots)
            slots.append(j)
            swing_phase.append(False)
        t += shift_s
        for i in range(swing_knots):
            times.append(t + i * swing_s / swing_knots)
            slots.append(j)
            swing_phase.append(True)
        t += swing_s
    slot_start.append(t)
    for i in range(timing.final_knots + 1):
        times.append(t + i * timing.final_s / timing.final_knots)
        slots.append(n_slots)
        swing_phase.append(False)
    time = np.round(np.array(times), 9)
    k = len(times)
    slot = np.array(slots)
    in_swing = np.array(swing_phase)

    # footholds: 0..3 initial; fixed gait: one per step in slot order; free: one per (leg, slot)
    if swing_matrix is not None:
        owner = [0, 1, 2, 3]
        fslot = [-1, -1, -1, -1]
        after = np.zeros((n_slots + 1, 4), dtype=int)  # foothold after slot j-1 (row j)
        after[0] = [0, 1, 2, 3]
        for j in range(n_slots):
            after[j + 1] = after[j]
            for leg in range(4):
                if swing_matrix[j, leg] > 0.5:
                    owner.append(leg)
                    fslot.append(j)
                    after[j + 1, leg] = len(owner) - 1
    else:
        owner = [0, 1, 2, 3] + [leg for j in range(n_slots) for leg in range(4)]
        fslot = [-1, -1, -1, -1] + [j for j in range(n_slots) for _ in range(4)]
        after = np.zeros((n_slots + 1, 4), dtype=int)
        after[0] = [0, 1, 2, 3]
        for j in range(n_slots):
            after[j + 1] = [4 + 4 * j + leg for leg in range(4)]

    foothold_at = np.zeros((4, k), dtype=int)
    target = np.full((4, k), -1, dtype=int)
    for kk in range(k):
        j = slot[kk]
        foothold_at[:, kk] = after[j]  # stance on the foothold reached before slot j
        if in_swing[kk]:
            for leg in range(4):
                if after[j + 1, leg] != after[j, leg]:
                    target[leg, kk] = after[j + 1, leg]
    return Schedule(
        gait=gait, n_slots=n_slots, steps_per_leg=np.asarray(steps), swing_const=swing_matrix,
        timing=timing, time=time, dt=np.diff(time), slot=slot, in_swing_phase=in_swing,
        n_footholds=len(owner), foothold_at=foothold_at, foothold_leg=np.array(owner),
        foothold_slot=np.array(fslot), target_foothold=target, after=after,
        slot_start=np.round(np.array(slot_start), 9), phase=int(phase),
    )


def add_free_gait(ctx) -> cp.Variable:  # type: ignore[no-untyped-def]
    """Binaries of the free gait matrix and its safety rules; returns swing (N_t, 4)."""
    sch: Schedule = ctx.schedule
    s = cp.Variable((sch.n_slots, 4), boolean=True, name="gait_matrix")
    cons = ctx.constraints
    # each leg steps steps_per_leg times ("each contact location is reached once")
    cons.append(cp.sum(s, axis=0) == sch.steps_per_leg)
    # at most two legs per slot, and only a diagonal pair
    cons.append(cp.sum(s, axis=1) <= 2)
    for a, b in FORBIDDEN_PAIRS:
        cons.append(s[:, a] + s[:, b] <= 1)
    # symmetry breaking: the free gait's first slot moves a front leg (front-first is
    # never worse on the bundled scenes and halves the equivalent orderings)
    cons.append(s[0, 0] + s[0, 1] >= 1)
    ctx.binaries += sch.n_slots * 4
    return s


def pattern_string(swing: np.ndarray) -> str:
    """Compact gait pattern: one group per slot, e.g. ``LF | RH | RF+LH | -``."""
    groups = []
    for row in np.asarray(swing):
        legs = [LEGS[i] for i in range(4) if row[i] > 0.5]
        groups.append("+".join(legs) if legs else "-")
    return " | ".join(groups)


def default_durations(robot_height_m: float, gait: str) -> tuple[float, float]:
    """(swing_s, shift_s) scaled with the pendulum time sqrt(h/g) of the robot.

    The walk's four-leg phase is long enough for the CoM to sway between support
    triangles within the lateral acceleration bound.
    """
    tau = math.sqrt(robot_height_m / 9.81)
    swing = 1.25 * tau
    shift = 2.0 * tau if gait != "trot" else 0.6 * tau
    return swing, shift
