"""Isotropic linear elastic materials (SI units) and the constants the elements use."""
from __future__ import annotations

import numbers
from dataclasses import dataclass

from .errors import ModalMorphError


@dataclass(frozen=True)
class Material:
    """An isotropic linear elastic material.

    Parameters
    ----------
    E : float
        Young's modulus, Pa.
    nu : float
        Poisson's ratio, dimensionless, in (-1, 0.5).
    rho : float
        Density, kg/m^3.
    """

    E: float
    nu: float
    rho: float

    def __post_init__(self) -> None:
        for name in ("E", "nu", "rho"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or value != value or value in (float("inf"), float("-inf")):
                raise ModalMorphError(f"material {name} must be a finite number, got {value!r}")
        if self.E <= 0:
            raise ModalMorphError(f"Young's modulus E must be > 0 Pa, got {self.E}")
        if self.rho <= 0:
            raise ModalMorphError(f"density rho must be > 0 kg/m^3, got {self.rho}")
        if not -1.0 < self.nu < 0.5:
            raise ModalMorphError(
                f"Poisson's ratio nu must lie in (-1, 0.5), got {self.nu}; "
                "use 0.49 for a nearly incompressible tissue")

    @property
    def alpha(self) -> float:
        """nu / (1 - nu), dimensionless."""
        return self.nu / (1.0 - self.nu)

    @property
    def beta(self) -> float:
        """E (1 - nu) / ((1 + nu)(1 - 2 nu)), Pa: the plane-strain/3D constrained modulus."""
        return self.E * (1.0 - self.nu) / ((1.0 + self.nu) * (1.0 - 2.0 * self.nu))

    @property
    def xi(self) -> float:
        """(1 - 2 nu) / (2 (1 - nu)), dimensionless: shear modulus over beta."""
        return (1.0 - 2.0 * self.nu) / (2.0 * (1.0 - self.nu))


#: Named presets. Values are typical handbook figures, SI units.
#: ``polyethylene`` is the paper's virtual material (low-density polyethylene).
#: ``soft-tissue`` is a generic passive soft tissue (order of magnitude of passive myocardium).
MATERIALS: dict[str, Material] = {
    "polyethylene": Material(E=0.2e9, nu=0.42, rho=920.0),
    "soft-tissue": Material(E=10.0e3, nu=0.45, rho=1060.0),
    "myocardium": Material(E=50.0e3, nu=0.49, rho=1060.0),
    "rubber": Material(E=2.0e6, nu=0.48, rho=1100.0),
}


def material_from(name: str = "polyethylene", E: float | None = None, nu: float | None = None,
                  rho: float | None = None) -> Material:
    """Return a preset by name, with any of E (Pa), nu, rho (kg/m^3) overriding it."""
    if name not in MATERIALS:
        raise ModalMorphError(
            f"unknown material {name!r}; choose one of {', '.join(sorted(MATERIALS))} "
            "or give E, nu and rho")
    base = MATERIALS[name]
    return Material(E=_real("E", base.E if E is None else E), nu=_real("nu", base.nu if nu is None else nu),
                    rho=_real("rho", base.rho if rho is None else rho))


def _real(name: str, value) -> float:
    """``value`` as a float; anything but a real number (text, complex, bool) is refused."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ModalMorphError(f"material {name} must be a finite number, got {value!r}")
    return float(value)
