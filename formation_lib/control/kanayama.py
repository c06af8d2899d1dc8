"""Kinematic (eq. 12) and dynamic (eq. 24) controllers.

The kinematic interface
-----------------------
A kinematic controller is any callable ``controller(t, error, ref) -> (v_d, w_d)``:

* ``t`` -- time [s];
* ``error`` -- posture errors of eq. (10), shape (n, 3);
* ``ref`` -- a :class:`~formation_lib.reference.curves.ReferenceState` for the same n robots;
* returns the auxiliary velocities ``v_d`` [m/s] and ``w_d`` [rad/s], each shape (n,).

:class:`Kanayama` (constant gains) is the baseline; the T-S fuzzy PDC controllers implement the
same call and plug into :func:`formation_lib.sim.simulate.simulate` unchanged.

The dynamic loop
----------------
:func:`computed_torque` is eq. (24): ``tau = M-bar u_dyn + V-bar eta`` with
``u_dyn = K_r eta_r' + K_p e + K_d e' + K_i int e`` on the wheel-speed error ``e = u_r - eta``
(eq. 23). Two derivatives are needed and neither is measured: the reference acceleration
``eta_r'`` and the error rate ``e'``. Both are taken as *filtered differences* (first-order
"dirty derivatives" ``s / (T s + 1)``), whose filter states the simulator integrates. Why not the
analytic derivative of ``u_r``: ``u_r`` depends on the measured pose through the kinematic law
(any law, including a gain-scheduled PDC one) and through the wheel-speed limiter, so an
analytic rate would need each controller's Jacobian and would be discontinuous where the
limiter engages; the filter needs nothing of the controller, and its time constants (10 ms by
default) are far below the kinematic loop's (about 1 s), so the feed-forward it supplies is
accurate where it matters. On a circle with no initial error ``u_r`` is constant and both
estimates are exactly zero.

Sources: Kanayama et al., ICRA 1990 (eq. 12); Fukao et al., IEEE T-RA 2000 (computed torque on
this model).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from formation_lib._array import as_float_array
from formation_lib._compiled import CONTROLLER_KIND, CompiledController, no_tables
from formation_lib.checks import check_fields, quantity
from formation_lib.reference.curves import ReferenceState

__all__ = ["KanayamaGains", "Kanayama"]


@dataclass(frozen=True, kw_only=True)
class KanayamaGains:
    """Constant gains of the Kanayama law, eq. (12).

    Linearised about zero error on a reference of speed ``v_r``, the lateral/heading error obeys
    ``s^2 + v_r k_theta s + v_r^2 k_y = 0``; the defaults give natural frequency
    ``v_r sqrt(k_y) = 2 rad/s`` and damping ``k_theta / (2 sqrt(k_y)) = 1`` at ``v_r = 0.5 m/s``
    (Kanayama et al. 1990 use the same critical-damping rule ``k_theta = 2 sqrt(k_y)``), and a
    longitudinal time constant ``1/k_x = 0.5 s``.

    Attributes
    ----------
    kx : float
        Longitudinal gain [1/s].
    ky : float
        Lateral gain [1/m^2].
    ktheta : float
        Heading gain [1/m].
    """

    kx: float = quantity(2.0, "1/s", gt=0.0)
    ky: float = quantity(16.0, "1/m^2", gt=0.0)
    ktheta: float = quantity(8.0, "1/m", gt=0.0)

    def __post_init__(self) -> None:
        check_fields(self)


class Kanayama:
    """Kanayama tracking law, eq. (12), with constant gains.

    ``v_d = v_r cos e_theta + k_x e_x``,
    ``w_d = w_r + v_r (k_y e_y + k_theta sin e_theta)``.

    Asymptotically stable for any ``k_x, k_y, k_theta > 0`` on references with ``v_r > 0``
    (Kanayama et al. 1990, Lyapunov function ``(e_x^2 + e_y^2)/2 + (1 - cos e_theta)/k_y``).

    Parameters
    ----------
    gains : KanayamaGains or array_like, shape (3,) or (n, 3), optional
        One set of gains for every robot (default :class:`KanayamaGains`), or one row
        ``(k_x [1/s], k_y [1/m^2], k_theta [1/m])`` per robot for a batch (e.g. a gain sweep
        over ``n`` independent robots); every entry finite and > 0.

    Attributes
    ----------
    gains : KanayamaGains or ndarray, shape (n, 3)
        As given (an array is stored as a read-only float copy).
    gain_array : ndarray, shape (1, 3) or (n, 3)
        The gains as rows, whichever form was given.
    """

    def __init__(self, gains: KanayamaGains | np.ndarray | None = None) -> None:
        gains = KanayamaGains() if gains is None else gains
        if isinstance(gains, KanayamaGains):
            self.gains = gains
            self.gain_array = np.array([[gains.kx, gains.ky, gains.ktheta]])
        else:
            arr = np.array(as_float_array(
                "Kanayama gains", gains, "a KanayamaGains or an array of shape (3,) or (n, 3) "
                "(k_x, k_y, k_theta)"), dtype=float)
            given = arr.shape
            if arr.ndim == 1:
                arr = arr[None, :]
            if arr.ndim != 2 or arr.shape[1] != 3 or arr.shape[0] < 1:
                raise ValueError("Kanayama gains must be a KanayamaGains or an array of shape "
                                 f"(3,) or (n, 3) (k_x, k_y, k_theta), got shape {given}")
            bad = ~(np.isfinite(arr) & (arr > 0.0))
            if bad.any():
                row, col = (int(k) for k in np.argwhere(bad)[0])
                raise ValueError(f"Kanayama gains must be finite and > 0; row {row} has "
                                 f"{('k_x', 'k_y', 'k_theta')[col]} = {arr[row, col]!r}")
            arr.flags.writeable = False
            self.gains = arr
            self.gain_array = arr

    def __call__(self, t: float, error: np.ndarray, ref: ReferenceState
                 ) -> tuple[np.ndarray, np.ndarray]:
        ex, ey, eth = error[:, 0], error[:, 1], error[:, 2]
        if isinstance(self.gains, KanayamaGains):
            kx, ky, ktheta = self.gains.kx, self.gains.ky, self.gains.ktheta
        else:
            rows = self.gain_array.shape[0]
            if rows not in (1, error.shape[0]):
                raise ValueError(f"Kanayama holds {rows} rows of gains for {error.shape[0]} "
                                 "robots; give one row per robot (or a single row)")
            kx, ky, ktheta = self.gain_array.T
        v_d = ref.v * np.cos(eth) + kx * ex
        w_d = ref.w + ref.v * (ky * ey + ktheta * np.sin(eth))
        return v_d, w_d

    def compiled_form(self, n_robots: int) -> CompiledController:
        """The kernel's tables (:mod:`formation_lib._compiled`): one row of gains per robot."""
        rows = self.gain_array
        if rows.shape[0] not in (1, n_robots):
            raise ValueError(f"Kanayama holds {rows.shape[0]} rows of gains for {n_robots} robots; "
                             "give one row per robot (or a single row)")
        gains = np.ascontiguousarray(np.broadcast_to(rows, (n_robots, 3)), dtype=float)
        return CompiledController(CONTROLLER_KIND["kanayama"], gains, *no_tables())

    def __repr__(self) -> str:
        if isinstance(self.gains, KanayamaGains):
            return f"Kanayama({self.gains})"
        return f"Kanayama({self.gain_array.shape[0]} rows of gains)"


