"""The verdict on the paper-literal reading: its LMIs solved as printed and with cross terms, its
closed loop linearised and simulated.

It simulates, so it lives above :mod:`formation_lib.sim`; the design itself is
:mod:`formation_lib.control.literal`.
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass

import numpy as np

from formation_lib._lazy import cvxpy as cp  # imported at first use (~2 s)
from formation_lib.control.literal import (
    LiteralPdcController,
    LiteralSpec,
    _literal_problem,
    closed_loop_jacobian,
    design_literal,
    literal_error_model,
    literal_rules,
)
from formation_lib.control.lmi import LmiError
from formation_lib.diskcache import disk_cached
from formation_lib.reference.curves import circle
from formation_lib.sim.result import SimulationDiverged
from formation_lib.sim.simulate import simulate

__all__ = ["LiteralVerdict", "literal_verdict"]


@dataclass(frozen=True, eq=False)
class LiteralVerdict:
    """What happens to the paper's design read literally (reading 1).

    Attributes
    ----------
    spec : LiteralSpec
    n_rules : int
        32 (five premises; the paper says 3).
    A0_eigenvalues : ndarray, shape (3,)
        Eigenvalues of the open-loop ``A(0)``: ``0, +-j w_r``.
    B0_norm : float
        ``||B(0)||`` of the corrected model: 0 (the gains cannot act at first order).
    diagonal_status : str
        Solver status of (18) as printed (one LMI per rule, no cross terms) with (19) (and (20)
        when ``mu`` is set).
    diagonal_message : str
        The diagnosis when not optimal, else ``""``.
    diagonal_min_margin : float or None
        Smallest recomputed block margin of that solution.
    cross_status, cross_message : str
        The same for (18) with the Tanaka-Wang cross terms for every pair, on its own (adding
        (19) or (20) can only shrink the feasible set).
    cross_max_margin : float
        Largest ``t`` with every cross-term condition ``<= -t I`` and ``trace X = 1``: the
        analysis says ``t <= 0`` (only non-strict solutions can exist).
    F : ndarray or None, shape (32, 3, 3)
        Diagonal-only gains (None when infeasible).
    jacobian : ndarray or None, shape (3, 3)
        Jacobian at ``e = 0`` of the exact closed loop with those gains.
    jacobian_eigenvalues : ndarray or None, shape (3,)
    max_real_part : float or None
        ``max Re(lambda)`` [1/s]; 0 here: no exponential stability, and the linearisation is
        the open loop.
    final_error : ndarray or None, shape (3,)
        Posture error at ``t_final`` of the simulation (kinematic loop, 15 rad/s limit).
    final_position_error, late_peak_position_error : float or None
        Position error at ``t_final`` and its largest value over the last 10 s [m].
    converged : bool or None
        Whether the position error stays within 4e-3 m over the last 10 s.
    diverged_at : float or None
        Time the simulation blew up [s], if it did.
    solve_time : float
        Wall time of the LMI solves [s].
    certificate : LiteralCertificate or None
        The numbers behind the cross-term verdict
        (:mod:`formation_lib.studies.literal_certificate`): the best margin with
        ``I <= X <= kappa I`` for several ``kappa`` and two dual certificates of infeasibility
        re-checked with numpy.
    """

    spec: LiteralSpec
    n_rules: int
    A0_eigenvalues: np.ndarray
    B0_norm: float
    diagonal_status: str
    diagonal_message: str
    diagonal_min_margin: float | None
    cross_status: str
    cross_message: str
    cross_max_margin: float
    F: np.ndarray | None
    jacobian: np.ndarray | None
    jacobian_eigenvalues: np.ndarray | None
    max_real_part: float | None
    final_error: np.ndarray | None
    final_position_error: float | None
    late_peak_position_error: float | None
    converged: bool | None
    diverged_at: float | None
    solve_time: float
    certificate: object | None = None

    @property
    def diagonal_feasible(self) -> bool:
        return self.diagonal_status == "optimal"

    @property
    def cross_feasible(self) -> bool:
        return self.cross_status == "optimal"

    def summary(self) -> str:
        """A few lines stating the verdict with its numbers."""
        lines = [f"paper-literal reading: {self.n_rules} rules; eig A(0) = "
                 f"{np.round(self.A0_eigenvalues, 6)}; ||B(0)|| = {self.B0_norm:g}",
                 f"(18) as printed (no cross terms) + (19): {self.diagonal_status}",
                 f"(18) with Tanaka-Wang cross terms: {self.cross_status}; largest uniform "
                 f"margin with trace X = 1: {self.cross_max_margin:.2e} (theory: <= 0)"]
        if self.certificate is not None:
            lines.append(self.certificate.summary())
        if self.jacobian_eigenvalues is not None:
            lines.append(f"closed-loop Jacobian eigenvalues at e = 0: "
                         f"{np.round(self.jacobian_eigenvalues, 6)} (max Re = "
                         f"{self.max_real_part:.2e}): not asymptotically stable in the linear "
                         "approximation, whatever the gains")
        if self.diverged_at is not None:
            lines.append(f"simulation from {self.spec.initial_error} diverged at "
                         f"t = {self.diverged_at:g} s")
        elif self.final_position_error is not None:
            lines.append(f"simulation from {self.spec.initial_error}: position error "
                         f"{self.final_position_error:.3g} m and e_theta = "
                         f"{self.final_error[2]:.3g} rad at t = {self.spec.t_final:g} s, up to "
                         f"{self.late_peak_position_error:.3g} m over the last 10 s -> "
                         f"{'converged' if self.converged else 'not converged'} (4e-3 m)")
        return "\n".join(lines)


@functools.lru_cache(maxsize=8)
@disk_cached  # opt-in (FORMATION_LIB_CACHE_DIR, set by make figures): ~20 s once per code version
def literal_verdict(spec: LiteralSpec = LiteralSpec()) -> LiteralVerdict:
    """Solve the paper's LMIs for the literal reading and test the resulting closed loop.

    (18) is solved as printed (one condition per rule, no cross terms) with (19) (and (20) if
    ``mu`` is set), and with the Tanaka-Wang cross terms for every pair on its own. With the
    diagonal-only gains the exact closed loop's Jacobian at ``e = 0`` is evaluated and the loop
    simulated from ``initial_error`` on a circle with the spec's ``v_r``, ``w_r`` (kinematic
    loop, 15 rad/s wheel limit). Infeasibility is recorded, not raised: it is the finding.
    About 20 s the first time (the 528-block cross-term problem, its conditioned margins and
    certificates, and the simulation); cached.
    """
    rules = literal_rules(spec)
    A0, B0 = literal_error_model(np.zeros(3), spec.v_r, spec.w_r)
    started = time.perf_counter()
    design = design_literal(spec)
    d_status, d_msg = design.status, design.message
    cross = _literal_problem(spec, rules, cross=True, with_bounds=False)
    try:
        cross.solve(spec.alpha)
        c_status, c_msg = "optimal", ""
    except LmiError as exc:
        c_status, c_msg = exc.status or "error", str(exc)
    c_margin, c_margin_status = cross.max_uniform_margin(spec.alpha)
    if c_margin_status != cp.OPTIMAL:
        c_margin = math.nan  # an inexact solve gives no number worth reporting
    from formation_lib.studies.literal_certificate import literal_certificate  # imports this

    certificate = literal_certificate(spec, problem=cross)
    solve_time = time.perf_counter() - started
    F = jac = eig = maxre = final_e = final = late = conv = div = None
    margin = None
    if design.F is not None:
        F = design.F
        margin = design.min_margin
        ctrl = LiteralPdcController(rules, F)
        jac = closed_loop_jacobian(ctrl, spec.v_r, spec.w_r)
        eig = np.linalg.eigvals(jac)
        eig = eig[np.lexsort((eig.imag, eig.real))]
        maxre = float(np.max(eig.real))
        e0 = spec.initial_error if spec.initial_error is not None else (0.0, -0.5, 0.0)
        try:
            res = simulate(circle(radius=abs(spec.v_r / spec.w_r), speed=spec.v_r,
                                  clockwise=spec.w_r < 0),
                           controller=ctrl, t_final=spec.t_final, dt=spec.dt, initial_error=e0,
                           dynamics=False, wheel_limit=15.0)
            pos = res.position_error[:, 0]
            final_e = res.posture_error[-1, 0].copy()
            final = float(pos[-1])
            late = float(np.max(pos[res.time >= spec.t_final - 10.0]))
            conv = late <= 4e-3
        except SimulationDiverged as exc:
            div = float(str(exc).split("t = ")[1].split(" s")[0])
            conv = False
    return LiteralVerdict(spec=spec, n_rules=rules.n_rules,
                          A0_eigenvalues=np.sort_complex(np.linalg.eigvals(A0)),
                          B0_norm=float(np.linalg.norm(B0)), diagonal_status=d_status,
                          diagonal_message=d_msg, diagonal_min_margin=margin,
                          cross_status=c_status, cross_message=c_msg,
                          cross_max_margin=c_margin, F=F, jacobian=jac,
                          jacobian_eigenvalues=eig, max_real_part=maxre, final_error=final_e,
                          final_position_error=final, late_peak_position_error=late,
                          converged=conv, diverged_at=div, solve_time=solve_time,
                          certificate=certificate)


