"""Certified designs that adapt to the scenario: region, decay rate and LMI (19) chosen per run.

:func:`certified_design` is what ``make_controller("pdc" | "kanayama-lmi", ...)`` and the
notebooks' ``resolve_controller`` call. Given the design request (a :class:`PdcSpec` or
:class:`KanayamaLmiSpec`), the reference velocities every robot will see
(:func:`reference_velocities`) and the starts ``e0`` of the robots, it returns a design and its
:class:`~formation_lib.control.conditions.CertificationStatus`:

1. **Region.** It must contain every robot's ``(v_r, w_r)`` over the run (leader and followers,
   transients included). Candidates, in order: the requested region when it covers them (so the
   stored default design, :mod:`formation_lib.control.stored`, is used); the region the
   library used before (``v_r`` widened to
   cover the default's and the run's, ``w_r`` the run's), so every scenario that had a design
   keeps it; and the tight region (the run's ranges only), whose smaller polytope certifies
   faster rates. Ranges narrower than :data:`VELOCITY_TOL` are one value (a premise interval of
   width 1e-17 would add rules and ruin the conditioning).
2. **Decay rate.** The largest certifiable up to the requested ``alpha`` (PDC), by bisection on
   the LMIs to 1e-3 1/s; Kanayama-LMI maximises it over its gain grid up to ``alpha_max``.
3. **Initial condition (19).** Imposed at every robot's start (zero starts dropped: (19) is
   vacuous there). The requested design itself (its own (19) point, the paper's
   ``(0, -0.5, 0)``) is kept when it reaches the requested rate and already covers the starts;
   when that request is the committed default (:func:`~formation_lib.control.stored.
   stored_design`), it is read from its file and no LMI is solved.
   When no design certifies the starts (outside the box, or no ellipsoid satisfying (18)-(21)
   contains them), the design is made without (19) and its status says "not certified from this
   initial error".

Only a request no design can meet raises: a reference speed ``v_r <= 0`` (eq. 12's certificates
need ``v_r > 0``), a wheel limit the feed-forward alone exceeds, or stability (18) infeasible over
the region even at rate 0 without (19); the message says which.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import sys
import warnings
from dataclasses import dataclass

import numpy as np

from formation_lib.control.conditions import VELOCITY_TOL, Region, input_bound
from formation_lib.control.kanayama_lmi import KanayamaLmiSpec, design_kanayama_lmi
from formation_lib.control.lmi import LmiError, LmiInfeasibleError
from formation_lib.control.pdc import PdcSpec, _shared_problem, design_pdc
from formation_lib.control.stored import stored_design

__all__ = ["VelocityRange", "reference_velocities", "candidate_regions", "certified_design",
           "ALPHA_TOL"]

ALPHA_TOL = 1e-3
"""Bisection tolerance of the PDC decay rate [1/s] (as ``pdc.max_decay_rate``)."""

_SAMPLES = 2001


@dataclass(frozen=True)
class VelocityRange:
    """Reference velocities of every robot over a run.

    Attributes
    ----------
    v_r, w_r : (float, float)
        ``(lo, hi)`` [m/s], [rad/s], padded by the largest step between samples (the most a
        smooth signal can move between two of them, to first order) and round-off.
    slowest : (str, float, float)
        ``(robot, t [s], v_r [m/s])`` where the sampled speed is smallest (for messages).
    """

    v_r: tuple[float, float]
    w_r: tuple[float, float]
    slowest: tuple[str, float, float] = ("", 0.0, math.nan)


def reference_velocities(reference, t_final: float, n_samples: int = _SAMPLES) -> VelocityRange:
    """Sample ``reference(t)`` on ``n_samples`` uniform times of ``[0, t_final]``.

    Constant-velocity references (a circle, a formation on a circle) give exact ranges; a
    formation change or a lemniscate is bounded by the samples padded with the largest change
    between consecutive samples (for a signal of derivative at most ``D``, the excursion beyond
    the sampled extremes is below ``D h``, about that change).

    Raises
    ------
    ValueError
        ``t_final`` not a finite number >= 0.
    """
    if isinstance(t_final, bool) or not isinstance(t_final, int | float) \
            or not math.isfinite(t_final) or t_final < 0:
        raise ValueError(f"t_final must be a finite number >= 0 s, got {t_final!r}")
    times = np.linspace(0.0, float(t_final), n_samples if t_final > 0 else 1)
    v = np.empty((len(times), reference.n_robots))
    w = np.empty_like(v)
    for k, t in enumerate(times):
        state = reference(float(t))
        v[k], w[k] = state.v, state.w
    pad_v = float(np.max(np.abs(np.diff(v, axis=0)), initial=0.0))
    pad_w = float(np.max(np.abs(np.diff(w, axis=0)), initial=0.0))
    k, i = np.unravel_index(int(np.argmin(v)), v.shape)
    names = getattr(reference, "names", tuple(f"robot{j}" for j in range(v.shape[1])))
    return VelocityRange(v_r=_one_value(float(v.min()) - pad_v, float(v.max()) + pad_v),
                         w_r=_one_value(float(w.min()) - pad_w, float(w.max()) + pad_w),
                         slowest=(str(names[i]), float(times[k]), float(v[k, i])))


_GRID = 1e-9  # [m/s, rad/s]: velocity bounds are rounded to it (outward), so designs repeat


def _one_value(lo: float, hi: float) -> tuple[float, float]:
    # all robots of a formation on a circle turn at -v/rho, equal up to round-off: one value,
    # rounded so that the same scenario sampled at other times gives the same (cached) design;
    # the rounding (5e-10 at most) is inside the region's round-off allowance VELOCITY_TOL
    if hi - lo < VELOCITY_TOL:
        mid = round(0.5 * (lo + hi) / _GRID) * _GRID
        return (mid, mid)
    return (math.floor(lo / _GRID) * _GRID, math.ceil(hi / _GRID) * _GRID)


def candidate_regions(requested: Region, velocities: VelocityRange | None) -> list[Region]:
    """Regions to try, in order (module docstring, item 1); all cover ``velocities``."""
    if velocities is None:
        return [requested]
    v, w = velocities.v_r, velocities.w_r
    out = []
    if requested.covers(v, w):
        out.append(requested)
    legacy = dataclasses.replace(requested, v_r=(min(requested.v_r[0], v[0]),
                                                 max(requested.v_r[1], v[1])),
                                 w_r=requested.w_r if requested.covers(requested.v_r, w) else w)
    tight = dataclasses.replace(requested, v_r=v, w_r=w)
    for region in (legacy, tight):
        if region not in out:
            out.append(region)
    return out


def _check_speeds(velocities: VelocityRange | None) -> None:
    if velocities is not None and not velocities.v_r[0] > 0:
        name, t, v = velocities.slowest
        raise ValueError(f"no certified design for this reference: robot {name!r} has reference "
                         f"speed v_r = {v:.3g} m/s at t = {t:.3g} s, and the certified designs "
                         f"need v_r > 0 for every robot over the run (eq. 12's error dynamics "
                         f"lose controllability of e_y at v_r = 0)")


def _points(initial_error) -> tuple[tuple[float, float, float], ...]:
    """Distinct starts, zero starts dropped ((19) is vacuous at e0 = 0)."""
    if initial_error is None:
        return ()
    arr = np.asarray(initial_error, dtype=float).reshape(-1, 3)
    rows = tuple(tuple(float(x) for x in row) for row in arr)
    return tuple(dict.fromkeys(r for r in rows if any(x != 0.0 for x in r)))


def _spec_e0(points):
    if not points:
        return None
    return points[0] if len(points) == 1 else points


# --- the two designs -----------------------------------------------------------------------------


def _feasible_at(spec: PdcSpec, alpha: float) -> bool:
    return _shared_problem(spec).is_feasible(alpha)


def _pdc_largest(spec: PdcSpec, hi: float):
    """The PDC design at the largest certifiable rate <= ``hi`` (bisection), or None.

    The bisection's last feasible rate is a feasibility solve; the design there maximises
    ``log det X`` on the boundary of the feasible set, where CLARABEL often returns
    ``optimal_inaccurate`` (mu = 0.04-0.07 and 0.1 m/s with the default region, measured). The
    design is then made one bisection tolerance lower, where CLARABEL solves it to ``optimal``:
    at most 1e-3 1/s of certified rate is given up. The SCS fallback is not tried on that
    answer (:data:`formation_lib.control.lmi.FALLBACK_STATUSES`): it spent 24-94 s there and
    never came back ``optimal``.
    """
    problem = _shared_problem(spec)
    if problem.is_feasible(hi):
        lo = hi
    elif not problem.is_feasible(0.0):
        return None
    else:
        lo, top = 0.0, hi
        while top - lo > ALPHA_TOL:
            mid = 0.5 * (lo + top)
            if problem.is_feasible(mid):
                lo = mid
            else:
                top = mid
    # the objective solve at the feasibility boundary may come back inaccurate: step down
    # (docstring); 0.5 lo and 0 are the last resorts should the step down fail as well
    for alpha in dict.fromkeys((lo, max(lo - ALPHA_TOL, 0.0), 0.5 * lo, 0.0)):
        try:
            return design_pdc(dataclasses.replace(spec, alpha=float(alpha)))
        except LmiError:
            continue
    return None


def _kanayama_largest(spec: KanayamaLmiSpec, hi: float):
    try:
        return design_kanayama_lmi(spec)
    except LmiError:
        return None


def _largest(spec, hi: float):
    return _pdc_largest(spec, hi) if isinstance(spec, PdcSpec) else _kanayama_largest(spec, hi)


def _requested_alpha(spec) -> float:
    return float(spec.alpha) if isinstance(spec, PdcSpec) else float(spec.alpha_max)


@functools.lru_cache(maxsize=128)
def _certified(spec, points: tuple, all_points: tuple, velocities: VelocityRange | None):
    requested = _requested_alpha(spec)
    regions = candidate_regions(spec.region, velocities)
    # regions that can hold the starts at all (inside the error box, which (21) keeps the set in)
    box = np.asarray(all_points, dtype=float).reshape(-1, 3)
    in_box = bool(np.all(spec.region.contains(box))) if len(box) else True
    best = None
    for region in regions if in_box else ():
        if isinstance(spec, PdcSpec) and (region != regions[-1] or len(regions) == 1):
            # the request as made (its own (19) point), kept when it reaches the requested rate
            # and its certified set already holds every start: the cached default design, and
            # every design the library made before this module (not on the tight region, which
            # is new; not for Kanayama-LMI, which has no requested rate to reach)
            own_spec = dataclasses.replace(spec, region=region)
            # the committed design when the request is the stored one (no solver call at all);
            # otherwise one feasibility solve first: a failing design_pdc would diagnose (3
            # more problems)
            own = stored_design(own_spec)
            if own is None and _feasible_at(own_spec, requested):
                try:
                    own = design_pdc(own_spec)
                except LmiError:
                    own = None
            if own is not None and own.alpha >= requested \
                    and (len(box) == 0 or bool(np.all(own.certifies(box)))):
                return own, ""
        design = _largest(dataclasses.replace(spec, region=region,
                                              initial_error=_spec_e0(points)), requested)
        if design is None:
            continue
        if best is None or design.alpha > best.alpha + ALPHA_TOL:
            best = design
        # Kanayama-LMI maximises its rate on every region; PDC stops at the requested one
        if not isinstance(spec, PdcSpec) or design.alpha >= requested:
            break
    if best is not None:
        note = "" if best.alpha >= requested or not isinstance(spec, PdcSpec) else (
            f"the requested rate {requested:.3g} 1/s is not certifiable from this initial error "
            f"over this region; the largest certifiable is used")
        return best, note
    # no certificate from these starts: the same design without (19)
    for region in regions:
        design = _largest(dataclasses.replace(spec, region=region, initial_error=None),
                          requested)
        if design is not None:
            why = ("a start lies outside the region's error box" if not in_box else
                   "no ellipsoid satisfying (18), (20) and (21) contains the starts")
            return design, f"designed without LMI (19): {why}"
    region = regions[0]
    spec0 = dataclasses.replace(spec, region=region, initial_error=None)
    try:
        if isinstance(spec0, PdcSpec):
            design_pdc(dataclasses.replace(spec0, alpha=0.0))
        else:
            design_kanayama_lmi(spec0)
    except LmiError as exc:
        raise LmiInfeasibleError(
            f"no certified design exists for this request, even at decay rate 0 without the "
            f"initial condition (19), over region {region.describe()}: {exc}",
            family=exc.family, status=exc.status) from None
    raise LmiInfeasibleError(  # pragma: no cover - the bisection and the solve disagree
        f"no certified design found over region {region.describe()}")


def _caller_level() -> int:
    """``stacklevel`` for :func:`warnings.warn` called here that names the first frame outside
    formation_lib (the user's ``make_controller`` call, not the factory inside the library)."""
    level, frame = 1, sys._getframe(1)
    while frame is not None and frame.f_globals.get("__name__", "").startswith("formation_lib"):
        frame, level = frame.f_back, level + 1
    return level


def certified_design(spec: PdcSpec | KanayamaLmiSpec, initial_error=None,
                     velocities: VelocityRange | None = None):
    """The scenario's design and its certification status (module docstring; cached).

    Parameters
    ----------
    spec : PdcSpec or KanayamaLmiSpec
        The request: region (error box, and velocity ranges used when they cover the run),
        requested decay rate, bounds. Its ``initial_error`` is the request's own (19) point.
    initial_error : array_like (3,) or (n, 3), optional
        The starts of the robots that will use the controller; default ``spec.initial_error``.
    velocities : VelocityRange, optional
        Every robot's reference velocities over the run (:func:`reference_velocities`); None to
        design over ``spec.region`` as given.

    Returns
    -------
    design : PdcDesign or KanayamaLmiDesign
    status : CertificationStatus

    Raises
    ------
    ValueError
        A reference speed ``v_r <= 0``, or a wheel limit below the feed-forward's need.
    LmiInfeasibleError
        No design exists at all (the reason in the message).
    """
    if not isinstance(spec, PdcSpec | KanayamaLmiSpec):
        raise ValueError(f"spec must be a PdcSpec or KanayamaLmiSpec, got {type(spec).__name__}")
    _check_speeds(velocities)
    starts = spec.initial_error if initial_error is None else initial_error
    arr = np.zeros((0, 3)) if starts is None else np.asarray(starts, dtype=float)
    if arr.shape != (3,) and (arr.ndim != 2 or arr.shape[1:] != (3,)) \
            or not np.all(np.isfinite(arr)):
        raise ValueError(f"initial_error must be 3 finite numbers (e_x [m], e_y [m], e_theta "
                         f"[rad]) or one row of them per robot, got {starts!r}")
    all_points = tuple(dict.fromkeys(tuple(float(x) for x in row)
                                     for row in arr.reshape(-1, 3)))
    for region in candidate_regions(spec.region, velocities):
        input_bound(region, spec.robot, spec.wheel_limit, spec.mu)  # a named ValueError
    # the cache key without ``slowest`` (where the run is slowest, for messages only): the same
    # scenario resolved for another run length is the same design, and a search that failed
    # (not cached as a design) is not repeated
    key = None if velocities is None else VelocityRange(velocities.v_r, velocities.w_r)
    design, note = _certified(spec, _points(arr), all_points, key)
    status = design.certification(np.asarray(all_points).reshape(-1, 3) if all_points else None,
                                  alpha_requested=_requested_alpha(spec), note=note)
    if not all_points:
        status = dataclasses.replace(status, initial_errors=(), lyapunov=(), inside_region=())
    if status.lowered:
        # said out loud (not only in the status): a request of alpha = 100 1/s came back at
        # 0.217 1/s silently before
        warnings.warn(f"decay rate lowered: requested alpha = {_requested_alpha(spec):.3g} 1/s, "
                      f"certified {design.alpha:.3g} 1/s (the largest certifiable for this "
                      f"request; see controller.certification)", UserWarning,
                      stacklevel=_caller_level())
    return design, status
