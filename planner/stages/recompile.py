"""Stage 2's problem compiled once, then re-solved with only its Parameter rows compiled again.

The sequential linearization (:func:`planner.stages.conic.run_scp`) changes nothing but cvxpy
Parameters between its solves: the linearization point of the angular dynamics and the trust
region (:func:`planner.model.dynamics.add_angular_dynamics`). Compiling the whole problem again
for every solve costs 0.15–0.3 s on the paper rows, as much as Clarabel's solve on a trot. The
model is DPP-compliant, but cvxpy's DPP path takes over a minute to compile it (14,000
Parameter numbers), so every solve compiles it with the numbers in place (``ignore_dpp``).

:class:`PartialRecompile` compiles the whole problem for its first solve, as before. For each
later solve it compiles a problem of the constraints that hold Parameters alone (those rows are
a few percent of the problem; their compile takes a fifth of the time) and writes their rows,
with the new numbers, into the Clarabel matrices of the first compile; everything else in
those matrices does not depend on a Parameter and stays as it was. The rows and columns are
mapped through cvxpy's own bookkeeping (the constraint-id map of the solving chain and the
variable offsets of its cone-matrix stuffing). The map is checked once, on the second solve:
compiled alone with the first solve's numbers, the Parameter constraints must give, entry for
entry, the rows the full compile holds (one more compile of those rows; a plan whose first
linearization is its last, most walks, pays nothing). If they do not (or the problem has Parameters outside
its constraints), every solve compiles the whole problem, as cvxpy would, and
:attr:`PartialRecompile.full_compile_reason` says why.
"""

from __future__ import annotations

import time
from typing import Any

import cvxpy as cp
import numpy as np
import scipy.sparse as sp
from cvxpy.reductions.dcp2cone.cone_matrix_stuffing import ConeMatrixStuffing
from cvxpy.reductions.solvers.conic_solvers.clarabel_conif import CLARABEL

from .. import deadline

SOLVER = "CLARABEL"
MAP_CHECK_ATOL = 1e-12  # the Parameter rows compiled alone against the full compile (entries are O(1e3) at most)


def _reason(exc: Exception) -> str:
    return str(exc) if isinstance(exc, LookupError) else f"{type(exc).__name__}: {exc}"


def _stuffing_offsets(chain: Any, inverse: list[Any]) -> tuple[dict[int, int], dict[int, int]]:
    """(variable id → column offset, variable id → size) of the chain's cone-matrix stuffing."""
    for reduction, inv in zip(chain.reductions, inverse, strict=True):
        if isinstance(reduction, ConeMatrixStuffing):
            sizes = {vid: int(np.prod(shape)) for vid, shape in inv.var_shapes.items()}
            return dict(inv.var_offsets), sizes
    raise LookupError("the solving chain has no cone-matrix stuffing")


def _row_offsets(chain: Any, inverse: list[Any], constraints: list[Any]) -> list[tuple[int, int]]:
    """(first row, rows) in Clarabel's A of each of ``constraints`` (original cvxpy constraints).

    Clarabel's rows are the equality constraints in order, then the cone constraints in order
    (nonnegative orthant first), each over its size; an original constraint maps to its final
    one through the chain's constraint-id map.
    """
    solver_inverse = inverse[-1]
    offsets: dict[int, tuple[int, int]] = {}
    row = 0
    for con in list(solver_inverse[CLARABEL.EQ_CONSTR]) + list(solver_inverse[CLARABEL.NEQ_CONSTR]):
        offsets[con.id] = (row, int(con.size))
        row += int(con.size)
    final = chain.compose_constr_id_map()
    out = []
    for con in constraints:
        fid = final.get(con.id, con.id)
        if fid not in offsets:
            raise LookupError(f"constraint {con.id} has no rows in the compiled problem")
        out.append(offsets[fid])
    return out


class PartialRecompile:
    """A cvxpy problem solved repeatedly by Clarabel as its Parameter values change.

    Attributes:
        problem: the cvxpy problem (its variables and status are set by :meth:`solve`, as by
            ``problem.solve``).
        solver_opts: Clarabel settings of every solve.
        compile_s: compile seconds of the last :meth:`solve` (the whole problem, or its
            Parameter rows).
        partial_solves: solves that compiled only the Parameter rows.
        full_compile_reason: why every solve compiles the whole problem, or "" when it does not.
    """

    def __init__(self, problem: cp.Problem, solver_opts: dict[str, Any]) -> None:
        self.problem = problem
        self.solver_opts = dict(solver_opts)
        self.compile_s = 0.0
        self.partial_solves = 0
        self.full_compile_reason = ""
        self._param_cons = [c for c in problem.constraints if c.parameters()]
        if problem.objective.parameters():
            self.full_compile_reason = "the objective holds Parameters"
        elif not self._param_cons:
            self.full_compile_reason = "no constraint holds a Parameter"
        self._compiled: tuple[dict[str, Any], Any, list[Any]] | None = None
        self._first_values: dict[int, np.ndarray] = {}
        self._map: tuple[np.ndarray, np.ndarray, sp.csc_matrix, np.ndarray] | None = None

    # -- compiling ---------------------------------------------------------------------------
    def _full_compile(self) -> tuple[dict[str, Any], Any, list[Any]]:
        t0 = time.perf_counter()
        compiled = self.problem.get_problem_data(solver=SOLVER, ignore_dpp=True, solver_opts=self.solver_opts)
        self.compile_s = time.perf_counter() - t0
        return compiled

    def _compile_param_rows(self) -> tuple[sp.coo_matrix, np.ndarray, Any, list[Any]]:
        """Clarabel's (A, b) of the Parameter constraints alone, at the Parameters' values."""
        alone = cp.Problem(cp.Minimize(0), self._param_cons)
        data, chain, inverse = alone.get_problem_data(solver=SOLVER, ignore_dpp=True)
        return sp.coo_matrix(data["A"]), np.asarray(data["b"], float), chain, inverse

    def _build_map(self) -> None:
        """Map the Parameter rows into the full compile, checked against it at the first values.

        The Parameters hold the next solve's values by now: the first solve's are set for the
        check and the current ones restored after it.
        """
        assert self._compiled is not None
        data, chain, inverse = self._compiled
        params = {p.id: p for c in self._param_cons for p in c.parameters()}
        now = {pid: p.value for pid, p in params.items()}
        try:
            for pid, value in self._first_values.items():
                params[pid].value = value
            a_rows, b_rows, small_chain, small_inverse = self._compile_param_rows()
        finally:
            for pid, value in now.items():
                params[pid].value = value
        big_cols, _ = _stuffing_offsets(chain, inverse)
        small_cols, small_sizes = _stuffing_offsets(small_chain, small_inverse)
        colmap = np.full(a_rows.shape[1], -1, dtype=np.int64)
        for vid, offset in small_cols.items():
            if vid not in big_cols:
                raise LookupError(f"variable {vid} of a Parameter constraint is not in the compiled problem")
            n = small_sizes[vid]
            colmap[offset:offset + n] = big_cols[vid] + np.arange(n)
        rowmap = np.full(a_rows.shape[0], -1, dtype=np.int64)
        small_rows = _row_offsets(small_chain, small_inverse, self._param_cons)
        big_rows = _row_offsets(chain, inverse, self._param_cons)
        for (s0, n), (b0, m) in zip(small_rows, big_rows, strict=True):
            if n != m:
                raise LookupError(f"a Parameter constraint has {n} rows alone and {m} in the problem")
            rowmap[s0:s0 + n] = b0 + np.arange(n)
        a_full = sp.csc_matrix(data["A"])
        if (np.any(colmap < 0) or np.any(rowmap < 0) or len(np.unique(rowmap)) != len(rowmap)
                or np.any(colmap >= a_full.shape[1]) or np.any(rowmap >= a_full.shape[0])):
            raise LookupError("the Parameter rows do not map one to one into the compiled problem")
        b_full = np.asarray(data["b"], float)
        keep = np.ones(a_full.shape[0])
        keep[rowmap] = 0.0
        a_static = sp.csc_matrix(sp.diags(keep) @ a_full)
        a_static.eliminate_zeros()
        b_static = b_full * keep
        rebuilt = a_static + self._place(a_rows, rowmap, colmap, a_full.shape)
        b_rebuilt = b_static.copy()
        b_rebuilt[rowmap] = b_rows
        err = max(float(abs(rebuilt - a_full).max()) if rebuilt.nnz or a_full.nnz else 0.0,
                  float(np.max(np.abs(b_rebuilt - b_full))) if len(b_full) else 0.0)
        if not err <= MAP_CHECK_ATOL:
            raise LookupError(f"the Parameter rows compiled alone differ from the full compile by {err:.3g}")
        self._map = (rowmap, colmap, a_static, b_static)

    @staticmethod
    def _place(a_rows: sp.coo_matrix, rowmap: np.ndarray, colmap: np.ndarray,
               shape: tuple[int, int]) -> sp.csc_matrix:
        return sp.csc_matrix((a_rows.data, (rowmap[a_rows.row], colmap[a_rows.col])), shape=shape)

    def _patched(self) -> dict[str, Any]:
        """The first compile's data with the Parameter rows at the current values."""
        assert self._compiled is not None and self._map is not None
        data = self._compiled[0]
        rowmap, colmap, a_static, b_static = self._map
        a_rows, b_rows, _, _ = self._compile_param_rows()
        if a_rows.shape[0] != len(rowmap) or a_rows.shape[1] != len(colmap):
            raise LookupError("the Parameter constraints changed shape between solves")
        new = dict(data)
        new["A"] = sp.csc_matrix(a_static + self._place(a_rows, rowmap, colmap, a_static.shape))
        b = b_static.copy()
        b[rowmap] = b_rows
        new["b"] = b
        return new

    # -- solving -----------------------------------------------------------------------------
    def current_data(self) -> dict[str, Any]:
        """Clarabel's data at the Parameters' current values (the first call compiles it all).

        Later calls compile only the Parameter rows, unless :attr:`full_compile_reason` says
        why not. Sets :attr:`compile_s`.
        """
        if self._compiled is None:
            self._compiled = self._full_compile()
            if not self.full_compile_reason:
                self._first_values = {p.id: np.array(p.value, dtype=float, copy=True)
                                      for c in self._param_cons for p in c.parameters()}
            return self._compiled[0]
        if self.full_compile_reason:
            self._compiled = self._full_compile()
            return self._compiled[0]
        t0 = time.perf_counter()
        try:
            if self._map is None:
                self._build_map()
            data = self._patched()
            self.partial_solves += 1
        except Exception as exc:  # any failure only means: compile the whole problem, as before
            self.full_compile_reason = _reason(exc)
            self._compiled = self._full_compile()
            data = self._compiled[0]
        self.compile_s = time.perf_counter() - t0  # a failed map's compile included
        return data

    def solve(self) -> None:
        """Solve at the Parameters' current values; sets the problem's status and variable values.

        Raises:
            cvxpy.error.SolverError: as ``problem.solve`` does when Clarabel fails.
        """
        data = self.current_data()
        assert self._compiled is not None
        _, chain, inverse = self._compiled
        with deadline.solver_warnings():
            solution = chain.solve_via_data(self.problem, data, False, False,
                                            {**self.solver_opts, **deadline.clarabel_options()})
            self.problem.unpack_results(solution, chain, inverse)
