"""LMI feasibility problems for fuzzy controller design: solve with cvxpy, then re-check with numpy.

A design problem is stated once, as a numpy function that builds its LMI *blocks* from the
decision variables ``X`` (symmetric, ``X = P^-1``) and ``M_1..M_k`` (``M_m = F_m X``) and the decay
rate ``alpha``. The same function is used twice:

1. on a batch of basis points, to find each block's affine dependence on the decision variables,
   from which the semidefinite programme is posed in cvxpy (one matrix product per block, which
   cvxpy canonicalises in milliseconds where an expression tree of bmat/matmul atoms takes a
   second);
2. with the numbers the solver returned (``X`` and ``M_m = F_m X`` rebuilt from the gains
   ``F_m = M_m X^-1`` the controller will use) and ``numpy.block``, to recompute every block and
   its extreme eigenvalue with ``numpy.linalg.eigvalsh``, independently of the solver's report.

Strict inequalities ``G < 0`` are imposed as ``G <= -margin I`` (and ``G > 0`` as
``G >= margin I``), the explicit margin being a parameter; after the solve, every recomputed block
must have the right sign, otherwise :class:`CertificateError` names the family and the rule pair.
Any solver status other than ``optimal`` raises :class:`LmiInfeasibleError` (both subclass
:class:`LmiError`, a ``RuntimeError``: the request was well formed, the design does not exist or
could not be certified). For an infeasible problem the error also says which optional LMI families,
dropped one at a time, make it feasible, so a too-small input bound or region is named.

``alpha`` is a cvxpy ``Parameter``; the problems are DPP, so a bisection on ``alpha``
(:meth:`LmiProblem.max_alpha`) compiles once and re-solves quickly.

Solvers: CLARABEL (interior point, default) and SCS (first-order, run at tight tolerances since the
margins are small): the fallback, tried only when the first solver gives no answer (it raises
``cvxpy.SolverError`` or stops at its iteration or time limit), never after an answer, accurate or
not (see :data:`FALLBACK_STATUSES` for the evidence).

Source of the LMI families: Tanaka & Wang (2001), Thms. 2.2 and 2.3 (stability with and without
the cross terms), Sec. 3.2 (decay rate, ``X A^T + A X + 2 alpha X < 0``), Sec. 3.3 (initial
condition, input and output constraints: the paper's eqs. 19-21).
"""

from __future__ import annotations

import importlib.metadata
import math
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from formation_lib._lazy import cvxpy as cp  # imported at first use (~2 s)

__all__ = [
    "LmiError",
    "LmiInfeasibleError",
    "CertificateError",
    "Block",
    "BlockMargin",
    "LmiSolution",
    "LmiProblem",
    "recheck_blocks",
    "require_right_signs",
    "solver_version",
    "FALLBACK_STATUSES",
]

SOLVERS = ("CLARABEL", "SCS")

# SCS stops at 1e-4 relative residuals by default, too coarse for margins of 1e-5.
_SOLVER_OPTIONS = {"CLARABEL": {}, "SCS": {"eps_abs": 1e-9, "eps_rel": 1e-9, "max_iters": 50_000}}

FALLBACK_STATUSES = ("solver_error", "user_limit")
"""First-solver outcomes after which :meth:`LmiProblem.solve` tries the fallback solver: no
answer at all (``cvxpy.SolverError``: CLARABEL's ``NumericalError`` or ``InsufficientProgress``)
or a stop at an iteration or time limit (cvxpy's ``user_limit``). This is where SCS has
helped: in ``make studies``' paper_calibration_full CLARABEL raised ``SolverError`` twice, and
SCS solved one of the two (a PDC design at the requested 0.05 1/s, 4.8 s) to ``optimal``; that
design is in the study's committed outputs.

Not after an answer (``optimal_inaccurate``, ``infeasible``, ``infeasible_inaccurate``, ...): on
the evidence of every LMI solve of ``make test`` (the 11 notebooks at their defaults included),
of ``make studies``' paper_calibration_full and larger_formations runs, and of
``make_controller("pdc", mu=...)`` at mu = 0.04, 0.05, 0.06, 0.07 and 0.1 m/s (2026-12-18,
CLARABEL 0.11.1, SCS 3.3.2 at eps 1e-9 and 50,000 iterations), SCS never turned such an answer
into ``optimal``:

- after CLARABEL's ``infeasible`` (10 solves: the literal reading's 528-block cross-term
  problem, 5-6 s of SCS each, and the small diagnosed problems of the tests) SCS said
  ``infeasible`` too;
- after ``optimal_inaccurate`` at a decay-rate bisection's boundary (every mu above) it spent
  24-94 s (machine loaded) and came back ``optimal_inaccurate``; the design was then made one
  bisection step lower (:mod:`formation_lib.control.adaptive`) by CLARABEL at once.

No committed output came from SCS after such an answer (the one SCS design above followed a
``SolverError``, where the fallback is kept), so none changes; the fallback now costs nothing
where it never helped."""


class LmiError(RuntimeError):
    """An LMI design could not be produced or certified.

    Attributes
    ----------
    family : str or None
        The LMI family concerned, e.g. ``"stability (18), rule pair"``.
    rules : tuple of int
        The rule index (one) or rule pair ``(i, j)`` concerned; empty when not specific.
    status : str or None
        The solver status.
    """

    def __init__(self, message: str, family: str | None = None,
                 rules: tuple[int, ...] = (), status: str | None = None) -> None:
        super().__init__(message)
        self.family = family
        self.rules = tuple(rules)
        self.status = status


class LmiInfeasibleError(LmiError):
    """The solver did not return ``optimal``: the region, bounds or rate admit no design."""


class CertificateError(LmiError):
    """A block recomputed with numpy from the returned numbers has the wrong sign."""


@dataclass(frozen=True)
class Block:
    """Identity of one LMI block.

    Attributes
    ----------
    family : str
        e.g. ``"stability (18), rule"``, ``"stability (18), rule pair"``,
        ``"initial condition (19)"``, ``"input bound (20)"``, ``"output bound (21)"``.
    rules : tuple of int
        ``(i,)``, ``(i, j)`` or ``()``.
    sense : str
        ``"<0"`` (negative definite) or ``">0"`` (positive definite).
    optional : bool
        True for the families the infeasibility diagnosis may drop (19, 20, 21).
    detail : str
        Free text, e.g. which wheel or which output.
    """

    family: str
    rules: tuple[int, ...] = ()
    sense: str = "<0"
    optional: bool = False
    detail: str = ""

    def __post_init__(self) -> None:
        if self.sense not in ("<0", ">0"):
            raise ValueError(f"Block.sense must be '<0' or '>0', got {self.sense!r}")

    def describe(self) -> str:
        where = ""
        # the family name already ends in "rule" / "rule pair" for the stability blocks
        if len(self.rules) == 1:
            where = f" {self.rules[0]}" if self.family.endswith("rule") else \
                f" rule {self.rules[0]}"
        elif len(self.rules) == 2:
            pair = f"({self.rules[0]}, {self.rules[1]})"
            where = f" {pair}" if self.family.endswith("rule pair") else f" rule pair {pair}"
        extra = f" [{self.detail}]" if self.detail else ""
        return f"{self.family}{where}{extra}"


@dataclass(frozen=True)
class BlockMargin:
    """Recomputed margin of one block: ``-lambda_max`` for ``<0``, ``lambda_min`` for ``>0``.

    Positive means the block has the right sign; the value is in the block's own units.
    ``scale`` is the block's largest absolute eigenvalue, against which round-off is judged.
    """

    block: Block
    margin: float
    scale: float = 1.0


BlockBuilder = Callable[..., list[tuple[Block, np.ndarray]]]
"""``build(X, M, alpha, bmat) -> [(Block, matrix), ...]``; numpy only, affine in ``(X, M)`` and
in ``alpha``, and batch-aware: ``X`` may have shape (..., n, n) and every ``M_m`` (..., a, b);
use ``.mT`` for transposes and the ``bmat`` passed in (:func:`bmat`) for block matrices."""


def bmat(rows: Sequence[Sequence[np.ndarray]]) -> np.ndarray:
    """``numpy.block`` of 2-D blocks that may carry common leading batch axes (broadcast)."""
    arrays = [[np.asarray(b, dtype=float) for b in row] for row in rows]
    batch = np.broadcast_shapes(*(a.shape[:-2] for row in arrays for a in row))
    return np.block([[np.broadcast_to(a, batch + a.shape[-2:]) for a in row] for row in arrays])


@dataclass(frozen=True, eq=False)
class LmiSolution:
    """A solved and re-checked LMI problem.

    Attributes
    ----------
    X : ndarray, shape (n, n)
        Symmetric positive definite solution.
    P : ndarray, shape (n, n)
        ``X^-1``: the Lyapunov matrix, ``V(e) = e^T P e``.
    M : tuple of ndarray
        The ``M_m`` the solver returned.
    F : tuple of ndarray
        Gains ``F_m = M_m X^-1``.
    alpha : float
        Decay rate used [1/s].
    solver, solver_version, status : str
    solve_time : float
        Wall time of the cvxpy call (canonicalisation included) [s].
    margins : tuple of BlockMargin
        Every block, recomputed with numpy.
    """

    X: np.ndarray
    P: np.ndarray
    M: tuple[np.ndarray, ...]
    F: tuple[np.ndarray, ...]
    alpha: float
    solver: str
    solver_version: str
    status: str
    solve_time: float
    margins: tuple[BlockMargin, ...]

    def min_margin_by_family(self) -> dict[str, float]:
        """Smallest recomputed margin of each LMI family."""
        out: dict[str, float] = {}
        for bm in self.margins:
            out[bm.block.family] = min(out.get(bm.block.family, math.inf), bm.margin)
        return out

    @property
    def min_margin(self) -> float:
        return min(bm.margin for bm in self.margins)


def solver_version(solver: str) -> str:
    """Installed version of a cvxpy solver's Python package (``"unknown"`` when not found)."""
    try:
        return importlib.metadata.version(solver.lower())
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


def _check_solver(name: str, value) -> str:
    if value not in SOLVERS:
        raise ValueError(f"{name} must be one of {SOLVERS}, got {value!r}")
    return value


def _sym(g):
    return (g + g.T) / 2


def block_margin(block: Block, matrix: np.ndarray) -> float:
    """Margin of one numeric block (positive = right sign)."""
    eig = np.linalg.eigvalsh(_sym(np.asarray(matrix, dtype=float)))
    return float(-eig[-1]) if block.sense == "<0" else float(eig[0])


def _margin(block: Block, matrix: np.ndarray) -> BlockMargin:
    matrix = np.asarray(matrix, dtype=float)
    return BlockMargin(block, block_margin(block, matrix),
                       float(np.max(np.abs(np.linalg.eigvalsh(_sym(matrix))))))


def recheck_blocks(build: BlockBuilder, X: np.ndarray, F: Sequence[np.ndarray], alpha: float,
                   omit: Sequence[str] = ()) -> tuple[BlockMargin, ...]:
    """Recompute every block of ``build`` from ``X`` and the gains ``F_m`` with numpy only.

    What :meth:`LmiProblem.recheck` does, without posing the problem in cvxpy (so a stored
    design, :mod:`formation_lib.control.stored`, is verified without importing it). ``M_m`` is
    rebuilt as ``F_m X``, so the check is on the gains the controller uses; ``X > 0`` is
    included as family ``"X > 0"``; families in ``omit`` are left out.
    """
    X = _sym(np.asarray(X, dtype=float))
    M = [np.asarray(f, dtype=float) @ X for f in F]
    out = [_margin(Block("X > 0", sense=">0"), X)]
    for b, g in build(X, M, float(alpha), bmat):
        if b.family not in omit:
            out.append(_margin(b, g))
    return tuple(out)


def sign_is_certain(bm: BlockMargin) -> bool:
    """Whether a recomputed margin is positive beyond round-off.

    A margin at round-off level is no evidence of the sign: it must exceed 256 eps of the
    block's scale (the imposed strictness margin, 1e-5 by default, is far above this).
    """
    return bool(bm.margin > 256 * np.finfo(float).eps * max(1.0, bm.scale))


def require_right_signs(margins: Sequence[BlockMargin], context: str,
                        status: str | None = None,
                        error: type[LmiError] | None = None) -> None:
    """Raise ``error`` (default :class:`CertificateError`) naming the first block whose margin
    is not positive beyond round-off (:func:`sign_is_certain`); ``context`` ends the message."""
    for bm in margins:
        if not sign_is_certain(bm):
            raise (error or CertificateError)(
                f"recomputed block {bm.block.describe()} has the wrong sign "
                f"(margin {bm.margin:.3e}; needs > 0) {context}",
                family=bm.block.family, rules=bm.block.rules, status=status)


class LmiProblem:
    """A family of LMIs in ``X = X^T`` and ``M_1..M_k``, parametrised by the decay rate.

    Parameters
    ----------
    n : int
        Size of ``X`` (the state dimension).
    m_shapes : sequence of (int, int)
        Shapes of the ``M_m`` variables (empty when only ``X`` is sought).
    build : callable
        ``build(X, M, alpha, bmat) -> [(Block, matrix), ...]``; see :data:`BlockBuilder`.
    objective : callable or None
        ``objective(X, M) -> cvxpy expression`` to **maximise** (concave), given ``X`` and the
        ``M_m`` as cvxpy expressions; None for a pure feasibility problem.
    margin : float
        Strictness margin, > 0 (units of the blocks).
    solver : {"CLARABEL", "SCS"}
    fallback_solver : {"CLARABEL", "SCS"} or None
        Tried when ``solver`` gives no answer (:data:`FALLBACK_STATUSES`).
    omit : sequence of str
        Families left out (used by the infeasibility diagnosis).
    """

    def __init__(self, n: int, m_shapes: Sequence[tuple[int, int]], build: BlockBuilder,
                 objective: Callable | None = None, margin: float = 1e-5,
                 solver: str = "CLARABEL", fallback_solver: str | None = "SCS",
                 omit: Sequence[str] = ()) -> None:
        if not (isinstance(margin, int | float) and math.isfinite(margin) and margin > 0):
            raise ValueError(f"margin must be a finite number > 0, got {margin!r}")
        self.n = int(n)
        self.m_shapes = tuple(tuple(int(k) for k in s) for s in m_shapes)
        self.build = build
        self.objective = objective
        self.margin = float(margin)
        self.solver = _check_solver("solver", solver)
        self.fallback_solver = (None if fallback_solver is None
                                else _check_solver("fallback_solver", fallback_solver))
        self.omit = tuple(omit)
        self._compile()

    # The blocks are affine in the decision vector x = (upper triangle of X, entries of M) and
    # in alpha, so each is stored as G(x) = C0 + C x + alpha (D0 + D x), found by evaluating the
    # numpy builder at x = 0 and at every unit vector in one batched call. cvxpy then sees one
    # matrix product per block, which it canonicalises far faster than an expression tree.
    def _unpack(self, x: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
        """``(X, [M_m])`` from decision vectors of shape (..., n_var)."""
        n = self.n
        iu = np.triu_indices(n)
        k = len(iu[0])
        X = np.zeros((*x.shape[:-1], n, n))
        X[..., iu[0], iu[1]] = x[..., :k]
        X[..., iu[1], iu[0]] = x[..., :k]
        M, pos = [], k
        for shape in self.m_shapes:
            size = shape[0] * shape[1]
            M.append(x[..., pos:pos + size].reshape(*x.shape[:-1], *shape))
            pos += size
        return X, M

    def _compile(self) -> None:
        n_x = self.n * (self.n + 1) // 2
        self.n_var = n_x + sum(a * b for a, b in self.m_shapes)
        basis = np.vstack((np.zeros(self.n_var), np.eye(self.n_var)))
        Xb, Mb = self._unpack(basis)
        at0 = [(b, g) for b, g in self.build(Xb, Mb, 0.0, bmat) if b.family not in self.omit]
        at1 = [g for b, g in self.build(Xb, Mb, 1.0, bmat) if b.family not in self.omit]
        self.blocks = tuple(b for b, _ in at0)
        self._alpha = cp.Parameter(nonneg=True, name="alpha")
        self._x = cp.Variable(self.n_var, name="x")
        self._exprs: list = []
        cons = []
        for (b, g0), g1 in zip(at0, at1, strict=True):
            g0 = (g0 + np.swapaxes(g0, -1, -2)) / 2
            g1 = (g1 + np.swapaxes(g1, -1, -2)) / 2
            size = g0.shape[-1]
            c0 = g0[0].reshape(-1)
            cmat = (g0[1:] - g0[:1]).reshape(self.n_var, -1).T
            d_all = g1 - g0
            expr = c0 + cmat @ self._x
            if np.any(d_all != 0.0):
                d0 = d_all[0].reshape(-1)
                dmat = (d_all[1:] - d_all[:1]).reshape(self.n_var, -1).T
                expr = expr + self._alpha * (d0 + dmat @ self._x)
            G = cp.reshape(expr, (size, size), order="C")
            self._exprs.append((b, G))
            eye = np.eye(size)
            cons.append(G << -self.margin * eye if b.sense == "<0" else G >> self.margin * eye)
        X_expr = self._expr_X()
        cons.append(X_expr >> self.margin * np.eye(self.n))
        # feasibility twin for the bisection: an objective only slows it and, at the boundary of
        # the feasible set, costs accuracy
        self._feasibility = cp.Problem(cp.Minimize(0), cons)
        if self.objective is not None:
            self._problem = cp.Problem(cp.Maximize(self.objective(X_expr, self._expr_M())), cons)
        else:
            self._problem = self._feasibility

    def _expr_X(self):
        n = self.n
        iu = np.triu_indices(n)
        S = np.zeros((n * n, self.n_var))
        for j, (a, b) in enumerate(zip(*iu, strict=True)):
            S[a * n + b, j] = 1.0
            S[b * n + a, j] = 1.0
        return cp.reshape(S @ self._x, (n, n), order="C")

    def _expr_M(self):
        out, pos = [], self.n * (self.n + 1) // 2
        for a, b in self.m_shapes:
            out.append(cp.reshape(self._x[pos:pos + a * b], (a, b), order="C"))
            pos += a * b
        return out

    @property
    def optional_families(self) -> tuple[str, ...]:
        seen: list[str] = []
        for b in self.blocks:
            if b.optional and b.family not in seen:
                seen.append(b.family)
        return tuple(seen)

    def _solve_raw(self, alpha: float, feasibility: bool = False, fallback: bool = True
                   ) -> tuple[str, str, float]:
        """Solve once; returns (status, solver used, wall time [s]).

        The fallback solver is tried only when the first gives no answer (its status in
        :data:`FALLBACK_STATUSES`); if neither succeeds the first solver's status is returned.
        The bisection (``feasibility=True``) uses the first solver only: a failure there just
        means "not certified at this rate", and the slow first-order fallback at every point
        near the boundary would cost seconds. ``fallback=False``: the first solver only.
        """
        self._alpha.value = float(alpha)
        problem = self._feasibility if feasibility else self._problem
        names = [self.solver]
        if fallback and not feasibility and self.fallback_solver not in (None, self.solver):
            names.append(self.fallback_solver)
        first = None
        for name in names:
            start = time.perf_counter()
            try:
                with warnings.catch_warnings():
                    # an inaccurate solve is reported through its status, which raises later
                    warnings.simplefilter("ignore", UserWarning)
                    # SCS starts cold: cvxpy would warm-start it from an earlier SCS solve of
                    # this problem, and a design must not depend on which solves a reused
                    # problem saw before (pdc._shared_problem). CLARABEL's "warm start" only
                    # updates its data in place; it restarts from scratch (bit-identical)
                    problem.solve(solver=name, warm_start=name != "SCS",
                                  **_SOLVER_OPTIONS[name])
                status = str(problem.status)
            except cp.SolverError:
                status = "solver_error"
            result = (status, name, time.perf_counter() - start)
            if status == cp.OPTIMAL:
                return result
            first = first or result
            if status not in FALLBACK_STATUSES:
                break  # an answer, if not an accurate one: the fallback never improved one
        return first

    def is_feasible(self, alpha: float) -> bool:
        """True when the feasibility problem is solved to ``optimal`` at this rate (no re-check)."""
        status, _, _ = self._solve_raw(alpha, feasibility=True)
        return status == cp.OPTIMAL

    def max_alpha(self, hi: float, tol: float = 1e-3, lo: float = 0.0, *,
                  lo_feasible: bool = False) -> float:
        """Largest decay rate in ``[lo, hi]`` at which the LMIs are feasible, by bisection.

        Returns the last *feasible* point (within ``tol`` [1/s] of the supremum); raises
        :class:`LmiInfeasibleError` when ``lo`` itself is infeasible. ``lo_feasible=True``: the
        caller has just seen :meth:`is_feasible` hold at ``lo``, so it is not solved again (the
        same deterministic solve; a gain-grid search saves one solve per feasible point).
        """
        if not lo_feasible and not self.is_feasible(lo):
            # the objective problem's status from the first solver, as diagnosed before; its
            # fallback (SCS to 1e-9) spent ~15 s of 50,000 iterations on a set that is empty,
            # and the error is raised whatever it says
            status, used, _ = self._solve_raw(lo, fallback=False)
            message, culprits = self._diagnosis(lo, status, used)
            raise LmiInfeasibleError(f"LMIs infeasible already at alpha = {lo} 1/s: {message}",
                                     family=", ".join(culprits) or "stability (18)",
                                     status=status)
        if self.is_feasible(hi):
            return float(hi)
        while hi - lo > tol:
            mid = 0.5 * (lo + hi)
            if self.is_feasible(mid):
                lo = mid
            else:
                hi = mid
        return float(lo)

    def solve(self, alpha: float) -> LmiSolution:
        """Solve at decay rate ``alpha`` [1/s], re-check every block with numpy, return the result.

        Raises
        ------
        LmiInfeasibleError
            Status other than ``optimal`` (message: status, solver, and which optional families
            restore feasibility when dropped).
        CertificateError
            A recomputed block has the wrong sign (message: family and rule pair).
        """
        status, used, elapsed = self._solve_raw(alpha)
        if status != cp.OPTIMAL:
            message, culprits = self._diagnosis(alpha, status, used)
            raise LmiInfeasibleError(message, family=", ".join(culprits) or None, status=status)
        X, M = self._unpack(np.array(self._x.value, dtype=float))
        P = _sym(np.linalg.inv(X))
        F = tuple(m @ P for m in M)
        margins = self.recheck(X, F, alpha)
        require_right_signs(margins, f"although {used} reported {status}", status=status)
        return LmiSolution(X=X, P=P, M=tuple(M), F=F, alpha=float(alpha), solver=used,
                           solver_version=solver_version(used), status=status,
                           solve_time=elapsed, margins=margins)

    def recheck(self, X: np.ndarray, F: Sequence[np.ndarray], alpha: float
                ) -> tuple[BlockMargin, ...]:
        """Recompute every block from ``X`` and the gains ``F_m`` with numpy.

        ``M_m`` is rebuilt as ``F_m X``, so the check is on the gains the controller uses.
        ``X > 0`` is included as family ``"X > 0"``.
        """
        return recheck_blocks(self.build, X, F, alpha, self.omit)

    def max_uniform_margin(self, alpha: float, cap: float = 1.0) -> tuple[float, str]:
        """Largest ``t <= cap`` with every block ``<= -t I`` (``>= t I``) and ``trace X = 1``.

        A scale-free measure of how strictly the LMIs can hold: ``t <= 0`` means they cannot
        hold strictly at all (for homogeneous LMIs the normalisation loses nothing).

        Returns
        -------
        t : float
        status : str
        """
        t = cp.Variable(name="t")
        cons = [t <= cap, cp.trace(self._expr_X()) == 1.0,
                self._expr_X() >> self.margin * np.eye(self.n)]
        for b, G in self._exprs:
            eye = np.eye(G.shape[0])
            cons.append(G << -t * eye if b.sense == "<0" else G >> t * eye)
        problem = cp.Problem(cp.Maximize(t), cons)
        self._alpha.value = float(alpha)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            problem.solve(solver=self.solver, **_SOLVER_OPTIONS[self.solver])
        value = math.nan if t.value is None else float(t.value)
        return value, str(problem.status)

    def _diagnose(self, alpha: float, status: str, used: str) -> str:
        return self._diagnosis(alpha, status, used)[0]

    def _diagnosis(self, alpha: float, status: str, used: str) -> tuple[str, list[str]]:
        """The message and the optional families whose removal alone restores feasibility."""
        msg = (f"LMI problem not solved to optimality: status {status!r} from {used} at "
               f"alpha = {alpha:g} 1/s with margin {self.margin:g}")
        if status not in (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE):
            return msg, []
        culprits = []
        for fam in self.optional_families:
            relaxed = LmiProblem(self.n, self.m_shapes, self.build, None, self.margin,
                                 self.solver, self.fallback_solver, omit=(*self.omit, fam))
            if relaxed.is_feasible(alpha):
                culprits.append(fam)
        if culprits:
            msg += ("; the problem becomes feasible when any one of these families is dropped: "
                    + ", ".join(culprits) + " (the requested bound or region is too tight)")
        elif self.optional_families:
            msg += ("; dropping no single optional family (19/20/21) restores feasibility: "
                    "the stability conditions (18) themselves are infeasible over this region "
                    "at this decay rate")
        else:
            msg += "; the stability conditions (18) are infeasible over this region"
        return msg, culprits
