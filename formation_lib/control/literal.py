"""Reading 1 of eqs. (12)-(21): the paper's design as printed (gains as the fuzzy input).

See :mod:`formation_lib.control.pdc` for why this reading cannot be asymptotically stable, and
:mod:`formation_lib.studies.literal_verdict` for the verdict (LMIs solved, loop simulated).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from formation_lib._compiled import CONTROLLER_KIND, CompiledController
from formation_lib.checks import POSITIVE, real
from formation_lib.control.conditions import (
    Region,
    _check_e0,
    _freeze,
    _initial_block,
    _stability_blocks,
    sinc,
)
from formation_lib.control.fuzzy import Premise, SectorRules, compiled_tables
from formation_lib.control.lmi import Block, LmiError, LmiInfeasibleError, LmiProblem
from formation_lib.control.pdc import _pdc_A
from formation_lib.paper import PAPER
from formation_lib.reference.curves import ReferenceState
from formation_lib.robot.posture import error_dynamics

__all__ = ["literal_error_model", "LiteralSpec", "literal_rules", "literal_premises",
           "LiteralPdcController", "closed_loop_jacobian", "LiteralDesign", "design_literal"]



# --- reading 1: paper-literal ---------------------------------------------------------------------


def literal_error_model(error: np.ndarray, v_r, w_r) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (12) substituted into eq. (11), with the gains as input (eq. 13, corrected).

    ``e' = A(e) e + B(e) u_k``, ``u_k = (k_x, k_y, k_theta)``.

    Returns
    -------
    A : ndarray, shape (..., 3, 3)
        ``[[0, w_r, 0], [-w_r, 0, v_r sinc e_theta], [0, 0, 0]]``.
    B : ndarray, shape (..., 3, 3)
        ``[[-e_x, v_r e_y^2, v_r e_y sin e_theta], [0, -v_r e_x e_y, -v_r e_x sin e_theta],
        [0, -v_r e_y, -v_r sin e_theta]]``.
    """
    error = np.asarray(error, dtype=float)
    shape = error.shape[:-1]
    v = np.broadcast_to(np.asarray(v_r, dtype=float), shape)
    w = np.broadcast_to(np.asarray(w_r, dtype=float), shape)
    ex, ey, eth = error[..., 0], error[..., 1], error[..., 2]
    z = np.stack((ex, ey, np.sin(eth), ey**2, v * sinc(eth)), axis=-1)
    return _pdc_A(w, z[..., 4]), _literal_B(z, v)


def _literal_B(z: np.ndarray, v) -> np.ndarray:
    z1, z2, z3, z4 = z[..., 0], z[..., 1], z[..., 2], z[..., 3]
    v = np.asarray(v, dtype=float)
    B = np.zeros((*z1.shape, 3, 3))
    B[..., 0, 0] = -z1
    B[..., 0, 1] = v * z4
    B[..., 0, 2] = v * z2 * z3
    B[..., 1, 1] = -v * z1 * z2
    B[..., 1, 2] = -v * z1 * z3
    B[..., 2, 1] = -v * z2
    B[..., 2, 2] = -v * z3
    return B


@dataclass(frozen=True)
class LiteralSpec:
    """The paper-literal design (reading 1) for one robot.

    Attributes
    ----------
    ex, ey, etheta : float
        Box of the premises ``|e_x| <= ex``, ``|e_y| <= ey`` [m], ``|e_theta| <= etheta`` [rad].
    v_r, w_r : float
        The robot's reference velocities [m/s], [rad/s] (default: the leader on the default
        circle); eq. (13) treats them as constants.
    alpha : float
        Decay rate in (18) [1/s], >= 0 (the paper states none: 0).
    initial_error : (3,) or None
        ``e(0)`` for (19).
    mu : float or None
        Bound on ``||u_k||`` in (20) (the paper gives no value: None omits it).
    margin, solver, fallback_solver
        As in :class:`PdcSpec`.
    t_final, dt : float
        Simulation from ``initial_error`` (kinematic loop, wheel limit 15 rad/s) [s].
    """

    ex: float = 0.75
    ey: float = 0.75
    etheta: float = 1.0
    v_r: float = 0.5
    w_r: float = -0.25
    alpha: float = 0.0
    initial_error: tuple[float, float, float] | None = PAPER.initial_error
    mu: float | None = None
    margin: float = 1e-5
    solver: str = "CLARABEL"
    fallback_solver: str | None = "SCS"
    t_final: float = 60.0
    dt: float = 1e-2

    def __post_init__(self) -> None:
        Region(self.ex, self.ey, self.etheta, (self.v_r, self.v_r), (self.w_r, self.w_r))
        if real("alpha [1/s]", self.alpha) < 0:
            raise ValueError(f"alpha must be >= 0 1/s, got {self.alpha}")
        object.__setattr__(self, "initial_error", _check_e0(self.initial_error))
        if self.mu is not None:
            real("mu", self.mu, POSITIVE)
        real("t_final [s]", self.t_final, POSITIVE)
        real("dt [s]", self.dt, POSITIVE)


def literal_rules(spec: LiteralSpec) -> SectorRules:
    """Premises ``(e_x, e_y, sin e_theta, e_y^2, v_r sinc e_theta)``: 2^5 = 32 rules.

    The paper's eq. (15) names the first three; the corrected ``B`` also holds ``e_y^2``
    (not multi-affine in ``e_y``) and ``A`` holds ``v_r sinc e_theta``, and both need a premise
    of their own for the sector model to be exact.
    """
    s = math.sin(min(spec.etheta, math.pi / 2))
    return SectorRules((
        Premise("e_x", -spec.ex, spec.ex),
        Premise("e_y", -spec.ey, spec.ey),
        Premise("sin(e_theta)", -s, s),
        Premise("e_y^2", 0.0, spec.ey**2),
        Premise("v_r sinc(e_theta)", spec.v_r * float(sinc(spec.etheta)), spec.v_r),
    ))


def literal_premises(error: np.ndarray, v_r) -> np.ndarray:
    """Premise values ``(e_x, e_y, sin e_theta, e_y^2, v_r sinc e_theta)``, shape (..., 5)."""
    error = np.asarray(error, dtype=float)
    ex, ey, eth = error[..., 0], error[..., 1], error[..., 2]
    v = np.broadcast_to(np.asarray(v_r, dtype=float), ex.shape)
    return np.stack((ex, ey, np.sin(eth), ey**2, v * sinc(eth)), axis=-1)




def _literal_problem(spec: LiteralSpec, rules: SectorRules, cross: bool,
                     with_bounds: bool = True) -> LmiProblem:
    z = rules.vertices
    A = _pdc_A(np.full(rules.n_rules, spec.w_r), z[:, 4])
    B = _literal_B(z, spec.v_r)

    def build(X, M, alpha, bmat):
        out = _stability_blocks(A, B, X, M, alpha, cross)
        if not with_bounds:
            return out
        if spec.initial_error is not None:
            out.append(_initial_block(X, spec.initial_error, bmat))
        if spec.mu is not None:
            for i in range(rules.n_rules):
                out.append((Block("input bound (20)", (i,), ">0", True),
                            bmat([[X, M[i].mT], [M[i], spec.mu**2 * np.eye(3)]])))
        return out

    # the paper states no objective: a pure feasibility problem
    return LmiProblem(3, [(3, 3)] * rules.n_rules, build, objective=None, margin=spec.margin,
                      solver=spec.solver, fallback_solver=spec.fallback_solver)


class LiteralPdcController:
    """The paper's law read literally: Kanayama's eq. (12) with gains ``u_k = -sum h_m F_m e``.

    Parameters
    ----------
    rules : SectorRules
        From :func:`literal_rules`.
    F : ndarray, shape (n_rules, 3, 3)
        Rule gains mapping ``e`` to ``(k_x, k_y, k_theta)``.
    """

    def __init__(self, rules: SectorRules, F: np.ndarray) -> None:
        self.rules = rules
        self.F = np.asarray(F, dtype=float)

    def compiled_form(self, n_robots: int) -> CompiledController:
        """The kernel's tables: 5 premises, rule gains (n_rules, 3, 3)."""
        return compiled_tables(self.rules, self.F, CONTROLLER_KIND["paper-literal"], n_robots)

    def gains(self, error: np.ndarray, v_r) -> np.ndarray:
        """``u_k = (k_x, k_y, k_theta)``, shape (..., 3)."""
        h = self.rules.memberships(literal_premises(error, v_r))
        return -np.einsum("...m,mij,...j->...i", h, self.F, np.asarray(error, dtype=float))

    def __call__(self, t: float, error: np.ndarray, ref: ReferenceState
                 ) -> tuple[np.ndarray, np.ndarray]:
        k = self.gains(error, ref.v)
        ex, ey, eth = error[:, 0], error[:, 1], error[:, 2]
        v_d = ref.v * np.cos(eth) + k[:, 0] * ex
        w_d = ref.w + ref.v * (k[:, 1] * ey + k[:, 2] * np.sin(eth))
        return v_d, w_d


def closed_loop_jacobian(controller, v_r: float, w_r: float, step: float = 1e-6) -> np.ndarray:
    """Jacobian at ``e = 0`` of the exact kinematic closed loop ``e' = f(e)`` (eq. 11).

    Central differences of :func:`formation_lib.robot.posture.error_dynamics` with ``v = v_d(e)``,
    ``w = w_d(e)`` from ``controller`` for one robot with constant ``v_r``, ``w_r``.

    Returns ndarray, shape (3, 3).
    """
    ref = ReferenceState(*(np.zeros(1) for _ in range(3)), np.array([v_r]), np.array([w_r]),
                         np.zeros(1), np.zeros(1))

    def f(e):
        v, w = controller(0.0, e[None, :], ref)
        return error_dynamics(e, v=v[0], w=w[0], v_r=v_r, w_r=w_r)

    J = np.empty((3, 3))
    for k in range(3):
        d = np.zeros(3)
        d[k] = step
        J[:, k] = (f(d) - f(-d)) / (2 * step)
    return J




@dataclass(frozen=True, eq=False)
class LiteralDesign:
    """The paper's (18) as printed (one LMI per rule, no cross terms) with (19) (and (20) when
    ``mu`` is set), solved for the literal reading.

    Attributes
    ----------
    spec : LiteralSpec
    rules : SectorRules
    F : ndarray or None, shape (n_rules, 3, 3)
        Diagonal-only gains, None when the LMIs are infeasible.
    status, message : str
        ``"optimal"`` and ``""``, or the solver's status and the diagnosis.
    min_margin : float or None
        Smallest recomputed block margin of the solution.
    """

    spec: LiteralSpec
    rules: SectorRules
    F: np.ndarray | None
    status: str
    message: str
    min_margin: float | None

    def controller(self) -> LiteralPdcController:
        if self.F is None:
            raise LmiInfeasibleError(f"the paper-literal LMIs are infeasible: {self.message}",
                                     status=self.status)
        return LiteralPdcController(self.rules, self.F)


@functools.lru_cache(maxsize=8)
def design_literal(spec: LiteralSpec = LiteralSpec()) -> LiteralDesign:
    """Solve (18)-(20) as printed for the literal reading; infeasibility is recorded, not raised.

    The design certifies nothing (see the module docstring);
    :func:`formation_lib.studies.literal_verdict.literal_verdict` says why, with numbers.
    """
    rules = literal_rules(spec)
    try:
        sol = _literal_problem(spec, rules, cross=False).solve(spec.alpha)
    except LmiError as exc:
        return LiteralDesign(spec, rules, None, exc.status or "error", str(exc), None)
    F = np.stack(sol.F)
    _freeze(F)
    return LiteralDesign(spec, rules, F, "optimal", "", sol.min_margin)
