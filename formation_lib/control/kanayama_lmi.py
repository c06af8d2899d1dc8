"""Reading 2 of eqs. (12)-(21): Kanayama's law (eq. 12) with constant gains certified by LMIs.

See :mod:`formation_lib.control.pdc` for the three readings and the LMI families.
"""

from __future__ import annotations

import functools
import itertools
import math
import time
from dataclasses import dataclass

import numpy as np

from formation_lib.checks import POSITIVE, real
from formation_lib.control.conditions import (
    CertificationStatus,
    Region,
    _check_e0_points,
    _e0_points,
    _freeze,
    _initial_block,
    _LevelSet,
    _region_blocks,
    _volume_objective,
    input_bound,
    sinc,
)
from formation_lib.control.fuzzy import Premise, SectorRules
from formation_lib.control.kanayama import Kanayama, KanayamaGains
from formation_lib.control.lmi import Block, BlockMargin, LmiError, LmiInfeasibleError, LmiProblem
from formation_lib.diskcache import disk_cached
from formation_lib.paper import PAPER
from formation_lib.robot.params import RobotParams

__all__ = ["kanayama_error_model", "kanayama_rules", "kanayama_premises", "KanayamaLmiSpec",
           "KanayamaLmiDesign", "CertifiedKanayama", "design_kanayama_lmi"]



# --- reading 2: Kanayama with LMI-certified constant gains ---------------------------------------


def kanayama_error_model(error: np.ndarray, v_r, w_r, gains: KanayamaGains) -> np.ndarray:
    """Closed-loop matrix ``A(e)`` of eq. (12) in eq. (11): ``e' = A(e) e`` exactly.

    Returns ndarray, shape (..., 3, 3):
    ``[[-k_x, w_d, 0], [-w_d, 0, v_r sinc e_theta], [0, -k_y v_r, -k_theta v_r sinc e_theta]]``
    with ``w_d = w_r + v_r (k_y e_y + k_theta sin e_theta)``.
    """
    return _kanayama_A(kanayama_premises(error, v_r, w_r, gains), gains)


def _kanayama_A(z: np.ndarray, gains: KanayamaGains) -> np.ndarray:
    z = np.asarray(z, dtype=float)
    wd, v, s = z[..., 0], z[..., 1], z[..., 2]
    A = np.zeros((*wd.shape, 3, 3))
    A[..., 0, 0] = -gains.kx
    A[..., 0, 1], A[..., 1, 0] = wd, -wd
    A[..., 1, 2] = v * s
    A[..., 2, 1] = -gains.ky * v
    A[..., 2, 2] = -gains.ktheta * v * s
    return A


def kanayama_rules(region: Region, gains: KanayamaGains) -> SectorRules:
    """Rules for reading 2: premises ``(w_d, v_r, sinc e_theta)`` over ``region``, 8 rules.

    ``w_d`` ranges over ``w_r +- v_r,max (k_y ey + k_theta max|sin e_theta|)``. ``A`` is
    bilinear in ``(v_r, sinc e_theta)``, so the product memberships stay exact; a single premise
    ``v_r sinc e_theta`` would instead need ``v_r`` as a second, independent premise and admit
    impossible vertices such as ``v_r = 0.2``, ``v_r sinc e_theta = 0.8``, which cut the
    certifiable decay rate several-fold.
    """
    k = region.v_r[1] * (gains.ky * region.ey + gains.ktheta * region.sin_bound)
    return SectorRules((
        Premise("w_d", region.w_r[0] - k, region.w_r[1] + k),
        Premise("v_r", *region.v_r),
        Premise("sinc(e_theta)", float(sinc(region.etheta)), 1.0),
    ))


def kanayama_premises(error: np.ndarray, v_r, w_r, gains: KanayamaGains) -> np.ndarray:
    """Premise values ``(w_d, v_r, sinc e_theta)``, shape (..., 3)."""
    error = np.asarray(error, dtype=float)
    shape = error.shape[:-1]
    v = np.broadcast_to(np.asarray(v_r, dtype=float), shape)
    w = np.broadcast_to(np.asarray(w_r, dtype=float), shape)
    wd = w + v * (gains.ky * error[..., 1] + gains.ktheta * np.sin(error[..., 2]))
    return np.stack((wd, v, sinc(error[..., 2])), axis=-1)




@dataclass(frozen=True)
class KanayamaLmiSpec:
    """What the certified constant-gain Kanayama design must achieve (hashable, cached).

    Attributes
    ----------
    region, initial_error, wheel_limit, mu, robot, margin, solver, fallback_solver
        As in :class:`PdcSpec`. The input bound (20) here is on the wheel references'
        feedback part ``|k_x e_x +- L v_r (k_y e_y + k_theta sin e_theta)| <= mu``.
    kx_grid, ky_grid, ktheta_grid : tuple of float
        Candidate gains [1/s], [1/m^2], [1/m]; every combination is tried and the one with the
        largest certified decay rate kept (ties: the first in grid order).
    alpha_max : float
        Upper end of the decay-rate bisection [1/s].
    alpha_tol : float
        Bisection tolerance [1/s]; the certified rate is the last feasible bisection point.
    """

    region: Region = Region()
    initial_error: tuple | None = PAPER.initial_error
    wheel_limit: float | None = PAPER.wheel_limit
    mu: float | None = None
    robot: RobotParams = RobotParams()
    margin: float = 1e-5
    solver: str = "CLARABEL"
    fallback_solver: str | None = "SCS"
    kx_grid: tuple[float, ...] = (1.0, 2.0, 4.0)
    ky_grid: tuple[float, ...] = (0.25, 0.5, 1.0)
    ktheta_grid: tuple[float, ...] = (1.0, 1.5, 2.0, 3.0)
    alpha_max: float = 1.0
    alpha_tol: float = 2e-3

    def __post_init__(self) -> None:
        if not isinstance(self.region, Region):
            raise ValueError(f"region must be a Region, got {self.region!r}")
        object.__setattr__(self, "initial_error", _check_e0_points(self.initial_error))
        for name in ("kx_grid", "ky_grid", "ktheta_grid"):
            grid = tuple(float(g) for g in getattr(self, name))
            if not grid or not all(math.isfinite(g) and g > 0 for g in grid):
                raise ValueError(f"{name} must be a non-empty sequence of gains > 0, got "
                                 f"{getattr(self, name)!r}")
            object.__setattr__(self, name, grid)
        real("alpha_max [1/s]", self.alpha_max, POSITIVE)
        real("alpha_tol [1/s]", self.alpha_tol, POSITIVE)
        input_bound(self.region, self.robot, self.wheel_limit, self.mu)


@dataclass(frozen=True, eq=False, repr=False)  # repr: _LevelSet.summary
class KanayamaLmiDesign(_LevelSet):
    """Constant Kanayama gains with a quadratic certificate (reading 2).

    Attributes
    ----------
    spec : KanayamaLmiSpec
    gains : KanayamaGains
        The chosen gains.
    rules : SectorRules
        The polytope the certificate covers (depends on the gains).
    X, P : ndarray, shape (3, 3)
    alpha : float
        Certified decay rate [1/s] of the chosen gains.
    grid_alpha : tuple of ((kx, ky, ktheta), alpha)
        Certified decay rate of every grid point that beat the best earlier point (``nan``
        where none is certifiable, or where the point was ruled out by a single feasibility
        check just above the best rate found before it).
    mu : float or None
    solver, solver_version, status : str
    solve_time : float
        Final certification solve [s].
    search_time : float
        Whole grid search [s].
    margins : tuple of BlockMargin
    """

    spec: KanayamaLmiSpec
    gains: KanayamaGains
    rules: SectorRules
    X: np.ndarray
    P: np.ndarray
    alpha: float
    grid_alpha: tuple
    mu: float | None
    solver: str
    solver_version: str
    status: str
    solve_time: float
    search_time: float
    margins: tuple[BlockMargin, ...]

    design_name = "kanayama-lmi"

    @property
    def alpha_requested(self) -> float:
        """The upper end of the decay-rate search [1/s] (the design maximises the rate)."""
        return float(self.spec.alpha_max)

    def controller(self, certification: CertificationStatus | None = None) -> CertifiedKanayama:
        """Kanayama's law with the chosen gains, carrying the design and ``certification``."""
        return CertifiedKanayama(self, certification)


class CertifiedKanayama(Kanayama):
    """:class:`Kanayama` with LMI-certified gains: the certificate travels with the law.

    Runs exactly as ``Kanayama(design.gains)`` (same compiled form, so the compiled engine runs
    it); adds ``design`` (``P``, ``alpha``, region) and ``certification``.

    Parameters
    ----------
    design : KanayamaLmiDesign
    certification : CertificationStatus, optional
        Default: :meth:`KanayamaLmiDesign.certification` at the design's own (19) points.
    """

    def __init__(self, design: KanayamaLmiDesign,
                 certification: CertificationStatus | None = None) -> None:
        super().__init__(design.gains)
        self.design = design
        self.certification = design.certification() if certification is None else certification

    def __repr__(self) -> str:
        return f"CertifiedKanayama({self.gains}, alpha = {self.design.alpha:.3g} 1/s)"


def _kanayama_problem(spec: KanayamaLmiSpec, mu: float | None, gains: KanayamaGains
                      ) -> tuple[LmiProblem, SectorRules]:
    rules = kanayama_rules(spec.region, gains)
    A = _kanayama_A(rules.vertices, gains)
    L = spec.robot.L
    # feedback part of v_d +- L w_d is g^T e, g = (k_x, +-L k_y v_r, +-L k_theta v_r sinc e_theta),
    # affine in v_r and in sinc e_theta separately: its largest value over the ellipsoid is at
    # one of the 4 vertices of (v_r, sinc), for each wheel
    g_vectors = [(f"{'right' if sign > 0 else 'left'} wheel, v_r = {v:g}, sinc = {s:.4g}",
                  np.array([[gains.kx], [sign * L * gains.ky * v],
                            [sign * L * gains.ktheta * v * s]]))
                 for v in spec.region.v_r for s in (float(sinc(spec.region.etheta)), 1.0)
                 for sign in (1.0, -1.0)]

    def build(X, M, alpha, bmat):
        out = [(Block("stability (18), rule", (m,)), A[m] @ X + X @ A[m].T + 2 * alpha * X)
               for m in range(rules.n_rules)]
        for point in _e0_points(spec.initial_error):
            out.append(_initial_block(X, point, bmat))
        if mu is not None:
            for detail, g in g_vectors:
                xg = X @ g
                out.append((Block("input bound (20)", (), ">0", True, detail),
                            bmat([[np.full((1, 1), mu**2), xg.mT], [xg, X]])))
        out += _region_blocks(X, spec.region, bmat)
        return out

    problem = LmiProblem(3, [], build, objective=_volume_objective(0.0), margin=spec.margin,
                         solver=spec.solver, fallback_solver=spec.fallback_solver)
    return problem, rules


@functools.lru_cache(maxsize=16)
@disk_cached  # opt-in (FORMATION_LIB_CACHE_DIR, set by make figures and make test): a grid search
def design_kanayama_lmi(spec: KanayamaLmiSpec = KanayamaLmiSpec()) -> KanayamaLmiDesign:
    """Choose constant Kanayama gains on a grid by the largest certified decay rate (cached).

    For each grid point the decay rate is maximised by bisection over the LMIs (18) (no
    cross terms: the gains are constant, so the closed loop is the polytope
    ``sum_m h_m A_m`` itself), (19), (20) and (21); the best point is then solved once more
    (maximising ``log det X``) and every block re-checked with numpy.

    Raises
    ------
    LmiInfeasibleError
        No grid point is certifiable over the region with the requested bounds.
    CertificateError
        A recomputed block has the wrong sign.
    """
    start = time.perf_counter()
    mu = input_bound(spec.region, spec.robot, spec.wheel_limit, spec.mu)
    grid = []
    best = None
    for kx, ky, kt in itertools.product(spec.kx_grid, spec.ky_grid, spec.ktheta_grid):
        gains = KanayamaGains(kx=kx, ky=ky, ktheta=kt)
        problem, _ = _kanayama_problem(spec, mu, gains)
        # a point that is not feasible just above the best rate so far cannot win: one solve
        # decides it instead of a whole bisection (the search's cost is its number of solves)
        floor = 0.0 if best is None else best[1] + spec.alpha_tol
        # likewise a point infeasible at rate 0 (max_alpha would first diagnose it: 3 solves)
        if not problem.is_feasible(floor):
            grid.append(((kx, ky, kt), math.nan))
            continue
        try:
            alpha = problem.max_alpha(spec.alpha_max, spec.alpha_tol, lo=floor,
                                      lo_feasible=True)
        except LmiInfeasibleError:
            alpha = math.nan
        grid.append(((kx, ky, kt), alpha))
        if not math.isnan(alpha) and (best is None or alpha > best[1]):
            best = (gains, alpha)
    if best is None:
        # rerun the first point to get a diagnosed message naming the blocking family
        first = KanayamaGains(kx=spec.kx_grid[0], ky=spec.ky_grid[0],
                              ktheta=spec.ktheta_grid[0])
        try:
            _kanayama_problem(spec, mu, first)[0].solve(0.0)
        except LmiError as exc:
            raise LmiInfeasibleError(f"no gain on the grid is certifiable: {exc}",
                                     status=exc.status) from None
        raise LmiInfeasibleError("no gain on the grid is certifiable")  # pragma: no cover
    gains, alpha = best
    problem, rules = _kanayama_problem(spec, mu, gains)
    sol = problem.solve(alpha)
    _freeze(sol.X, sol.P)
    return KanayamaLmiDesign(spec=spec, gains=gains, rules=rules, X=sol.X, P=sol.P,
                             alpha=sol.alpha, grid_alpha=tuple(grid), mu=mu, solver=sol.solver,
                             solver_version=sol.solver_version, status=sol.status,
                             solve_time=sol.solve_time, search_time=time.perf_counter() - start,
                             margins=sol.margins)


