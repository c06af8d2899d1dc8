"""The design region and the Tanaka-Wang LMI condition families shared by the certified designs.

Region (where the sector model is exact), the input bound ``mu`` of LMI (20) in wheel space, the
certified level set ``e^T P e <= 1`` and the blocks of (18)-(21) as functions of the decision
variables; see :mod:`formation_lib.control.pdc` for the reading of each condition.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from formation_lib._lazy import cvxpy as cp  # imported at first use (~2 s)
from formation_lib.checks import POSITIVE, real, real_pair
from formation_lib.control.certificate import CertificationStatus
from formation_lib.control.lmi import Block
from formation_lib.robot.params import RobotParams

__all__ = ["sinc", "Region", "input_bound", "VELOCITY_TOL", "CertificationStatus"]

VELOCITY_TOL = 1e-7
"""Round-off allowance [m/s, rad/s] when reference velocities are checked against a region.

Reference velocities that are one value physically differ in floating point: a follower's
``w_r`` through the formation geometry is ``-0.25000000000000006`` where the leader's is
``-0.25``, and the followers' integrated headings (DOP853 dense output, tolerance 1e-12) make
``w_r`` wobble by up to 1.6e-9 rad/s over 60 s on the default formation (measured). An exact
comparison refuses the formation's own robots; 1e-7 is 60 times that wobble and far below
anything physical. The certificate survives it: the vertex matrices are affine in ``v_r`` and
``w_r`` with coefficients at most ``1 + k_y + k_theta`` (<= 5 on the default Kanayama grid, 1
for PDC), so a velocity 1e-7 outside the box moves a block ``A X + X A^T`` by at most
``2 * 5e-7 ||X||`` (Frobenius over the entries concerned), with ``||X|| <= trace X <= ex^2 +
ey^2 + etheta^2`` by the output bound (21) (2.1 for the default region): 2.1e-6 at most, under
the 1e-5 strictness margin every block is solved with.
"""



def sinc(x: np.ndarray) -> np.ndarray:
    """Unnormalised ``sin(x)/x`` with ``sinc(0) = 1`` (numpy's ``sinc`` is ``sin(pi x)/(pi x)``)."""
    return np.sinc(np.asarray(x, dtype=float) / np.pi)


# --- region -------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Region:
    """Box of errors and reference velocities over which a fuzzy model is exact.

    Attributes
    ----------
    ex, ey : float
        Half-widths of ``|e_x| <= ex`` and ``|e_y| <= ey`` [m], > 0.
    etheta : float
        Half-width of ``|e_theta| <= etheta`` [rad], in (0, pi) (``sinc`` stays positive).
    v_r : (float, float)
        Range of the reference speed [m/s], ``0 < lo <= hi``. Default ``(0.2, 0.8)``: the
        followers of the default formation on the default circle.
    w_r : (float, float)
        Range of the reference turn rate [rad/s]. Default ``(-0.25, -0.25)``: the default
        clockwise circle, where every robot of the formation turns at the same rate.
    """

    ex: float = 0.75
    ey: float = 0.75
    etheta: float = 1.0
    v_r: tuple[float, float] = (0.2, 0.8)
    w_r: tuple[float, float] = (-0.25, -0.25)

    def __post_init__(self) -> None:
        real("Region.ex [m]", self.ex, POSITIVE)
        real("Region.ey [m]", self.ey, POSITIVE)
        th = real("Region.etheta [rad]", self.etheta, POSITIVE)
        if not th < math.pi:
            raise ValueError(f"Region.etheta must lie in (0, pi) rad, got {th}")
        object.__setattr__(self, "v_r", real_pair("Region.v_r [m/s]", self.v_r, bounds=POSITIVE))
        object.__setattr__(self, "w_r", real_pair("Region.w_r [rad/s]", self.w_r))

    @property
    def half_widths(self) -> np.ndarray:
        """``(ex, ey, etheta)``, shape (3,)."""
        return np.array([self.ex, self.ey, self.etheta])

    @property
    def sin_bound(self) -> float:
        """``max |sin e_theta|`` over the region."""
        return math.sin(min(self.etheta, math.pi / 2))

    def contains(self, error: np.ndarray, v_r=None, w_r=None) -> np.ndarray:
        """Whether errors (and, when given, reference velocities) lie in the region.

        Parameters
        ----------
        error : array_like, shape (..., 3)
        v_r, w_r : array_like, shape (...), optional

        Returns
        -------
        ndarray of bool, shape (...)
        """
        error = np.asarray(error, dtype=float)
        ok = np.all(np.abs(error) <= self.half_widths, axis=-1)
        # velocities with the round-off allowance VELOCITY_TOL (see there for why it is sound)
        if v_r is not None:
            v_r = np.asarray(v_r, dtype=float)
            ok = ok & (v_r >= self.v_r[0] - VELOCITY_TOL) & (v_r <= self.v_r[1] + VELOCITY_TOL)
        if w_r is not None:
            w_r = np.asarray(w_r, dtype=float)
            ok = ok & (w_r >= self.w_r[0] - VELOCITY_TOL) & (w_r <= self.w_r[1] + VELOCITY_TOL)
        return ok

    def covers(self, v_r: tuple[float, float], w_r: tuple[float, float]) -> bool:
        """Whether the velocity ranges ``v_r``, ``w_r`` (lo, hi) lie in the region's (round-off
        allowance :data:`VELOCITY_TOL`)."""
        return bool(self.v_r[0] - VELOCITY_TOL <= v_r[0] and v_r[1] <= self.v_r[1] + VELOCITY_TOL
                    and self.w_r[0] - VELOCITY_TOL <= w_r[0]
                    and w_r[1] <= self.w_r[1] + VELOCITY_TOL)

    def describe(self) -> str:
        """One line, 3 significant digits: the box and the velocity ranges."""
        def rng(lo, hi, unit):
            return f"= {lo:.3g} {unit}" if lo == hi else f"in [{lo:.3g}, {hi:.3g}] {unit}"
        return (f"|e_x| <= {self.ex:.3g} m, |e_y| <= {self.ey:.3g} m, |e_theta| <= "
                f"{self.etheta:.3g} rad, v_r {rng(*self.v_r, 'm/s')}, "
                f"w_r {rng(*self.w_r, 'rad/s')}")


def input_bound(region: Region, robot: RobotParams, wheel_limit: float | None,
                mu: float | None) -> float | None:
    """Bound ``mu`` [m/s] on the feedback part ``|v_b +- L w_b|`` of the wheel references.

    ``mu`` if given; otherwise ``R * wheel_limit - v_r,max - L * |w_r|_max`` (see the module
    docstring); None when both are None (no input bound).

    Raises
    ------
    ValueError
        If the feed-forward alone already reaches the wheel limit, or ``mu <= 0``.
    """
    if mu is not None:
        return real("mu [m/s]", mu, POSITIVE)
    if wheel_limit is None:
        return None
    limit = real("wheel_limit [rad/s]", wheel_limit, POSITIVE)
    feed = region.v_r[1] + robot.L * max(abs(region.w_r[0]), abs(region.w_r[1]))
    out = robot.R * limit - feed
    if not out > 0:
        raise ValueError(f"wheel_limit = {limit} rad/s leaves no room for feedback: the "
                         f"reference alone needs up to {feed / robot.R:.4g} rad/s "
                         f"(v_r up to {region.v_r[1]} m/s, |w_r| up to "
                         f"{max(abs(region.w_r[0]), abs(region.w_r[1]))} rad/s)")
    return out


def _check_e0(value) -> tuple[float, float, float] | None:
    if value is None:
        return None
    arr = np.asarray(value, dtype=float)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"initial_error must be None or 3 finite numbers (e_x [m], e_y [m], "
                         f"e_theta [rad]), got {value!r}")
    return tuple(float(v) for v in arr)


def _check_e0_points(value):
    """``initial_error`` of the certified designs: None, one ``(3,)`` error, or ``(k, 3)``
    (one per robot, for a formation that shares the controller; LMI (19) is then imposed at
    every point). Returned as None, a triple, or a tuple of triples."""
    if value is None:
        return None
    arr = np.asarray(value, dtype=float) if not isinstance(value, str) else np.array(())
    if arr.shape == (3,):
        return _check_e0(value)
    if arr.ndim != 2 or arr.shape[1] != 3 or arr.shape[0] < 1 or not np.all(np.isfinite(arr)):
        raise ValueError(f"initial_error must be None, 3 finite numbers (e_x [m], e_y [m], "
                         f"e_theta [rad]) or k rows of them, got {value!r}")
    return tuple(tuple(float(v) for v in row) for row in arr)


def _e0_points(value) -> tuple[tuple[float, float, float], ...]:
    """The points of an ``initial_error`` checked by :func:`_check_e0_points`, as rows."""
    if value is None:
        return ()
    if isinstance(value[0], tuple):
        return tuple(value)
    return (tuple(value),)


class _LevelSet:
    """Shared by the certified designs: ``V(e) = e^T P e`` and the certified set."""

    P: np.ndarray

    @property
    def region(self) -> Region:
        """Where the fuzzy model is exact (the design spec's region)."""
        return self.spec.region

    def lyapunov(self, error: np.ndarray) -> np.ndarray:
        """``V(e) = e^T P e`` [-], shape (...) for errors of shape (..., 3)."""
        error = np.asarray(error, dtype=float)
        return np.einsum("...i,ij,...j->...", error, self.P, error)

    def certifies(self, error: np.ndarray, v_r=None, w_r=None) -> np.ndarray:
        """Whether the certificate covers a start at ``error``.

        True when ``e^T P e <= 1`` (the invariant level set, which (21) keeps inside the region)
        and the error, and ``v_r``/``w_r`` when given, lie in the region. A False start may
        still converge; it is just not certified.

        Parameters
        ----------
        error : array_like, shape (..., 3)
        v_r, w_r : array_like, shape (...), optional

        Returns
        -------
        ndarray of bool, shape (...)
        """
        return (self.lyapunov(error) <= 1.0) & self.region.contains(error, v_r, w_r)

    def certification(self, initial_error=None, *, alpha_requested: float | None = None,
                      note: str = "") -> CertificationStatus:
        """The certification status at ``initial_error`` (default: the design's own (19) points).

        ``initial_error`` is one ``(3,)`` start or ``(k, 3)``; ``alpha_requested`` defaults to
        the spec's request. Printable: ``print(design)`` shows it for the design's own points.
        """
        points = (_e0_points(_check_e0_points(initial_error)) if initial_error is not None
                  else _e0_points(self.spec.initial_error))
        points = tuple(dict.fromkeys(points))
        arr = np.asarray(points, dtype=float).reshape(-1, 3)
        imposed = set(_e0_points(self.spec.initial_error))
        return CertificationStatus(
            design=self.design_name,
            alpha_requested=self.alpha_requested if alpha_requested is None else alpha_requested,
            alpha=float(self.alpha), initial_errors=points,
            lyapunov=tuple(float(v) for v in self.lyapunov(arr)),
            inside_region=tuple(bool(b) for b in self.region.contains(arr)),
            region=self.region,
            initial_condition=bool(points) and all(p in imposed or not any(p) for p in points),
            note=note)

    def __str__(self) -> str:
        return str(self.certification())

    def __repr__(self) -> str:
        # one short line: the dataclass repr wrote every block margin (about 60) on one line
        return self.summary()

    def summary(self, margins: bool = False) -> str:
        """A short description: rules, certified decay rate, the smallest LMI block margin; with
        ``margins=True`` also every block's margin, one per line (``print(design)`` shows the
        certification status instead)."""
        worst = min(self.margins, key=lambda bm: bm.margin, default=None)
        least = "" if worst is None else \
            f", smallest margin {worst.margin:.3g} ({worst.block.describe()})"
        head = (f"{type(self).__name__}({self.rules.n_rules} rules, alpha = "
                f"{self.alpha:.3g} 1/s, {len(self.margins)} LMI blocks{least})")
        if not margins:
            return head
        rows = [f"  {bm.block.describe()}: {bm.margin:.3g}" for bm in self.margins]
        return "\n".join([head, *rows])

    def min_margin_by_family(self) -> dict[str, float]:
        out: dict[str, float] = {}
        for bm in self.margins:
            out[bm.block.family] = min(out.get(bm.block.family, math.inf), bm.margin)
        return out


def _freeze(*arrays: np.ndarray) -> None:
    for a in arrays:
        a.flags.writeable = False


def _stability_blocks(A, B, X, M, alpha, cross: bool, family: str = "stability (18)"):
    r = len(A)

    def g(i, j):
        return A[i] @ X + X @ A[i].T - B[i] @ M[j] - M[j].mT @ B[i].T

    out = [(Block(f"{family}, rule", (i,)), g(i, i) + 2 * alpha * X) for i in range(r)]
    if cross:
        out += [(Block(f"{family}, rule pair", (i, j)),
                 (g(i, j) + g(j, i)) / 2 + 2 * alpha * X)
                for i, j in itertools.combinations(range(r), 2)]
    return out


def _initial_block(X, e0, bmat):
    col = np.asarray(e0, dtype=float).reshape(3, 1)
    return (Block("initial condition (19)", sense=">0", optional=True),
            bmat([[np.ones((1, 1)), col.T], [col, X]]))


def _region_blocks(X, region: Region, bmat):
    out = []
    for k, (name, lam) in enumerate(zip(("e_x", "e_y", "e_theta"), region.half_widths,
                                        strict=True)):
        c = np.zeros((3, 1))
        c[k] = 1.0
        out.append((Block("output bound (21)", sense=">0", optional=True,
                          detail=f"|{name}| <= {lam:g}"),
                    bmat([[X, X @ c], [c.T @ X, np.full((1, 1), lam**2)]])))
    return out


def _wheel_rows(L: float) -> tuple[tuple[str, np.ndarray], ...]:
    return (("right wheel", np.array([[1.0, L]])), ("left wheel", np.array([[1.0, -L]])))


def _volume_objective(penalty: float):
    # log det X: the certified ellipsoid's volume; the small penalty on the M_m keeps them
    # bounded when no input bound is imposed. (A squared penalty left CLARABEL at
    # "optimal_inaccurate" on some decay rates; the plain norm did not.)
    def objective(X, M):
        out = cp.log_det(X)
        if M and penalty > 0:
            out = out - penalty * sum(cp.norm(m, "fro") for m in M)
        return out

    return objective


