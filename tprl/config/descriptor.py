"""How a face is described (:mod:`tprl.descriptor`): :class:`DescriptorConfig`, its defaults and its checks.

The configuration is kept apart from the description, which needs scipy and
libigl, so that the study's configuration and the command line's options
(with their defaults in ``--help``) are read without importing them.
:mod:`tprl.descriptor` exports the same names.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from ..errors import ConfigError
from . import check_count, option
from .geodesics import METHODS
from .landmarks import REFERENCE_LANDMARKS

__all__ = ["REPRESENTATIONS", "EXTRACTIONS", "AXES", "UPS", "DescriptorConfig"]

REPRESENTATIONS = ("3prl", "levels", "radial")
EXTRACTIONS = ("exact", "band")
AXES = ("reference", "surface")
UPS = ("center", "nose")


@dataclass(frozen=True)
class DescriptorConfig:
    """How a face is described.

    Parameters
    ----------
    levels : int
        K, the number of level curves (1 to 1000).
    lines : int
        M, the number of radial curves (1 to 3600), at angles ``2 pi j / M``.
    geodesic : {"heat", "dijkstra", "exact"}
        How the potentials are computed (see :mod:`tprl.geodesics`).
    extract : {"exact", "band"}
        Exact curves or the paper's vertex bands.
    alpha : {"boundary", "max"} or float
        The choice of the last level value ``alpha_K`` (see :mod:`tprl.levels`);
        a span written as text (``"100"``) is read as a number.
    representation : {"3prl", "levels", "radial"}
    reference : tuple of str
        The landmarks whose potentials are summed: the paper's three by
        default, ``("nose_tip",)`` for the unipolar baseline (or their names
        comma-separated).  The radial
        frame is always built from the three reference points.
    eps : float, optional
        Level band half-width, in potential units (mm); also the width of the
        level-0 set that defines C_e.  Default ``2 h``, h the mean edge length.
    eps_p : float, optional
        Radial band half-width (distance to the plane).  Default ``h``.
    heat_time_factor : float
        Heat method time step, in units of ``h**2``.
    axis : {"reference", "surface"}
        The axis the cutting half-planes turn around: the normal of the
        reference-point triangle (the default, as the design asks), or the
        surface normal at C_e (the least-variance direction of the vertices
        within ``axis_radius``, oriented like the triangle normal).  Around the
        nose tip (the unipolar baseline) the triangle normal is tilted some 45
        degrees from the surface, so the sideways half-planes graze the nose
        and their curves close on themselves; ``"surface"`` avoids that.
    axis_radius : float
        Radius (mm) of the patch for ``axis="surface"``.
    up : {"center", "nose"}
        Where the reference direction (angle 0) starts, towards the midpoint of
        the eye corners: C_e (the default, as the design asks) or the nose
        tip.  With the two eye corners alone as reference points, C_e lies on
        the eye line and "up" from it is ill-conditioned; ``"nose"`` is not.
    curve_samples : int
        T, the samples of each curve kept whole (``Descriptor.radial_curves`` and
        ``Descriptor.level_curves``, the input of the elastic matchers), 4 to 10000.
    """

    levels: int = option(20, help="K, the number of level curves")
    lines: int = option(36, help="M, the number of radial curves")
    geodesic: str = option("heat", choices=METHODS, help="how the geodesic potentials are computed")
    extract: str = option("exact", choices=EXTRACTIONS, help="exact curves, or the paper's vertex bands")
    alpha: str | float = option("boundary", help="the last level: 'boundary' (the lowest potential on the border), "
                                                 "'max' (the paper's), or a span in mm above the minimum")
    representation: str = option("3prl", choices=REPRESENTATIONS,
                                 help="3prl, or a baseline: the level curves alone, the radial curves alone")
    reference: tuple[str, ...] = option(REFERENCE_LANDMARKS, help="the landmarks whose potentials are summed "
                                                                   "(comma-separated)")
    eps: float | None = option(None, help="level band half-width, in mm (default: 2 x the mean edge length)")
    eps_p: float | None = option(None, help="radial band half-width, in mm (default: the mean edge length)")
    heat_time_factor: float = option(1.0, help="heat method time step, in squared mean edge lengths")
    axis: str = option("reference", choices=AXES, help="axis of the radial half-planes: the normal of the "
                                                       "reference-point triangle, or the surface normal at C_e")
    axis_radius: float = option(10.0, help="radius (mm) of the patch whose normal is axis='surface'")
    up: str = option("center", choices=UPS, help="where angle 0 points from: C_e, or the nose tip")
    curve_samples: int = option(50, help="T, the samples of each whole curve the curve matchers compare")

    def __post_init__(self):
        check_count("levels", self.levels, 1, 1000)
        check_count("lines", self.lines, 1, 3600)
        check_count("curve_samples", self.curve_samples, 4, 10000)
        for name, allowed in (("geodesic", METHODS), ("extract", EXTRACTIONS),
                              ("representation", REPRESENTATIONS), ("axis", AXES), ("up", UPS)):
            if getattr(self, name) not in allowed:
                raise ConfigError(f"{name} must be one of {', '.join(allowed)}; got {getattr(self, name)!r}")
        if isinstance(self.alpha, str) and self.alpha not in ("boundary", "max"):
            try:  # a span written as text (a flag's value): "100"
                object.__setattr__(self, "alpha", float(self.alpha))
            except ValueError:
                raise ConfigError(f"alpha must be 'boundary', 'max' or a span in mm, got {self.alpha!r}") from None
        if not isinstance(self.alpha, str) and not (
                isinstance(self.alpha, (int, float)) and math.isfinite(self.alpha) and self.alpha > 0):
            raise ConfigError(f"an alpha span must be a positive number of mm, got {self.alpha!r}")
        reference = tuple(self.reference) if not isinstance(self.reference, str) else tuple(
            name.strip() for name in self.reference.split(","))
        if not reference or len(set(reference)) != len(reference):
            raise ConfigError(f"reference must name one or more distinct landmarks, got {self.reference!r}")
        object.__setattr__(self, "reference", reference)
        for name in ("eps", "eps_p", "axis_radius"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value > 0):
                raise ConfigError(f"{name} must be a positive number, got {value!r}")
        if not (math.isfinite(self.heat_time_factor) and self.heat_time_factor > 0):
            raise ConfigError(f"heat_time_factor must be positive, got {self.heat_time_factor!r}")

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["reference"] = list(self.reference)
        return d

    @classmethod
    def from_dict(cls, d) -> "DescriptorConfig":
        known = {f.name for f in dataclasses.fields(cls)}
        d = {k: v for k, v in dict(d).items() if k in known}
        if "reference" in d:
            d["reference"] = tuple(d["reference"])
        return cls(**d)
