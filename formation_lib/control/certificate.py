"""The printable certification status a certified controller carries (no solver imported).

Kept apart from :mod:`formation_lib.control.conditions` so that reporting a status (for the
hand-tuned Kanayama law too) does not import cvxpy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["CertificationStatus", "uncertified"]


def _fmt(x: float) -> str:
    """3 significant digits, values below 1e-8 as "<1e-08" (stable across machines)."""
    if x == 0.0:
        return "0"
    return "<1e-08" if abs(x) < 1e-8 else f"{x:.3g}"


@dataclass(frozen=True)
class CertificationStatus:
    """What a controller's certificate covers, printable (``str``) at 3 significant digits.

    Attributes
    ----------
    design : str
        ``"pdc"``, ``"kanayama-lmi"`` or ``"kanayama"``.
    alpha_requested : float or None
        Decay rate asked for [1/s] (for ``"kanayama-lmi"`` the upper end of its search).
    alpha : float or None
        Certified decay rate [1/s]: ``V(t) <= V(0) exp(-2 alpha t)`` inside the certified set;
        None without a certificate.
    initial_errors : tuple of (e_x, e_y, e_theta)
        The starts checked (one per robot using the controller, duplicates removed).
    lyapunov : tuple of float
        ``V(e0) = e0^T P e0`` per start (nan without ``P``).
    inside_region : tuple of bool
        Whether each start lies in the region's error box.
    region : Region or None
        Where the certificate lives (it covers the reference velocities of every robot).
    initial_condition : bool
        Whether LMI (19) was imposed at the starts.
    note : str
        Why the design is what it is (e.g. the requested rate was not certifiable).
    """

    design: str
    alpha_requested: float | None
    alpha: float | None
    initial_errors: tuple[tuple[float, float, float], ...] = ()
    lyapunov: tuple[float, ...] = ()
    inside_region: tuple[bool, ...] = ()
    region: object | None = None
    initial_condition: bool = False
    note: str = ""

    @property
    def inside(self) -> tuple[bool, ...]:
        """Per start: inside the certified set (``V(e0) <= 1`` and in the region)."""
        return tuple(bool(v <= 1.0) and r
                     for v, r in zip(self.lyapunov, self.inside_region, strict=True))

    @property
    def certified(self) -> bool:
        """True when a certificate exists and covers every start checked."""
        return self.alpha is not None and bool(self.initial_errors) and all(self.inside)

    @property
    def lowered(self) -> bool:
        """True when a PDC design's certified rate is below the requested one (Kanayama-LMI's
        request is only the upper end of its search, never "lowered")."""
        return (self.design == "pdc" and self.alpha is not None
                and self.alpha_requested is not None
                and self.alpha < self.alpha_requested)  # as adaptive's note decides

    @property
    def verdict(self) -> str:
        if self.alpha is None:
            return "not certified (no LMI certificate)"
        if not self.initial_errors:
            return "certified set e^T P e <= 1 (no initial error checked)"
        return ("certified from this initial error" if self.certified
                else "not certified from this initial error")

    def __str__(self) -> str:
        lines = [f"certification ({self.design}): {self.verdict}"]
        if self.alpha is not None:
            req = "" if self.alpha_requested is None else \
                f"requested {_fmt(self.alpha_requested)} 1/s, "
            low = " (lowered: the requested rate is not certifiable)" if self.lowered else ""
            lines.append(f"  decay rate: {req}certified {_fmt(self.alpha)} 1/s{low}")
        for e0, v, r in zip(self.initial_errors, self.lyapunov, self.inside_region,
                            strict=True):
            where = "inside the region" if r else "outside the region"
            vtxt = "" if math.isnan(v) else \
                f"V(e0) = {_fmt(v)} {'<=' if v <= 1.0 else '>'} 1, "
            lines.append(f"  e0 = ({', '.join(_fmt(x) for x in e0)}): {vtxt}{where}")
        if self.region is not None:
            lines.append(f"  region: {self.region.describe()}")
        if self.note:
            lines.append(f"  note: {self.note}")
        return "\n".join(lines)


def uncertified(design: str, note: str) -> CertificationStatus:
    """The status of a law without an LMI certificate (hand-tuned Kanayama, paper-literal)."""
    return CertificationStatus(design=design, alpha_requested=None, alpha=None, note=note)
