"""Numbers behind the paper-literal verdict: conditioned margins and dual certificates.

The paper-literal reading's LMIs (18) with the Tanaka-Wang cross terms are homogeneous: every
block ``G_k(X, M) + 2 alpha X`` is linear in the decision variables ``(X, M_1..M_r)``. Scaling
a solution scales its margin, so "the largest margin with ``trace X = 1``" (:meth:`LmiProblem.
max_uniform_margin`) can come out as ``-1.7e-7`` merely because ``X`` is nearly singular: that
number does not say whether the conditions fail by round-off or by a mile. This module answers
with numbers that rest on neither the normalisation nor the solver's status word:

1. **Conditioned margin** (:func:`conditioned_margins`): the largest ``t`` with every block
   ``<= -t I`` over ``I <= X <= kappa I``. Any strictly feasible ``(X, M)`` can be scaled so
   that ``lambda_min(X) = 1``, and then ``kappa`` is its condition number; so ``t*(kappa) <= 0``
   for every ``kappa`` means no solution with condition number up to ``kappa`` exists, and the
   value says by how much (in the units of the blocks, with ``lambda_min(X) = 1``).
2. **Dual (Farkas-type) certificate** (:class:`DualCertificate`, :func:`check_certificate`):
   positive semidefinite ``Z_k``, one per block, normalised ``sum_k trace Z_k = 1``, whose
   combination ``sum_k <Z_k, G_k(X, M)> = <C, X> + <D, M>`` has ``D = 0`` and ``C >= 0``.
   Then any ``(X, M)`` with ``X > 0`` and every block ``<= -t I`` has
   ``-t >= sum_k <Z_k, G_k> = <C, X> >= 0``: the strict LMIs are infeasible, and
   ``t <= -<C, X>`` bounds the margin. This is the theorem of alternatives for strict LMIs
   (S. Boyd, L. Vandenberghe, *Convex Optimization*, Cambridge UP 2004, Sec. 5.9,
   theorems of alternatives for generalized inequalities, with the strict-LMI example).
   :func:`check_certificate` recomputes everything with numpy from the block builder
   (eigenvalues of the ``Z_k``, the residual ``D`` of the dual equality, the eigenvalues of
   ``C``) and turns the residuals into an explicit bound on the margin
   (:meth:`CertificateCheck.margin_bound`), so an inexact certificate is charged for its
   inexactness instead of trusted.
3. Two certificates are produced. The **solver's** (:func:`solver_certificate`) is the dual
   multipliers cvxpy returns for the block constraints of the conditioned-margin problem. The
   **structural** one (:func:`structural_certificate`) is derived by hand: at ``e = 0`` the
   exact memberships ``h = h(z(0))`` blend the vertex matrices into ``A(0)`` and ``B(0) = 0``
   (every entry of ``B`` vanishes at ``e = 0``), and ``v = (0, 0, 1)`` satisfies
   ``v^T A(0) = 0`` (the third row of ``A`` is zero) and ``v^T B(0) = 0``: the pair
   ``(A(0), B(0))`` fails the Popov-Belevitch-Hautus rank test at ``lambda = 0``. With
   ``Z_ii = h_i^2 v v^T`` for the rule conditions and ``Z_ij = 2 h_i h_j v v^T`` for the pair
   conditions (weights that sum to ``(sum_i h_i)^2 = 1``),
   ``sum_k <Z_k, G_k> = v^T (A(0) X + X A(0)^T - B(0) M(h) - M(h)^T B(0)^T + 2 alpha X) v
   = 2 (lambda + alpha) v^T X v`` with ``lambda = 0``: ``C = 2 alpha v v^T >= 0`` and ``D = 0``
   exactly, for every region and gain. The strict cross-term conditions are infeasible for
   every ``alpha >= 0``; the solver's multipliers sharpen the bound to
   ``t <= -c X_33`` with ``c`` about 0.017 for the default spec.

Round-off: the dual equality is a sum of ``K s^2`` products per entry (``K`` blocks of size
``s``), so its evaluation error is at most about ``K s^2 eps`` times the largest product; a
residual below ``64 K s^2 eps`` of that scale is "zero" (:data:`ROUNDOFF_FACTOR`).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from formation_lib._lazy import cvxpy as cp  # imported at first use (~2 s)
from formation_lib.control.lmi import Block, LmiProblem, bmat

__all__ = [
    "LmiMaps",
    "ConditionedMargin",
    "DualCertificate",
    "CertificateCheck",
    "LiteralCertificate",
    "KAPPAS",
    "lmi_maps",
    "cross_term_problem",
    "conditioned_margins",
    "solver_certificate",
    "structural_certificate",
    "check_certificate",
    "literal_certificate",
]

KAPPAS = (1.0, 10.0, 100.0, 1e4, 1e6)
"""Condition-number bounds of ``X`` for :func:`conditioned_margins` (1 to a million)."""

ROUNDOFF_FACTOR = 64.0
"""Slack on the ``K s^2 eps`` worst-case summation error of the dual equality (see module)."""


def _sym(a: np.ndarray) -> np.ndarray:
    return (a + np.swapaxes(a, -1, -2)) / 2


@dataclass(frozen=True, eq=False)
class LmiMaps:
    """The blocks of a homogeneous LMI family as linear maps of the decision vector.

    ``G_k(x) = sum_p x_p coefficients[k, p]`` with ``x = (upper triangle of X, entries of M_1,
    ..., M_r)`` (row by row), at a fixed decay rate.

    Attributes
    ----------
    coefficients : ndarray, shape (K, n_var, s, s)
        Symmetric coefficient matrices of every block.
    blocks : tuple of Block
    n : int
        Size of ``X``.
    m_shapes : tuple of (int, int)
    alpha : float
        Decay rate the blocks were built at [1/s].
    problem : LmiProblem
        The problem whose builder gave the maps (used for the independent re-check).
    """

    coefficients: np.ndarray
    blocks: tuple[Block, ...]
    n: int
    m_shapes: tuple[tuple[int, int], ...]
    alpha: float
    problem: LmiProblem

    @property
    def n_var(self) -> int:
        return self.coefficients.shape[1]

    @property
    def n_x(self) -> int:
        return self.n * (self.n + 1) // 2

    def unpack(self, x: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
        """``(X, [M_m])`` from decision vectors of shape (..., n_var)."""
        x = np.asarray(x, dtype=float)
        iu = np.triu_indices(self.n)
        X = np.zeros((*x.shape[:-1], self.n, self.n))
        X[..., iu[0], iu[1]] = x[..., :self.n_x]
        X[..., iu[1], iu[0]] = x[..., :self.n_x]
        M, pos = [], self.n_x
        for a, b in self.m_shapes:
            M.append(x[..., pos:pos + a * b].reshape(*x.shape[:-1], a, b))
            pos += a * b
        return X, M

    def adjoint(self, Z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(C, D)`` with ``sum_k <Z_k, G_k(X, M)> = <C, X> + D . m`` for every ``(X, M)``.

        Parameters
        ----------
        Z : ndarray, shape (K, s, s)

        Returns
        -------
        C : ndarray, shape (n, n)
            Symmetric; ``<C, X> = trace(C X)``.
        D : ndarray, shape (n_var - n(n+1)/2,)
            Coefficients of the ``M`` entries.
        """
        g = np.einsum("kpab,kab->p", self.coefficients, _sym(np.asarray(Z, dtype=float)))
        iu = np.triu_indices(self.n)
        C = np.zeros((self.n, self.n))
        # an off-diagonal variable X_ab = X_ba enters <C, X> twice
        C[iu] = np.where(iu[0] == iu[1], g[:self.n_x], g[:self.n_x] / 2)
        C = C + np.triu(C, 1).T
        return C, g[self.n_x:]


def lmi_maps(problem: LmiProblem, alpha: float) -> LmiMaps:
    """The blocks of ``problem`` at decay rate ``alpha`` [1/s] as linear maps (:class:`LmiMaps`).

    Raises ``ValueError`` when the blocks are not homogeneous (non-zero at ``x = 0``, as the
    initial-condition LMI (19) is) or not all of one size: the certificates here are for the
    stability conditions (18) alone.
    """
    n_x = problem.n * (problem.n + 1) // 2
    n_var = n_x + sum(a * b for a, b in problem.m_shapes)
    basis = np.vstack((np.zeros(n_var), np.eye(n_var)))
    dummy = LmiMaps(np.zeros((0, n_var, 1, 1)), (), problem.n, problem.m_shapes, alpha, problem)
    Xb, Mb = dummy.unpack(basis)
    built = [(b, g) for b, g in problem.build(Xb, Mb, float(alpha), bmat)
             if b.family not in problem.omit]
    sizes = {g.shape[-1] for _, g in built}
    if len(sizes) != 1:
        raise ValueError(f"problem: blocks must all have one size, got sizes {sorted(sizes)}")
    for b, g in built:
        if np.any(g[0] != 0.0):
            raise ValueError(f"problem: block {b.describe()} is not homogeneous in (X, M) "
                             "(non-zero at X = 0, M = 0); only (18)-type conditions are accepted")
    coefficients = np.stack([_sym(g[1:]) for _, g in built])
    coefficients.flags.writeable = False
    return LmiMaps(coefficients, tuple(b for b, _ in built), problem.n, problem.m_shapes,
                   float(alpha), problem)


def cross_term_problem(spec) -> LmiProblem:
    """The paper-literal (18) with the Tanaka-Wang cross terms for every pair, nothing else.

    ``spec`` is a :class:`formation_lib.control.literal.LiteralSpec`; 32 rule and 496 pair blocks.
    """
    from formation_lib.control.literal import _literal_problem, literal_rules

    return _literal_problem(spec, literal_rules(spec), cross=True, with_bounds=False)


@dataclass(frozen=True)
class ConditionedMargin:
    """Best margin of the blocks with ``X`` of bounded condition number.

    Attributes
    ----------
    kappa : float
        ``I <= X <= kappa I`` [-].
    margin : float
        Largest ``t`` with every block ``<= -t I`` (block units, ``lambda_min(X) >= 1``);
        NaN when the solve was not ``optimal``.
    status : str
        Solver status.
    x_eigenvalues : tuple of float
        Eigenvalues of the optimal ``X``.
    """

    kappa: float
    margin: float
    status: str
    x_eigenvalues: tuple[float, ...]


@dataclass(frozen=True, eq=False)
class DualCertificate:
    """Candidate multipliers ``Z_k >= 0`` (one per block) for the alternative system.

    Attributes
    ----------
    Z : ndarray, shape (K, s, s)
    source : str
        Where they come from, e.g. ``"solver duals, kappa = 1e+06"``.
    """

    Z: np.ndarray
    source: str


@dataclass(frozen=True, eq=False)
class CertificateCheck:
    """A certificate re-checked with numpy, independently of the solver.

    Attributes
    ----------
    source : str
    min_eigenvalue : float
        Smallest eigenvalue of any ``Z_k`` (``>= 0`` up to ``tolerance`` for a valid one).
    normalisation : float
        ``sum_k trace Z_k`` (1 for the certificates of this module).
    dual_residual : float
        ``||D||_2``, the ``M`` part of the dual equality (0 for a valid certificate).
    C : ndarray, shape (n, n)
        The ``X`` part: ``sum_k <Z_k, G_k> = <C, X> + D . m``.
    c_eigenvalues : ndarray, shape (n,)
        Ascending.
    identity_residual : float
        Largest ``|sum_k <Z_k, G_k(X, M)> - <C, X> - D . m|`` over random ``(X, M)`` with the
        blocks rebuilt by the problem's own numpy builder (not the maps): checks the maps.
    tolerance : float
        Round-off level of the dual equality (module docstring).
    negative_mass : float
        ``sum_k trace Z_k^-``, the total of the negative eigenvalues' magnitudes.
    block_scale : float
        ``max_k sum_p ||coefficients[k, p]||_2``: ``||G_k(x)||_2 <= block_scale max_p |x_p|``.
    """

    source: str
    min_eigenvalue: float
    normalisation: float
    dual_residual: float
    C: np.ndarray
    c_eigenvalues: np.ndarray
    identity_residual: float
    tolerance: float
    negative_mass: float
    block_scale: float

    @property
    def proves_infeasible(self) -> bool:
        """Farkas conditions within round-off: ``Z_k >= 0``, ``D = 0``, ``C >= 0``, ``Z != 0``.

        True means no ``(X, M)`` with ``X > 0`` makes every block negative definite. This is
        the test for an exact certificate (the structural one); a solver's multipliers satisfy
        the conditions only to the solver's tolerance and are judged by :meth:`margin_bound`.
        """
        return bool(self.min_eigenvalue >= -self.tolerance
                    and self.normalisation > 0.5
                    and self.dual_residual <= self.tolerance
                    and self.c_eigenvalues[0] >= -self.tolerance
                    and self.identity_residual <= self.tolerance)

    def margin_bound(self, kappa: float, gain_norm: float) -> float:
        """Upper bound on the margin ``t`` over ``I <= X <= kappa I``, ``||m||_2 <= gain_norm``.

        With ``Z_k = Z_k^+ - Z_k^-`` (PSD parts), every block ``<= -t I`` gives
        ``-t sum_k tr Z_k^+ >= sum_k <Z_k^+, G_k> = <C, X> + D . m + sum_k <Z_k^-, G_k>``;
        ``<C, X> >= sum_{c_i > 0} c_i + kappa sum_{c_i < 0} c_i`` (``u^T X u`` lies in
        ``[1, kappa]`` for a unit ``u``), ``|D . m| <= ||D|| gain_norm``, and
        ``|<Z_k^-, G_k>| <= tr Z_k^- block_scale (kappa + gain_norm)`` (every entry of ``X``
        is at most ``kappa``, of ``m`` at most ``gain_norm``). So an inexact certificate is
        charged for its inexactness; negative means it rules out every margin ``>= 0`` there.
        """
        c = self.c_eigenvalues
        lower = (float(c[c > 0].sum() + kappa * c[c < 0].sum())
                 - self.dual_residual * gain_norm
                 - self.negative_mass * self.block_scale * (kappa + gain_norm))
        positive_trace = self.normalisation + self.negative_mass
        return -lower / positive_trace + 0.0  # + 0.0: no -0.0 in reports


def check_certificate(maps: LmiMaps, certificate: DualCertificate, *, seed: int = 0
                      ) -> CertificateCheck:
    """Re-check ``certificate`` against ``maps`` with numpy alone (see :class:`CertificateCheck`).

    ``seed`` draws the random ``(X, M)`` on which the maps are compared with the builder.
    """
    Z = np.asarray(certificate.Z, dtype=float)
    K, s = maps.coefficients.shape[0], maps.coefficients.shape[-1]
    if Z.shape != (K, s, s):
        raise ValueError(f"certificate.Z must have shape {(K, s, s)} (one {s}x{s} matrix per "
                         f"block), got {Z.shape}")
    Z = _sym(Z)
    eig = np.linalg.eigvalsh(Z)
    C, D = maps.adjoint(Z)
    # independent of the maps: the builder evaluated at random points
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(4, maps.n_var))
    X, M = maps.unpack(x)
    built = [g for b, g in maps.problem.build(X, M, maps.alpha, bmat)
             if b.family not in maps.problem.omit]
    lhs = np.einsum("kqab,kab->q", np.stack(built), Z)
    rhs = np.einsum("ab,qab->q", C, X) + x[:, maps.n_x:] @ D
    scale_z = float(np.max(np.abs(Z))) or 1.0
    scale_g = float(np.max(np.abs(maps.coefficients)))
    tol = ROUNDOFF_FACTOR * K * s * s * np.finfo(float).eps * scale_z * max(scale_g, 1.0)
    # the identity is checked at |x| ~ sqrt(n_var), where its terms are that much larger
    id_res = float(np.max(np.abs(lhs - rhs)) / max(1.0, float(np.max(np.abs(x)))))
    block_scale = float(np.max(np.linalg.norm(maps.coefficients, ord=2, axis=(2, 3)).sum(axis=1)))
    return CertificateCheck(
        source=certificate.source, min_eigenvalue=float(eig.min()),
        normalisation=float(np.trace(Z, axis1=1, axis2=2).sum()),
        dual_residual=float(np.linalg.norm(D)), C=C, c_eigenvalues=np.linalg.eigvalsh(C),
        identity_residual=id_res, tolerance=float(tol),
        negative_mass=float(-eig[eig < 0].sum()) + 0.0, block_scale=block_scale)


class _MarginProblem:
    """``max t`` s.t. every block ``<= -t I``, ``I <= X <= kappa I``; ``kappa`` a Parameter."""

    def __init__(self, maps: LmiMaps) -> None:
        self.maps = maps
        K, n_var, s, _ = maps.coefficients.shape
        self.x = cp.Variable(n_var, name="x")
        self.t = cp.Variable(name="t")
        self.kappa = cp.Parameter(nonneg=True, name="kappa")
        Xmap = maps.unpack(np.eye(n_var))[0].reshape(n_var, -1).T
        X = cp.reshape(Xmap @ self.x, (maps.n, maps.n), order="C")
        eye_n, eye_s = np.eye(maps.n), np.eye(s)
        self.block_constraints = [
            cp.reshape(maps.coefficients[k].reshape(n_var, -1).T @ self.x, (s, s), order="C")
            + self.t * eye_s << 0 for k in range(K)]
        self.X = X
        cons = [X >> eye_n, X << self.kappa * eye_n, *self.block_constraints]
        self.problem = cp.Problem(cp.Maximize(self.t), cons)

    def solve(self, kappa: float, solver: str) -> tuple[ConditionedMargin, np.ndarray | None]:
        self.kappa.value = float(kappa)
        try:
            with warnings.catch_warnings():
                # an inaccurate solve is reported through its status (and gives NaN)
                warnings.simplefilter("ignore", UserWarning)
                self.problem.solve(solver=solver)
            status = str(self.problem.status)
        except cp.SolverError:
            status = "solver_error"
        if status != cp.OPTIMAL or self.t.value is None:
            return ConditionedMargin(float(kappa), math.nan, status, ()), None
        Z = np.stack([np.asarray(c.dual_value, dtype=float) for c in self.block_constraints])
        eig = tuple(float(v) for v in np.linalg.eigvalsh(_sym(np.asarray(self.X.value))))
        return ConditionedMargin(float(kappa), float(self.t.value), status, eig), Z


def conditioned_margins(maps: LmiMaps, *, kappas: Sequence[float] = KAPPAS,
                        solver: str = "CLARABEL"
                        ) -> tuple[tuple[ConditionedMargin, ...], DualCertificate | None]:
    """:class:`ConditionedMargin` for each ``kappa`` (>= 1), and the solver's multipliers.

    The multipliers (the dual values of the block constraints) of the largest ``kappa`` solved
    to ``optimal`` are returned as a :class:`DualCertificate` (None if none was). About 7 s
    for the 528 blocks of the literal reading (cvxpy's canonicalisation, once), then 0.2 s
    per ``kappa``.
    """
    kappas = tuple(float(k) for k in kappas)
    if not kappas or any(not math.isfinite(k) or k < 1.0 for k in kappas):
        raise ValueError(f"kappas must be finite numbers >= 1 (bounds on cond(X)), got {kappas}")
    mp = _MarginProblem(maps)
    out, best = [], None
    for kappa in sorted(kappas):
        margin, Z = mp.solve(kappa, solver)
        out.append(margin)
        if Z is not None:
            best = DualCertificate(Z, f"solver duals at kappa = {kappa:g}")
    return tuple(out), best


def solver_certificate(maps: LmiMaps, *, kappa: float = KAPPAS[-1],
                       solver: str = "CLARABEL") -> DualCertificate | None:
    """The multipliers of the conditioned-margin problem at ``kappa`` (None if not optimal)."""
    return conditioned_margins(maps, kappas=(kappa,), solver=solver)[1]


def structural_certificate(spec, maps: LmiMaps) -> DualCertificate:
    """The PBH certificate at ``e = 0`` (module docstring, item 3) for a ``LiteralSpec``.

    ``v`` is the left null vector of ``[A(0), B(0)]`` of the exact model (found by SVD, not
    assumed), the weights are the exact memberships at ``e = 0``. Raises ``ValueError`` if
    ``[A(0), B(0)]`` has full row rank (then no such certificate exists).
    """
    from formation_lib.control.literal import literal_error_model, literal_premises, literal_rules

    A0, B0 = literal_error_model(np.zeros(3), spec.v_r, spec.w_r)
    u, sv, _ = np.linalg.svd(np.hstack((A0, B0)))
    scale = max(1.0, float(sv[0]))
    if sv[-1] > 64 * np.finfo(float).eps * scale:
        raise ValueError(f"spec: [A(0), B(0)] has full row rank (smallest singular value "
                         f"{sv[-1]:.3e}); no left null vector, no structural certificate")
    v = u[:, -1]
    h = literal_rules(spec).memberships(literal_premises(np.zeros(3), spec.v_r))
    vv = np.outer(v, v)
    Z = []
    for b in maps.blocks:
        if len(b.rules) == 1:
            w = h[b.rules[0]] ** 2
        elif len(b.rules) == 2:
            w = 2.0 * h[b.rules[0]] * h[b.rules[1]]
        else:
            raise ValueError(f"maps: block {b.describe()} is neither a rule nor a rule pair")
        Z.append(w * vv)
    return DualCertificate(np.stack(Z), f"structural: memberships at e = 0, v = {np.round(v, 6)}")


@dataclass(frozen=True, eq=False)
class LiteralCertificate:
    """The verdict's numbers for the cross-term conditions (18) of the literal reading.

    Attributes
    ----------
    margins : tuple of ConditionedMargin
        Best margin for each bound ``kappa`` on ``cond(X)``.
    solver : CertificateCheck or None
        The solver's multipliers, re-checked.
    structural : CertificateCheck
        The PBH certificate at ``e = 0``, re-checked.
    kappa_max, gain_norm : float
        Where :attr:`solver_bound` holds: ``I <= X <= kappa_max I``, ``||m||_2 <= gain_norm``.
    solver_bound : float or None
        :meth:`CertificateCheck.margin_bound` of the solver's certificate there.
    """

    margins: tuple[ConditionedMargin, ...]
    solver: CertificateCheck | None
    structural: CertificateCheck
    kappa_max: float
    gain_norm: float
    solver_bound: float | None

    def summary(self) -> str:
        """Lines for :meth:`~formation_lib.studies.literal_verdict.LiteralVerdict.summary`, rounded
        to 3 digits."""
        from formation_lib.analysis.claims import format_value

        rows = ", ".join(f"{format_value(m.margin)} (kappa {m.kappa:g})" for m in self.margins)
        lines = [f"  best margin with I <= X <= kappa I: {rows}"]
        if self.solver is not None:
            s = self.solver
            lines.append(
                f"  dual certificate (solver multipliers, numpy re-check): min eig Z_k = "
                f"{format_value(s.min_eigenvalue)}, sum tr Z_k = {s.normalisation:.3g}, dual "
                f"residual ||D|| = {format_value(s.dual_residual)}, C eigenvalues = "
                f"[{', '.join(format_value(c) for c in s.c_eigenvalues)}] -> margin <= "
                f"{format_value(self.solver_bound)} for every I <= X <= "
                f"{self.kappa_max:g} I, ||M|| <= {self.gain_norm:g}")
        st = self.structural
        lines.append(
            f"  structural certificate (PBH at e = 0: v^T A(0) = 0, v^T B(0) = 0): dual residual "
            f"{format_value(st.dual_residual)}, C eigenvalues = "
            f"[{', '.join(format_value(c) for c in st.c_eigenvalues)}] -> "
            f"{'proves' if st.proves_infeasible else 'does NOT prove'} the strict conditions "
            "infeasible for any X > 0 and gains")
        return "\n".join(lines)


def literal_certificate(spec, problem: LmiProblem | None = None,
                        *, kappas: Sequence[float] = KAPPAS, gain_norm: float = 1e6
                        ) -> LiteralCertificate:
    """Conditioned margins and both certificates for a ``LiteralSpec`` (about 10 s).

    ``problem`` is :func:`cross_term_problem` of ``spec`` (built when None); ``gain_norm``
    bounds ``||m||_2`` (the ``M`` entries) in the solver certificate's margin bound.
    """
    problem = cross_term_problem(spec) if problem is None else problem
    maps = lmi_maps(problem, spec.alpha)
    margins, cert = conditioned_margins(maps, kappas=kappas, solver=spec.solver)
    kappa_max = max(float(k) for k in kappas)
    solver_check = None if cert is None else check_certificate(maps, cert)
    bound = None if solver_check is None else solver_check.margin_bound(kappa_max, gain_norm)
    structural = check_certificate(maps, structural_certificate(spec, maps))
    return LiteralCertificate(margins=margins, solver=solver_check, structural=structural,
                              kappa_max=kappa_max, gain_norm=float(gain_norm),
                              solver_bound=bound)
