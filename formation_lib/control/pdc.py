"""The paper's fuzzy kinematic controller (eqs. 12-21): three readings, certified by LMIs.

Throughout, ``e = (e_x, e_y, e_theta)`` is the posture error of eq. (10) and the robot is an
ideal velocity actuator for the kinematic design (``v = v_d``, ``w = w_d``); the error
dynamics are eq. (11),
``e_x' = w e_y - v + v_r cos e_theta``, ``e_y' = -w e_x + v_r sin e_theta``,
``e_theta' = w_r - w``.

1. **Paper-literal** (:func:`literal_verdict`). Substituting eq. (12) into (11) gives
   ``e' = A(e) e + B(e) u_k`` with the *gain vector* ``u_k = (k_x, k_y, k_theta)`` as input, as
   eq. (13) states, but with corrected entries (derived with sympy in ``tests/test_pdc.py``):
   ``A = [[0, w_r, 0], [-w_r, 0, v_r sinc e_theta], [0, 0, 0]]`` (the print's
   ``v_r sin e_theta`` would multiply ``e_theta`` once more) and
   ``B = [[-e_x, v_r e_y^2, v_r e_y sin e_theta], [0, -v_r e_x e_y, -v_r e_x sin e_theta],
   [0, -v_r e_y, -v_r sin e_theta]]`` (the print has ``v_r`` for ``v_r e_y^2``). The PDC law
   of eq. (17) with the error term restored, ``u_k = -sum_m h_m F_m e``, is then quadratic in
   ``e``: every entry of ``B`` vanishes at ``e = 0``, so the closed loop's Jacobian there is
   the open loop's ``A(0)``, with eigenvalues ``0, +-j w_r``, for *any* gains. The fuzzy
   model is exact on its box (5 premises, 32 rules), so at ``e = 0`` the blend of the vertex
   ``B_m`` is ``B(0) = 0`` and the blended closed loop is ``A(0)``; the Tanaka-Wang cross-term
   conditions, which imply ``A(z) X + X A(z)^T - ... < 0`` at every point of the box, would
   then need ``A(0) X + X A(0)^T < 0``, impossible since ``A(0)`` has the left eigenvector
   ``(0, 0, 1)`` with eigenvalue 0 (a dual certificate built on this, and the solver's sharper
   one, are re-checked with numpy in :mod:`formation_lib.studies.literal_certificate`: with
   ``I <= X <= kappa I`` the best margin is at most -0.017 for every ``kappa``, not 0 within
   round-off). The paper's (18) without cross terms only asks each vertex
   to be stable with its own gain, which is feasible and certifies nothing: simulated from
   ``(0, -0.5, 0)`` that loop keeps a position error of about 0.1 m and a heading error of
   about -0.05 rad for hundreds of seconds.
2. **Kanayama with LMI-certified constant gains** (:func:`design_kanayama_lmi`): the closed
   loop of eq. (12) is ``e' = A(z) e`` with
   ``A = [[-k_x, w_d, 0], [-w_d, 0, v_r sinc e_theta], [0, -k_y v_r, -k_theta v_r sinc e_theta]]``
   and ``w_d = w_r + v_r (k_y e_y + k_theta sin e_theta)``, a polytope over the premises
   ``(w_d, v_r, sinc e_theta)``. Putting the turn rate ``w_d`` on the skew entries keeps
   the rotation of the error frame (a rotation conserves ``e_x^2 + e_y^2``, which Kanayama's
   own Lyapunov function uses) out of the sign of ``V'``. Gains are searched on a grid for
   the largest certified decay rate; with the default region the best is
   ``(k_x, k_y, k_theta) = (2, 1, 2)`` at about 0.077 1/s, limited by the slowest follower
   (``v_r = 0.2`` m/s) and by the wide range of ``w_d`` the gains themselves create.
3. **Textbook T-S PDC** (:func:`design_pdc`): ``v = v_r cos e_theta + v_b``,
   ``w = w_r + w_b``, ``u_b = (v_b, w_b) = -sum_m h_m(z) F_m e``, with the exact error
   dynamics ``e' = A(z) e + B(z) u_b``,
   ``A = [[0, w_r, 0], [-w_r, 0, v_r sinc e_theta], [0, 0, 0]]``,
   ``B = [[-1, e_y], [0, -e_x], [0, -1]]``. Premises ``(w_r, v_r sinc e_theta, e_x, e_y)``;
   a premise whose range is a single value (the default ``w_r``) adds no rule, so the
   default has the paper's three premises and ``2^3 = 8`` rules (not the printed "r = 3").

LMIs (Tanaka & Wang 2001), with ``G_ij = A_i X + X A_i^T - B_i M_j - M_j^T B_i^T``:
stability with decay rate ``alpha`` (paper's 18, cross terms added)
``G_ii + 2 alpha X < 0`` for every rule and ``(G_ij + G_ji)/2 + 2 alpha X < 0`` for every
pair ``i < j`` (so ``V' <= -2 alpha V``); initial condition (19)
``[[1, e0^T], [e0, X]] > 0``; input bound (20) in wheel space (below); output bound (21)
``[[X, X c_k], [c_k^T X, lambda_k^2]] > 0`` with ``c_k`` the unit vectors and ``lambda_k`` the
region's half-widths, which keeps the certified ellipsoid ``e^T P e <= 1`` inside the box where
the fuzzy model is exact -- without it the certificate would be about a model the robot leaves.

Choices the paper leaves open, and the reading taken:

* Input bound (20). The paper bounds ``||u||`` by an unstated ``mu``. The limit that matters is
  the 15 rad/s wheel speed, ``|v_d +- L w_d| <= R omega_max``; the feed-forward part is at most
  ``v_r,max + L |w_r|_max``, so the feedback must satisfy ``|v_b +- L w_b| <= mu`` with
  ``mu = R omega_max - v_r,max - L |w_r|_max`` [m/s] (1.2625 m/s for the defaults), imposed as
  ``[[X, M_i^T T_s^T], [T_s M_i, mu^2]] > 0`` with ``T_s = [1, +-L]`` (Tanaka & Wang's (20) on
  the output ``T_s u``). ``mu`` can be given directly to override.
* Region (where the sector model is exact): ``|e_x| <= 0.75 m``, ``|e_y| <= 0.75 m``,
  ``|e_theta| <= 1 rad``, ``v_r in [0.2, 0.8] m/s``, ``w_r = -0.25 rad/s`` by default, which
  covers the leader and both followers of the default formation and contains the paper's
  initial error ``(0, -0.5, 0)`` with room for its transient.
* Objective: the LMIs leave the solution open; the designs maximise ``log det X`` (the volume of
  the certified ellipsoid, Tanaka & Wang Sec. 3.3's region-of-attraction objective), which
  makes ``X`` unique and, through (20), keeps the gains as small as the decay rate allows.
* Strictness: every ``< 0`` / ``> 0`` is imposed with an explicit margin (``1e-5`` by default).
* Time-varying ``v_r``, ``w_r``: ``P`` is common to every vertex, so the certificate holds for
  any variation inside the stated ranges.

Sources: Y. Kanayama et al., ICRA 1990 (eq. 12); K. Tanaka, H. O. Wang, *Fuzzy Control Systems
Design and Analysis*, Wiley 2001 (Chs. 2-3).
"""

from __future__ import annotations

import dataclasses
import functools
import threading
from dataclasses import dataclass

import numpy as np

from formation_lib._compiled import CONTROLLER_KIND, CompiledController
from formation_lib.checks import real
from formation_lib.control.conditions import (
    CertificationStatus,
    Region,
    _check_e0_points,
    _e0_points,
    _freeze,
    _initial_block,
    _LevelSet,
    _region_blocks,
    _stability_blocks,
    _volume_objective,
    _wheel_rows,
    input_bound,
    sinc,
)
from formation_lib.control.fuzzy import Premise, SectorRules, compiled_tables
from formation_lib.control.lmi import Block, BlockMargin, LmiProblem
from formation_lib.diskcache import disk_cached
from formation_lib.paper import PAPER
from formation_lib.reference.curves import ReferenceState
from formation_lib.robot.params import RobotParams

__all__ = ["pdc_error_model", "pdc_rules", "pdc_premises", "PdcSpec", "PdcDesign", "design_pdc",
           "max_decay_rate", "PdcController"]



# --- reading 3: textbook T-S PDC ------------------------------------------------------------------


def pdc_error_model(error: np.ndarray, v_r, w_r) -> tuple[np.ndarray, np.ndarray]:
    """Exact error dynamics under ``v = v_r cos e_theta + v_b``, ``w = w_r + w_b``.

    ``e' = A e + B u_b`` (derived from eq. 11; checked with sympy in the tests).

    Parameters
    ----------
    error : array_like, shape (..., 3)
    v_r, w_r : array_like, shape (...)
        Reference velocities [m/s], [rad/s].

    Returns
    -------
    A : ndarray, shape (..., 3, 3)
        ``[[0, w_r, 0], [-w_r, 0, v_r sinc e_theta], [0, 0, 0]]``.
    B : ndarray, shape (..., 3, 2)
        ``[[-1, e_y], [0, -e_x], [0, -1]]``.
    """
    error = np.asarray(error, dtype=float)
    shape = error.shape[:-1]
    w = np.broadcast_to(np.asarray(w_r, dtype=float), shape)
    s = np.broadcast_to(np.asarray(v_r, dtype=float), shape) * sinc(error[..., 2])
    return _pdc_A(w, s), _pdc_B(error[..., 0], error[..., 1])


def _pdc_A(w, s) -> np.ndarray:
    w = np.asarray(w, dtype=float)
    A = np.zeros((*w.shape, 3, 3))
    A[..., 0, 1], A[..., 1, 0], A[..., 1, 2] = w, -w, s
    return A


def _pdc_B(ex, ey) -> np.ndarray:
    ex = np.asarray(ex, dtype=float)
    B = np.zeros((*ex.shape, 3, 2))
    B[..., 0, 0], B[..., 0, 1], B[..., 1, 1], B[..., 2, 1] = -1.0, ey, -ex, -1.0
    return B


def pdc_rules(region: Region) -> SectorRules:
    """Rules of the PDC model: premises ``(w_r, v_r sinc e_theta, e_x, e_y)`` over ``region``.

    ``v_r sinc e_theta`` lies in ``[v_r,min sinc(etheta), v_r,max]`` (``sinc`` decreases on
    ``[0, pi)``). A constant ``w_r`` adds no rule: 8 rules by default, 16 if ``w_r`` varies.
    """
    return SectorRules((
        Premise("w_r", *region.w_r),
        Premise("v_r sinc(e_theta)", region.v_r[0] * float(sinc(region.etheta)), region.v_r[1]),
        Premise("e_x", -region.ex, region.ex),
        Premise("e_y", -region.ey, region.ey),
    ))


def pdc_premises(error: np.ndarray, v_r, w_r) -> np.ndarray:
    """Premise values ``(w_r, v_r sinc e_theta, e_x, e_y)``, shape (..., 4)."""
    error = np.asarray(error, dtype=float)
    shape = error.shape[:-1]
    w = np.broadcast_to(np.asarray(w_r, dtype=float), shape)
    v = np.broadcast_to(np.asarray(v_r, dtype=float), shape)
    return np.stack((w, v * sinc(error[..., 2]), error[..., 0], error[..., 1]), axis=-1)


def _pdc_vertices(rules: SectorRules) -> tuple[np.ndarray, np.ndarray]:
    z = rules.vertices
    return _pdc_A(z[:, 0], z[:, 1]), _pdc_B(z[:, 2], z[:, 3])


@dataclass(frozen=True)
class PdcSpec:
    """What a PDC design must achieve (hashable: designs are cached per spec).

    Attributes
    ----------
    region : Region
        Where the fuzzy model is exact and the certificate lives.
    alpha : float
        Required decay rate [1/s], >= 0: ``V' <= -2 alpha V``, so ``|e|`` decays at least like
        ``exp(-alpha t)`` in the ``P`` norm. Default 0.15 1/s, about 70 % of the largest rate
        certifiable with the default region and bounds (0.2175 1/s, :func:`max_decay_rate`),
        leaving the solver an interior point; in the full loop from ``(0, -0.5, 0)`` rates of
        0.1, 0.15 and 0.2 1/s settle (4e-3 m) in 10.9, 11.1 and 13.4 s, so pushing the rate
        buys nothing there.
    initial_error : (e_x, e_y, e_theta), k such rows, or None
        ``e(0)`` for LMI (19); default the paper's ``(0, -0.5, 0)``; k rows impose (19) at each
        (the robots of a formation that share the controller).
    wheel_limit : float or None
        Wheel-speed limit [rad/s] for the input bound (20); None for no bound.
    mu : float or None
        Direct bound on ``|v_b +- L w_b|`` [m/s], overriding ``wheel_limit``.
    robot : RobotParams
        Gives ``R`` and ``L`` for the wheel-speed bound.
    margin : float
        Strictness margin of every LMI, > 0.
    solver, fallback_solver : str
        ``"CLARABEL"`` / ``"SCS"``.
    cross_terms : bool
        Impose the Tanaka-Wang pair conditions (True: sound; False only for comparison).
    gain_penalty : float
        Weight rho >= 0 of ``- rho sum_m ||M_m||_F`` added to the objective ``log det X``: small,
        it leaves the ellipsoid almost unchanged and keeps the gains bounded without (20).
    """

    region: Region = Region()
    alpha: float = 0.15
    initial_error: tuple | None = PAPER.initial_error
    wheel_limit: float | None = PAPER.wheel_limit
    mu: float | None = None
    robot: RobotParams = RobotParams()
    margin: float = 1e-5
    solver: str = "CLARABEL"
    fallback_solver: str | None = "SCS"
    cross_terms: bool = True
    gain_penalty: float = 1e-2

    def __post_init__(self) -> None:
        if not isinstance(self.region, Region):
            raise ValueError(f"region must be a Region, got {self.region!r}")
        a = real("alpha [1/s]", self.alpha)
        if a < 0:
            raise ValueError(f"alpha must be >= 0 1/s, got {a}")
        object.__setattr__(self, "initial_error", _check_e0_points(self.initial_error))
        if real("gain_penalty", self.gain_penalty) < 0:
            raise ValueError(f"gain_penalty must be >= 0, got {self.gain_penalty}")
        input_bound(self.region, self.robot, self.wheel_limit, self.mu)


@dataclass(frozen=True, eq=False, repr=False)  # repr: _LevelSet.summary
class PdcDesign(_LevelSet):
    """A certified T-S PDC design (reading 3).

    Attributes
    ----------
    spec : PdcSpec
    rules : SectorRules
    X, P : ndarray, shape (3, 3)
        ``X = P^-1``; certified set ``e^T P e <= 1``.
    F : ndarray, shape (n_rules, 2, 3)
        Rule gains ``F_m = M_m X^-1`` (rows: ``v_b`` [m/s], ``w_b`` [rad/s] per unit error).
    alpha : float
        Certified decay rate [1/s].
    mu : float or None
        Input bound used in (20) [m/s].
    solver, solver_version, status : str
    solve_time : float
        [s], cvxpy call including canonicalisation.
    margins : tuple of BlockMargin
        Every LMI block recomputed with numpy (positive = right sign).
    source : str
        ``"solved"`` (this session's solve) or where a stored design was read from
        (:mod:`formation_lib.control.stored`: ``P`` and ``F`` are then the file's rounded
        values, ``X = P^-1``, the margins recomputed on loading).
    """

    spec: PdcSpec
    rules: SectorRules
    X: np.ndarray
    P: np.ndarray
    F: np.ndarray
    alpha: float
    mu: float | None
    solver: str
    solver_version: str
    status: str
    solve_time: float
    margins: tuple[BlockMargin, ...]
    source: str = "solved"

    design_name = "pdc"

    @property
    def alpha_requested(self) -> float:
        """The decay rate the spec asked for [1/s]."""
        return float(self.spec.alpha)

    def controller(self, certification: CertificationStatus | None = None) -> PdcController:
        """The kinematic law, carrying ``certification`` (default: :meth:`certification`)."""
        return PdcController(self, certification)


def _pdc_problem(spec: PdcSpec, rules: SectorRules, mu: float | None) -> LmiProblem:
    return LmiProblem(3, [(2, 3)] * rules.n_rules, _pdc_builder(spec, rules, mu),
                      objective=_volume_objective(spec.gain_penalty), margin=spec.margin,
                      solver=spec.solver, fallback_solver=spec.fallback_solver)


def _shared_problem(spec: PdcSpec) -> LmiProblem:
    """:func:`_pdc_problem` of ``spec``'s own rules and input bound, one per spec up to its
    decay rate and per thread, reused by every solve of a design search (cached).

    ``alpha`` is a cvxpy ``Parameter`` of the problem, so the feasibility solves of a
    bisection and the design at its last rate (:mod:`formation_lib.control.adaptive`), and
    :func:`design_pdc` of the same request at another rate, pose and canonicalise it once
    instead of once each (~0.4 s each). A design from a reused problem is bit for bit the one
    from a fresh problem (X and the gains, checked on five specs, boundary solves included):
    CLARABEL starts from scratch at every solve, and the fallback solve starts cold
    (:meth:`LmiProblem.solve`). One problem per thread: its variables hold one solve's values.
    """
    return _problem_for(dataclasses.replace(spec, alpha=0.0), threading.get_ident())


@functools.lru_cache(maxsize=32)
def _problem_for(spec: PdcSpec, thread: int) -> LmiProblem:
    return _pdc_problem(spec, pdc_rules(spec.region),
                        input_bound(spec.region, spec.robot, spec.wheel_limit, spec.mu))


def _pdc_builder(spec: PdcSpec, rules: SectorRules, mu: float | None):
    """The numpy block builder of the PDC LMIs (18)-(21) (:data:`~formation_lib.control.lmi.
    BlockBuilder`): posed in cvxpy by :func:`_pdc_problem`, re-checked alone for a stored
    design (:mod:`formation_lib.control.stored`)."""
    A, B = _pdc_vertices(rules)
    wheel = _wheel_rows(spec.robot.L)

    def build(X, M, alpha, bmat):
        out = _stability_blocks(A, B, X, M, alpha, spec.cross_terms)
        for point in _e0_points(spec.initial_error):
            out.append(_initial_block(X, point, bmat))
        if mu is not None:
            for i in range(rules.n_rules):
                for name, T in wheel:
                    TM = T @ M[i]
                    out.append((Block("input bound (20)", (i,), ">0", True, name),
                                bmat([[X, TM.mT], [TM, np.full((1, 1), mu**2)]])))
        out += _region_blocks(X, spec.region, bmat)
        return out

    return build


@functools.lru_cache(maxsize=64)
@disk_cached  # opt-in (FORMATION_LIB_CACHE_DIR, set by make figures)
def design_pdc(spec: PdcSpec = PdcSpec()) -> PdcDesign:
    """Solve and certify the T-S PDC design of reading 3 (cached per ``spec``).

    This always solves (cvxpy). The default runs do not call it for the default spec: they read
    the committed design (:func:`formation_lib.control.stored.stored_design`, written by
    ``make designs`` from this function's result), whose digits do not depend on the machine.

    Parameters
    ----------
    spec : PdcSpec

    Returns
    -------
    PdcDesign
        Arrays are read-only (the object is shared by the cache).

    Raises
    ------
    LmiInfeasibleError
        The region, bounds or decay rate admit no design; the message says which optional LMI
        family (19, 20, 21), dropped alone, would make it feasible. No gains are returned.
    CertificateError
        A block recomputed with numpy has the wrong sign (family and rule pair named).
    """
    rules = pdc_rules(spec.region)
    mu = input_bound(spec.region, spec.robot, spec.wheel_limit, spec.mu)
    sol = _shared_problem(spec).solve(spec.alpha)
    F = np.stack(sol.F)
    _freeze(sol.X, sol.P, F)
    return PdcDesign(spec=spec, rules=rules, X=sol.X, P=sol.P, F=F, alpha=sol.alpha, mu=mu,
                     solver=sol.solver, solver_version=sol.solver_version, status=sol.status,
                     solve_time=sol.solve_time, margins=sol.margins)


@functools.lru_cache(maxsize=16)
def max_decay_rate(spec: PdcSpec = PdcSpec(), hi: float = 3.0, tol: float = 1e-3) -> float:
    """Largest decay rate [1/s] the PDC LMIs of ``spec`` certify, by bisection up to ``hi``.

    ``spec.alpha`` is ignored; returns the last feasible bisection point (``tol`` [1/s]).
    """
    return _shared_problem(spec).max_alpha(hi, tol)




class PdcController:
    """PDC kinematic law of reading 3, vectorised over robots and rules.

    ``v_d = v_r cos e_theta + v_b``, ``w_d = w_r + w_b``,
    ``(v_b, w_b) = -sum_m h_m(z) F_m e`` with ``z = (w_r, v_r sinc e_theta, e_x, e_y)``.
    Premises outside the design region are clipped (the law stays defined, the certificate
    does not cover it; see :meth:`PdcDesign.certifies`).

    Parameters
    ----------
    design : PdcDesign
    certification : CertificationStatus, optional
        What the certificate covers for the run this controller was made for (default: the
        design's own, :meth:`PdcDesign.certification`); ``print(controller.certification)``.
    """

    def __init__(self, design: PdcDesign,
                 certification: CertificationStatus | None = None) -> None:
        self.design = design
        self.certification = design.certification() if certification is None else certification

    def compiled_form(self, n_robots: int) -> CompiledController:
        """The kernel's tables: 4 premises, rule gains (n_rules, 2, 3)."""
        return compiled_tables(self.design.rules, self.design.F, CONTROLLER_KIND["pdc"],
                               n_robots)

    def feedback(self, error: np.ndarray, v_r, w_r) -> np.ndarray:
        """``u_b = (v_b [m/s], w_b [rad/s])``, shape (..., 2)."""
        error = np.asarray(error, dtype=float)
        h = self.design.rules.memberships(pdc_premises(error, v_r, w_r))
        gain = np.einsum("...m,mij->...ij", h, self.design.F)
        return -np.einsum("...ij,...j->...i", gain, error)

    def __call__(self, t: float, error: np.ndarray, ref: ReferenceState
                 ) -> tuple[np.ndarray, np.ndarray]:
        u = self.feedback(error, ref.v, ref.w)
        return ref.v * np.cos(error[:, 2]) + u[:, 0], ref.w + u[:, 1]

    def __repr__(self) -> str:
        return (f"PdcController({self.design.rules.n_rules} rules, alpha = "
                f"{self.design.alpha:.3g} 1/s)")


