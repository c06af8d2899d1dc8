"""The paper's numbers, and this project's choices where the paper states none, written once.

Every default that stands for a number of the paper reads it from :data:`PAPER`; every default
that is this project's choice for a number the paper leaves open reads it from
:data:`SCENARIO`. Section references are to the paper (Sec. III is "Result and Discussion").
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["PAPER", "SCENARIO", "PaperNumbers", "ScenarioChoices"]


@dataclass(frozen=True)
class PaperNumbers:
    """Numbers the paper states.

    Attributes
    ----------
    wheel_limit : float
        Wheel-speed limit [rad/s], Sec. III: "The linear velocity limitation is 15 rad/s while
        the angular velocity is +- 15 rad/s" (both read as a limit on each wheel).
    separation : float
        SBC separation ``l`` of both followers [m], Sec. III (``l_f1 = 1.0954 m``).
    bearings_deg : tuple of float
        SBC bearings ``phi`` of F1 and F2 [deg], Sec. III (225 and 135 deg).
    initial_error : tuple of float
        Initial posture error ``(e_x [m], e_y [m], e_theta [rad])`` of Figs. 7 and 11b-14.
    t_final : float
        Length of the paper's runs [s] (this project's reading of the time axes of Figs. 4-14).
    """

    wheel_limit: float = 15.0
    separation: float = 1.0954
    bearings_deg: tuple[float, float] = (225.0, 135.0)
    initial_error: tuple[float, float, float] = (0.0, -0.5, 0.0)
    t_final: float = 60.0


@dataclass(frozen=True)
class ScenarioChoices:
    """This project's choices where the paper gives no number.

    Attributes
    ----------
    radius : float
        Radius of the reference circle [m] (the paper's circle has none stated).
    speed : float
        Reference speed along it [m/s]: wheel references of 2.1 and 4.6 rad/s for Fukao's
        robot, well inside :attr:`PaperNumbers.wheel_limit`.
    dt : float
        RK4 step [s], a tenth of the largest stable step of the default closed loop or less.
    """

    radius: float = 2.0
    speed: float = 0.5
    dt: float = 1e-3


PAPER = PaperNumbers()
"""The paper's numbers (:class:`PaperNumbers`)."""

SCENARIO = ScenarioChoices()
"""This project's default scenario where the paper is silent (:class:`ScenarioChoices`)."""
