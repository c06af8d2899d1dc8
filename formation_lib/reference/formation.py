"""Separation-bearing (SBC) formation references, eqs. (2)-(4), and the closed-loop formation run.

The followers' references are built from the leader's *reference* (never from the leader's
measured pose), so a leader that is off its reference does not disturb the followers.

Convention for separation ``l`` and bearing ``phi``
---------------------------------------------------
* ``l`` [m] is the distance from the leader reference's **wheel-axle midpoint** ``(x_lr, y_lr)``
  to the follower's **SBC point** ``F``.
* ``phi`` [rad] is the direction of ``F`` seen from the leader, measured from the leader's heading
  ``theta_lr``, **counter-clockwise positive** (the sense of ``theta``):
  ``phi = 0`` straight ahead, ``pi/2`` to the leader's left, ``pi`` straight behind. So

  .. math::

      F = (x_{lr}, y_{lr}) + l\\,(\\cos(\\theta_{lr} + \\varphi),\\
          \\sin(\\theta_{lr} + \\varphi)).

* Which point of the follower ``F`` is depends on the *reading* (below).

The paper's formation (``phi`` = 225 deg for F1, 135 deg for F2) seen with the leader heading to
the right::

          F2  (phi = 135 deg, behind-left)
            \\
             \\ l = 1.0954 m
              \\   phi
               L ------>  leader heading, phi = 0, positive counter-clockwise
              /
             / l
            /
          F1  (phi = 225 deg = -135 deg, behind-right)

On the paper's clockwise circle the leader turns right, so F1 (on its right) is the *inner*
follower and F2 the *outer* one.

Corrections to the print
------------------------
* Eq. (2): ``l`` prints ``y_lr + y_fr - d sin theta_fr``; the difference ``y_lr - y_fr - d sin``
  is meant (the sum is not a distance). With it, ``phi = pi - atan2(y_fr - y_lr + d sin, psi) -
  theta_lr`` is exactly the counter-clockwise bearing above of the point at ``d`` ahead of the
  follower's axle, and eq. (3) follows from it by differentiation (Desai, Ostrowski & Kumar
  2001, eqs. 4-5; re-derived in ``tests/test_formation.py`` by checking eq. 3 against finite
  differences of eq. 2).
* Eq. (4): ``y_fr = y_lr - l sin(...)`` contradicts eq. (2) (it mirrors the bearing to a
  clockwise sense); ``+`` is used. Eq. (4) also drops the ``d`` of eqs. (2)-(3).

Readings of eqs. (2)-(4) (``reading=``)
--------------------------------------
``"offset"`` (default; Desai et al. 2001)
    ``F`` is the follower's point at distance ``d`` ahead of its axle, as eqs. (2)-(3) say.
    Holding ``l, phi`` (or prescribing their rates), eq. (3) is a linear system in
    ``(v_fr, w_fr)``; its solution is Desai's input-output linearisation at zero error.
    ``theta_fr = int w_fr`` (eq. 4, third row) is integrated; the axle reference is
    ``F - d (cos theta_fr, sin theta_fr)``. **An exact unicycle reference.**
``"rigid"``
    Eq. (4) taken as it prints, for the axle point: ``F`` is the follower's axle reference, a
    point rigidly attached to the leader's frame. Eq. (3) with ``d = 0`` then fixes ``v_fr`` and
    ``gamma`` in closed form, ``theta_fr = theta_lr + phi - gamma`` is the direction of ``F``'s
    velocity, ``w_fr`` its rate. **An exact unicycle reference**; it coincides with the
    ``"offset"`` reading as ``d -> 0``.
``"direct"``
    The print taken literally: the axle reference at ``F`` (eq. 4, no ``d``) but with the
    heading and velocities of eq. (3) *with* ``d`` (those of the ``"offset"`` reading).
    **Not a unicycle reference** for ``d > 0``: the reference point moves with speed ``|F'|``
    instead of ``v_fr`` and with a lateral velocity ``d w_fr`` across its own heading, which no
    robot can follow without a steady error. Kept only to test which reading the paper's
    results come from.

Which reading matches the paper
    ``"offset"`` and ``"rigid"`` meet the claims of Figs. 12-14; ``"direct"`` fails them, with
    steady orientation errors close to ``arcsin(d |w| / |F'|)`` and position errors that never
    decay. The numbers are measured, not stated here:
    :func:`formation_lib.studies.experiments.compare_readings` runs the three readings and
    ``tests/test_formation.py`` holds the verdicts.

Spacing
    With Fukao's robot (``2L = 1.5 m`` wide) the paper's ``l = 1.0954 m`` puts the followers'
    axle midpoints 1.0954 m (``"rigid"``) or 1.25-1.40 m (``"offset"``) from the leader's:
    bodies that contain their wheels overlap at the nominal spacing whatever the controller.

Sources
-------
J. P. Desai, J. P. Ostrowski, V. Kumar, "Modeling and control of formations of nonholonomic
mobile robots", IEEE Trans. Robotics and Automation 17(6):905-908, 2001 (the paper's ref. [10]):
the ``l-psi`` controller whose kinematics are eqs. (2)-(3).
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Callable, Sequence
from dataclasses import KW_ONLY, dataclass, field

import numpy as np

from formation_lib._compiled import (
    FOLLOW,
    R_D,
    R_DURATION,
    R_FOLLOW,
    R_L0,
    R_L1,
    R_PHI0,
    R_PHI1,
    R_T_START,
    CompiledReference,
)
from formation_lib.checks import NONNEGATIVE, POSITIVE, real
from formation_lib.paper import PAPER
from formation_lib.reference.curves import ReferenceState
from formation_lib.robot.params import RobotParams
from formation_lib.robot.posture import wrap_angle

__all__ = ["PAPER_SEPARATION_M", "PAPER_BEARINGS_DEG", "PAPER_INITIAL_ERROR", "READINGS",
           "SlotState", "FormationSpec", "FormationChange", "separation_bearing",
           "FormationReference"]


PAPER_SEPARATION_M = PAPER.separation
"""The paper's separation ``l`` [m] (Sec. III), for both followers."""

PAPER_BEARINGS_DEG = PAPER.bearings_deg
"""The paper's bearings [deg] of F1 and F2 (Sec. III)."""

PAPER_INITIAL_ERROR = PAPER.initial_error
"""The paper's initial posture error ``(e_x [m], e_y [m], e_theta [rad])`` (Figs. 7, 11b-14)."""

READINGS = ("offset", "rigid", "direct")

# Two slots whose points in the leader frame are closer than this [m] are "the same slot".
_SAME_SLOT_TOL_M = 1e-9


# --- formation specifications -----------------------------------------------------------------


@dataclass(frozen=True)
class SlotState:
    """Separations and bearings of all followers at one time, with two time derivatives.

    Every field has shape (n_followers,): ``l`` [m], ``l_dot`` [m/s], ``l_ddot`` [m/s^2],
    ``phi`` [rad], ``phi_dot`` [rad/s], ``phi_ddot`` [rad/s^2].
    """

    l: np.ndarray  # noqa: E741 - the paper's symbol
    l_dot: np.ndarray
    l_ddot: np.ndarray
    phi: np.ndarray
    phi_dot: np.ndarray
    phi_ddot: np.ndarray


def _follower_names(n: int) -> tuple[str, ...]:
    return tuple(f"F{k + 1}" for k in range(n))


def _check_slots_apart(l: np.ndarray, phi: np.ndarray, names: Sequence[str], where: str) -> None:  # noqa: E741
    """Raise if two slots put two followers on the same point (vectorised over all pairs)."""
    pts = np.stack((l * np.cos(phi), l * np.sin(phi)), axis=-1)  # (..., n, 2)
    gap = np.linalg.norm(pts[..., :, None, :] - pts[..., None, :, :], axis=-1)
    n = len(names)
    iu = np.triu_indices(n, k=1)
    close = gap[..., iu[0], iu[1]] < _SAME_SLOT_TOL_M
    if np.any(close):
        k = int(np.argwhere(close.reshape(-1, len(iu[0])))[0, -1])
        i, j = int(iu[0][k]), int(iu[1][k])
        raise ValueError(
            f"{where}: followers {names[i]} and {names[j]} are given the same slot (l cos phi, "
            f"l sin phi) in the leader frame, a collision by construction; every slot must be a "
            f"distinct point"
        )


@dataclass(frozen=True)
class FormationSpec:
    """Constant separation-bearing slots, one per follower (named ``F1, F2, ...``).

    Parameters
    ----------
    slots : sequence of (l, phi)
        ``l`` [m], finite and > 0; ``phi`` **[rad]**, finite, any real (taken modulo 2 pi),
        counter-clockwise from the leader's heading (module docstring). Use
        :meth:`from_degrees` to give bearings in degrees. Default: the paper's
        ``l = 1.0954 m`` with ``phi = 225 deg`` (F1) and ``135 deg`` (F2).

    Raises
    ------
    ValueError
        If a follower's ``l <= 0`` or is not finite, its ``phi`` is not finite, or two followers
        share one slot (the message names the follower(s)).
    """

    slots: tuple[tuple[float, float], ...] = (
        (PAPER_SEPARATION_M, math.radians(PAPER_BEARINGS_DEG[0])),
        (PAPER_SEPARATION_M, math.radians(PAPER_BEARINGS_DEG[1])),
    )

    def __post_init__(self) -> None:
        try:
            raw = [tuple(s) for s in self.slots]
        except TypeError:
            raise ValueError(f"FormationSpec.slots must be a sequence of (l, phi) pairs, got "
                             f"{self.slots!r}") from None
        if not raw:
            raise ValueError("FormationSpec.slots must hold at least one follower's (l, phi)")
        clean = []
        for k, slot in enumerate(raw):
            name = f"F{k + 1}"
            if len(slot) != 2:
                raise ValueError(f"FormationSpec: follower {name}: a slot is (l [m], phi [rad]), "
                                 f"got {slot!r}")
            try:
                sep, bearing = float(slot[0]), float(slot[1])
            except (TypeError, ValueError):
                raise ValueError(f"FormationSpec: follower {name}: l and phi must be numbers, "
                                 f"got {slot!r}") from None
            if not math.isfinite(sep) or sep <= 0.0:
                raise ValueError(f"FormationSpec: follower {name}: separation l must be finite "
                                 f"and > 0 m, got {slot[0]!r}")
            if not math.isfinite(bearing):
                raise ValueError(f"FormationSpec: follower {name}: bearing phi must be a finite "
                                 f"angle in rad, got {slot[1]!r}")
            clean.append((sep, bearing))
        object.__setattr__(self, "slots", tuple(clean))
        _check_slots_apart(self.l, self.phi, self.names, "FormationSpec")

    @classmethod
    def from_degrees(cls, slots: Sequence[tuple[float, float]]) -> FormationSpec:
        """Build from ``(l [m], phi [deg])`` pairs."""
        try:
            converted = tuple((s[0], math.radians(float(s[1]))) for s in slots)
        except (TypeError, ValueError, IndexError):
            raise ValueError(f"FormationSpec.from_degrees: slots must be (l [m], phi [deg]) "
                             f"pairs, got {slots!r}") from None
        return cls(converted)

    @property
    def n_followers(self) -> int:
        return len(self.slots)

    @property
    def names(self) -> tuple[str, ...]:
        """``("F1", "F2", ...)``."""
        return _follower_names(self.n_followers)

    @property
    def l(self) -> np.ndarray:  # noqa: E743 - the paper's symbol
        """Separations [m], shape (n_followers,)."""
        return np.array([s[0] for s in self.slots])

    @property
    def phi(self) -> np.ndarray:
        """Bearings [rad], shape (n_followers,)."""
        return np.array([s[1] for s in self.slots])

    def slots_at(self, t: float) -> SlotState:
        """The (constant) slots at time ``t`` [s], with zero rates."""
        zero = np.zeros(self.n_followers)
        return SlotState(self.l, zero, zero, self.phi, zero, zero)


@dataclass(frozen=True)
class FormationChange:
    """A smooth change of formation from ``start`` to ``end`` during ``duration`` from ``t_start``.

    ``l`` and ``phi`` of each follower move along the quintic ``s(tau) = 10 tau^3 - 15 tau^4 +
    6 tau^5`` (``tau`` the normalised time), whose first two derivatives vanish at both ends, so
    the followers' reference speeds and turn rates stay continuous (the same reference design,
    driven by ``l_dot, phi_dot`` in eq. 3). The bearing is interpolated as given: the change
    from 225 deg to -90 deg turns the slot the long way round; write -135 deg and -90 deg for
    the short way.

    Parameters
    ----------
    start, end : FormationSpec
        Same number of followers.
    t_start : float
        Start of the change [s], >= 0 (keyword-only).
    duration : float
        Its length [s], > 0 (keyword-only).

    Raises
    ------
    ValueError
        On mismatched follower counts, a bad time, or two followers crossing the same point
        during the change (checked on 201 instants; the message names them).
    """

    start: FormationSpec
    end: FormationSpec
    _: KW_ONLY  # t_start and duration are both seconds: swapped they would still pass
    t_start: float
    duration: float
    _grid: int = field(default=201, repr=False)

    def __post_init__(self) -> None:
        if not isinstance(self.start, FormationSpec) or not isinstance(self.end, FormationSpec):
            raise ValueError("FormationChange: start and end must be FormationSpec instances")
        if self.start.n_followers != self.end.n_followers:
            raise ValueError(f"FormationChange: start has {self.start.n_followers} followers, "
                             f"end has {self.end.n_followers}")
        real("FormationChange.t_start", self.t_start, NONNEGATIVE, "s")
        real("FormationChange.duration", self.duration, POSITIVE, "s")
        s = self._profile(np.linspace(0.0, 1.0, self._grid))[0][:, None]
        l_path = self.start.l + (self.end.l - self.start.l) * s
        phi_path = self.start.phi + (self.end.phi - self.start.phi) * s
        _check_slots_apart(l_path, phi_path, self.names, "FormationChange")

    @staticmethod
    def _profile(tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        tau = np.clip(tau, 0.0, 1.0)
        inside = (tau > 0.0) & (tau < 1.0)
        s = tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)
        ds = np.where(inside, 30.0 * tau**2 * (1.0 - tau) ** 2, 0.0)
        dds = np.where(inside, 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau), 0.0)
        return s, ds, dds

    @property
    def n_followers(self) -> int:
        return self.start.n_followers

    @property
    def names(self) -> tuple[str, ...]:
        return self.start.names

    def slots_at(self, t: float) -> SlotState:
        """Slots and their first two rates at time ``t`` [s]."""
        s, ds, dds = self._profile(np.asarray((t - self.t_start) / self.duration))
        ds, dds = ds / self.duration, dds / self.duration**2
        dl = self.end.l - self.start.l
        dphi = self.end.phi - self.start.phi
        return SlotState(self.start.l + dl * s, dl * ds, dl * dds,
                         self.start.phi + dphi * s, dphi * ds, dphi * dds)


# --- measuring l and phi (eq. 2) -------------------------------------------------------------


def separation_bearing(leader_pose: np.ndarray, follower_pose: np.ndarray,
                       d: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Separation and bearing of eq. (2), corrected, for poses of shape (..., 3).

    ``l = |F - L|`` and ``phi = atan2(F - L) - theta_l`` wrapped to (-pi, pi], where ``L`` is the
    leader's axle midpoint and ``F`` the follower's point at ``d`` [m] ahead of its axle
    (``d = 0``: the axle midpoint itself, as the ``"rigid"`` and ``"direct"`` readings place it).
    Written as the print's ``phi = pi - atan2(y_f - y_l + d sin, psi) - theta_l`` with
    ``psi = x_l - x_f - d cos``; both are the same angle.

    Returns
    -------
    l : ndarray, shape (...)
        [m].
    phi : ndarray, shape (...)
        [rad], in (-pi, pi].
    """
    lp = np.asarray(leader_pose, dtype=float)
    fp = np.asarray(follower_pose, dtype=float)
    psi = lp[..., 0] - fp[..., 0] - d * np.cos(fp[..., 2])
    dy = fp[..., 1] - lp[..., 1] + d * np.sin(fp[..., 2])
    return np.hypot(psi, dy), wrap_angle(np.pi - np.arctan2(dy, psi) - lp[..., 2])


# --- the formation reference ------------------------------------------------------------------


class _HeadingFlow:
    """theta(t) of ``theta' = rate(t, theta)``, integrated lazily forward in time in chunks.

    Dense output of an adaptive DOP853 run (rtol, atol 1e-12), extended whenever a later time is
    asked for; deterministic because the chunk boundaries depend only on the times asked.
    """

    def __init__(self, rate: Callable[[float, np.ndarray], np.ndarray], theta0: np.ndarray,
                 chunk: float = 10.0, tol: float = 1e-12) -> None:
        self._rate = rate
        self._theta0 = np.array(theta0, dtype=float)
        self._chunk = chunk
        self._tol = tol
        self._ends: list[float] = []
        self._pieces: list = []

    def __call__(self, t: float) -> np.ndarray:
        if t < 0.0:
            raise ValueError(f"the follower heading is integrated from t = 0; got t = {t} s")
        if t == 0.0:
            return self._theta0.copy()
        while not self._ends or t > self._ends[-1]:
            t0 = self._ends[-1] if self._ends else 0.0
            y0 = self._pieces[-1](t0) if self._pieces else self._theta0
            t1 = max(t, t0 + self._chunk)
            # imported here: scipy.integrate costs ~1 s of import that a single-robot run (which
            # imports this module through the plotting helpers) never needs
            from scipy.integrate import solve_ivp

            sol = solve_ivp(self._rate, (t0, t1), y0, method="DOP853", rtol=self._tol,
                            atol=self._tol, dense_output=True)
            if not sol.success:
                raise FloatingPointError(f"follower heading integration failed: {sol.message}")
            self._ends.append(float(sol.t[-1]))
            self._pieces.append(sol.sol)
        return np.asarray(self._pieces[bisect.bisect_left(self._ends, t)](t), dtype=float)


class FormationReference:
    """Reference of a leader and its followers in SBC formation, eqs. (2)-(4).

    Robot 0 is the leader (its reference unchanged), robots ``1..n`` the followers ``F1..Fn``.
    The follower quantities are computed for all followers at once (arrays of shape
    (n_followers,)); see the module docstring for the convention and the three readings.

    Parameters
    ----------
    leader_reference
        A single-robot reference (``n_robots == 1``), e.g.
        :func:`~formation_lib.reference.curves.circle`.
    spec : FormationSpec or FormationChange, optional
        The slots, constant or changing in time (anything with ``n_followers``, ``names`` and
        ``slots_at(t) -> SlotState``). Default :class:`FormationSpec` (the paper's).
    reading : {"offset", "rigid", "direct"}
        How eqs. (2)-(4) are read (module docstring). Default ``"offset"``.
    d : float, optional
        Offset [m] of the SBC point ahead of the follower's axle in eqs. (2)-(3), > 0 for the
        ``"offset"`` and ``"direct"`` readings (unused by ``"rigid"``). Default
        ``RobotParams().d = 0.3 m``: eq. (2) calls ``d`` the distance from the axle midpoint to
        the robot's centre point, and the robot's own ``d`` is the one the paper's dynamics use.
    initial_heading : "steady", "leader" or array_like (n_followers,)
        ``theta_fr(0)`` [rad] for the integrated readings, the constant the paper's
        ``theta_fr = int w_fr`` leaves open. ``"steady"`` (default): the stable equilibrium of
        the heading dynamics frozen at t = 0, ``theta = beta - arcsin(d beta' / |F'|)`` with
        ``beta`` the direction of ``F'``; exact steady state on a circle, so the references start
        without a transient. ``"leader"``: the leader's heading.

    Notes
    -----
    ``v_dot`` and ``w_dot`` are exact for ``"offset"`` and ``"direct"`` (from ``F''``, which
    needs the leader's ``v_dot, w_dot``). For ``"rigid"``, ``w_dot`` needs ``F'''`` and thus the
    leader's second derivatives of ``v, w``, which :class:`ReferenceState` does not carry: it is
    a central difference of ``w_fr`` over +-1e-4 s (truncation ~1e-9 relative). No controller in
    the library uses either.
    """

    _FD_STEP = 1e-4

    def __init__(self, leader_reference, spec: FormationSpec | FormationChange | None = None,
                 *, reading: str = "offset", d: float | None = None,
                 initial_heading: str | Sequence[float] | np.ndarray = "steady") -> None:
        if getattr(leader_reference, "n_robots", None) != 1:
            raise ValueError("leader_reference must be a single-robot reference (n_robots == 1), "
                             f"got n_robots = {getattr(leader_reference, 'n_robots', None)!r}")
        spec = FormationSpec() if spec is None else spec
        if not all(hasattr(spec, a) for a in ("n_followers", "names", "slots_at")):
            raise ValueError("spec must be a FormationSpec or FormationChange (n_followers, "
                             f"names, slots_at), got {type(spec).__name__}")
        if reading not in READINGS:
            raise ValueError(f"reading must be one of {READINGS}, got {reading!r}")
        d = RobotParams().d if d is None else d
        d = real("d", d, NONNEGATIVE, "m")
        if reading != "rigid" and d <= 0.0:
            raise ValueError(f"reading {reading!r} needs d > 0 m (eq. 3 divides by d); use "
                             f"reading='rigid' for d = 0")
        self.leader = leader_reference
        self.spec = spec
        self.reading = reading
        self.d = float(d)
        self.n_followers = int(spec.n_followers)
        self.n_robots = 1 + self.n_followers
        self.follower_names = tuple(spec.names)
        self.names = ("leader", *self.follower_names)
        self._flow = None
        if reading != "rigid":
            self._flow = _HeadingFlow(self._heading_rate, self._initial_heading(initial_heading))

    # -- geometry shared by all readings ---------------------------------------------------

    def _sbc_point(self, t: float, lead: ReferenceState | None = None):
        """Leader state, slots, and ``F, F', F''`` in the world frame, each (n_followers, 2)."""
        lead = self.leader(t) if lead is None else lead
        s = self.spec.slots_at(t)
        th, v, w = lead.theta[0], lead.v[0], lead.w[0]
        sig = th + s.phi
        sig_d = w + s.phi_dot
        sig_dd = lead.w_dot[0] + s.phi_ddot
        e_b = np.stack((np.cos(sig), np.sin(sig)), -1)
        n_b = np.stack((-np.sin(sig), np.cos(sig)), -1)
        e_l = np.array([math.cos(th), math.sin(th)])
        n_l = np.array([-math.sin(th), math.cos(th)])
        pos = np.array([lead.x[0], lead.y[0]]) + s.l[:, None] * e_b
        vel = v * e_l + s.l_dot[:, None] * e_b + (s.l * sig_d)[:, None] * n_b
        acc = (lead.v_dot[0] * e_l + v * w * n_l
               + (s.l_ddot - s.l * sig_d**2)[:, None] * e_b
               + (2.0 * s.l_dot * sig_d + s.l * sig_dd)[:, None] * n_b)
        return lead, s, pos, vel, acc

    @staticmethod
    def _eq3_terms(lead: ReferenceState, s: SlotState) -> tuple[np.ndarray, np.ndarray]:
        """``A = l' + v_l cos phi`` and ``B = l phi' - v_l sin phi + w_l l`` of eq. (3).

        Eq. (3) reads ``v_fr cos gamma + d w_fr sin gamma = A`` and
        ``-v_fr sin gamma + d w_fr cos gamma = B``.
        """
        v, w = lead.v[0], lead.w[0]
        return s.l_dot + v * np.cos(s.phi), s.l * s.phi_dot - v * np.sin(s.phi) + w * s.l

    def _eq3_velocities(self, t: float, theta: np.ndarray, lead=None, s=None):
        """``(v_fr, w_fr)`` solving eq. (3) for the prescribed ``l', phi'``, shape (n_f,) each."""
        if lead is None:
            lead, s = self.leader(t), self.spec.slots_at(t)
        a, b = self._eq3_terms(lead, s)
        gamma = lead.theta[0] + s.phi - theta
        cg, sg = np.cos(gamma), np.sin(gamma)
        return a * cg - b * sg, (a * sg + b * cg) / self.d

    def _heading_rate(self, t: float, theta: np.ndarray) -> np.ndarray:
        return self._eq3_velocities(t, theta)[1]

    def _initial_heading(self, initial_heading) -> np.ndarray:
        n = self.n_followers
        if isinstance(initial_heading, str):
            if initial_heading == "leader":
                return np.full(n, float(self.leader(0.0).theta[0]))
            if initial_heading != "steady":
                raise ValueError("initial_heading must be 'steady', 'leader' or an array of "
                                 f"{n} headings [rad], got {initial_heading!r}")
            _, _, _, vel, acc = self._sbc_point(0.0)
            speed2 = np.sum(vel**2, -1)
            beta = np.arctan2(vel[:, 1], vel[:, 0])
            beta_rate = (vel[:, 0] * acc[:, 1] - vel[:, 1] * acc[:, 0]) / speed2
            ratio = self.d * beta_rate / np.sqrt(speed2)
            if np.any(np.abs(ratio) >= 1.0):
                k = int(np.argmax(np.abs(ratio)))
                raise ValueError(
                    f"initial_heading='steady': follower {self.follower_names[k]}'s SBC point "
                    f"turns too fast for an offset d = {self.d} m (|d beta'/|F'|| = "
                    f"{abs(ratio[k]):.3g} >= 1); give initial_heading explicitly")
            return beta - np.arcsin(ratio)
        arr = np.asarray(initial_heading, dtype=float)
        if arr.shape != (n,) or not np.all(np.isfinite(arr)):
            raise ValueError(f"initial_heading must be 'steady', 'leader' or {n} finite headings "
                             f"[rad], got {initial_heading!r}")
        return arr

    @property
    def initial_follower_heading(self) -> np.ndarray | None:
        """``theta_fr(0)`` [rad], shape (n_followers,), of the integrated readings.

        ``None`` for ``"rigid"``, whose heading is a closed form. The compiled engine
        (:mod:`formation_lib.sim.engine`) integrates the heading from this value itself.
        """
        return None if self._flow is None else self._flow._theta0.copy()

    def sbc_points(self, t: float) -> np.ndarray:
        """The followers' SBC points ``F`` [m] at time ``t``, shape (n_followers, 2)."""
        return self._sbc_point(t)[2]

    # -- the reference interface -------------------------------------------------------------

    def followers(self, t: float, lead: ReferenceState | None = None) -> ReferenceState:
        """The followers' reference at time ``t`` [s] (``n_followers`` robots).

        ``lead`` may pass the leader's reference at ``t`` when the caller has it already.
        """
        lead, s, pos, vel, acc = self._sbc_point(t, lead)
        if self.reading == "rigid":
            theta, v, w, v_dot = self._rigid(t, lead, s, vel, acc)
            h = self._FD_STEP
            w_dot = (self._rigid_w(t + h) - self._rigid_w(t - h)) / (2.0 * h)
            xy = pos
        else:
            theta = self._flow(t)
            v, w = self._eq3_velocities(t, theta, lead, s)
            e_f = np.stack((np.cos(theta), np.sin(theta)), -1)
            n_f = np.stack((-np.sin(theta), np.cos(theta)), -1)
            # F' = v e_f + d w n_f, so v' = F''.e_f + d w^2 and d w' = F''.n_f - w v.
            v_dot = np.sum(acc * e_f, -1) + self.d * w**2
            w_dot = (np.sum(acc * n_f, -1) - w * v) / self.d
            xy = pos - self.d * e_f if self.reading == "offset" else pos
        return ReferenceState(x=xy[:, 0], y=xy[:, 1], theta=wrap_angle(theta), v=v, w=w,
                              v_dot=v_dot, w_dot=w_dot)

    def _rigid(self, t, lead, s, vel, acc):
        """Eq. (3) with ``d = 0``: closed-form ``gamma``, ``v_fr``; ``w_fr = F' x F'' / |F'|^2``."""
        a, b = self._eq3_terms(lead, s)
        gamma = np.arctan2(-b, a)
        v = np.hypot(a, b)
        if np.any(v < 1e-9):
            k = int(np.argmin(v))
            raise ValueError(f"reading 'rigid': follower {self.follower_names[k]}'s reference "
                             f"point stops at t = {t} s (speed {v[k]:.3g} m/s), its heading is "
                             "undefined")
        theta = lead.theta[0] + s.phi - gamma
        w = (vel[:, 0] * acc[:, 1] - vel[:, 1] * acc[:, 0]) / v**2
        v_dot = np.sum(vel * acc, -1) / v
        return theta, v, w, v_dot

    def _rigid_w(self, t: float) -> np.ndarray:
        lead, s, _, vel, acc = self._sbc_point(t)
        return self._rigid(t, lead, s, vel, acc)[2]

    def __call__(self, t: float) -> ReferenceState:
        lead = self.leader(t)
        fol = self.followers(t, lead)
        return ReferenceState(**{
            f: np.concatenate((np.asarray(getattr(lead, f), dtype=float), getattr(fol, f)))
            for f in ("x", "y", "theta", "v", "w", "v_dot", "w_dot")
        })

    def compiled_form(self) -> CompiledReference | None:
        """Kernel rows: the leader's curve on every row, each follower's mode, ``d`` and slots.

        None when the leader is not a single built-in curve (the kernel evaluates eqs. 2-4 from
        the leader's closed form) or the spec is not a :class:`FormationSpec` or
        :class:`FormationChange`.
        """
        lead = getattr(self.leader, "compiled_form", lambda: None)()
        if lead is None or lead.rows.shape[0] != 1 or lead.rows[0, R_FOLLOW] != FOLLOW[None]:
            return None
        spec = self.spec
        rows = np.repeat(lead.rows, self.n_robots, axis=0)
        fol = rows[1:]
        fol[:, R_FOLLOW] = FOLLOW[self.reading]
        fol[:, R_D] = self.d
        if type(spec) is FormationSpec:
            fol[:, R_L0], fol[:, R_PHI0] = spec.l, spec.phi
            fol[:, R_L1], fol[:, R_PHI1] = spec.l, spec.phi
        elif type(spec) is FormationChange:
            fol[:, R_L0], fol[:, R_PHI0] = spec.start.l, spec.start.phi
            fol[:, R_L1], fol[:, R_PHI1] = spec.end.l, spec.end.phi
            fol[:, R_T_START], fol[:, R_DURATION] = spec.t_start, spec.duration
        else:
            return None
        heading0 = np.zeros(self.n_robots)
        if self.initial_follower_heading is not None:
            heading0[1:] = self.initial_follower_heading
        return CompiledReference(rows, heading0)

    def __repr__(self) -> str:
        return (f"FormationReference(reading={self.reading!r}, d={self.d}, "
                f"followers={self.follower_names})")


