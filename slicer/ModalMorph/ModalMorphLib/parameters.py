"""The engine options as the module's widget shows them: widget names, choices, help texts.

The tooltips are read from :class:`modalmorph.Options`'s docstring, so they state the engine's
units and meanings, and the choices are the engine's own tuples.
"""
from __future__ import annotations

import inspect
import re

from modalmorph.materials import MATERIALS
from modalmorph.options import ASSIGNMENTS, ELEMENTS, MASSES, OPTION_NAMES, REFINEMENTS, SCALES, Options


def option_descriptions() -> dict:
    """Option name -> "type: description" (plain text) from the numpydoc ``Attributes`` section of Options.

    A heading naming several options (``E, nu, rho : float or None``) gives each the same text.
    """
    lines = inspect.cleandoc(Options.__doc__).splitlines()
    start = lines.index("Attributes") + 2
    out: dict = {}
    names: list = []
    for line in lines[start:]:
        if not line.strip():
            break
        if not line.startswith(" ") and " : " in line:
            heading, kind = line.split(" : ", 1)
            names = [n.strip() for n in heading.split(",")]
            for name in names:
                out[name] = f"{kind.strip()}:"
        else:
            for name in names:
                out[name] += " " + line.strip()
    return {name: _plain(out[name]) for name in OPTION_NAMES if name in out}


def _plain(text: str) -> str:
    """Docstring markup as plain text: ``x`` and :role:`x` become x."""
    return re.sub(r":\w+:`([^`]*)`", r"\1", text).replace("``", "")


#: Option -> object name of its combo box in Resources/UI/ModalMorph.ui.
CHOICE_WIDGETS = {"element": "elementComboBox", "material": "materialComboBox",
                  "assignment": "assignmentComboBox", "mass": "massComboBox", "dim": "dimComboBox",
                  "scale": "scaleComboBox", "refine": "refineComboBox"}
#: Option -> object name of its spin box.
NUMBER_WIDGETS = {"steps": "stepsSpinBox", "frames": "framesSpinBox", "k": "kSpinBox", "modes_fraction": "modesFractionSpinBox",
                  "sigma_factor": "sigmaFactorSpinBox", "max_affinity": "maxAffinitySpinBox",
                  "cx": "cxSpinBox", "cv": "cvSpinBox", "dt": "dtSpinBox", "tol": "tolSpinBox",
                  "min_confidence": "minConfidenceSpinBox"}
#: Options whose None (the engine picks) is the spin box's minimum, shown as its special text.
AUTO_WIDGETS = {"sigma": "sigmaSpinBox", "match_modes": "matchModesSpinBox", "radius": "radiusSpinBox",
                "nodes": "nodesSpinBox",
                "E": "youngsModulusSpinBox", "nu": "poissonRatioSpinBox", "rho": "densitySpinBox"}
#: The two spin boxes of ``damping`` (low, high).
DAMPING_WIDGETS = ("dampingLowSpinBox", "dampingHighSpinBox")

#: Text of a choice that leaves the option to the engine (None).
AUTO = "auto"


#: Option -> the values its combo box offers, in the engine's order (None: the engine picks).
CHOICE_VALUES = {"element": ELEMENTS, "assignment": ASSIGNMENTS, "mass": MASSES,
                 "material": tuple(sorted(MATERIALS)), "dim": (None, 2, 3), "scale": SCALES,
                 "refine": REFINEMENTS}


def choices(name: str) -> list:
    """The texts a combo box offers for option ``name``, the engine's values in its order."""
    return [choice_text(v) for v in CHOICE_VALUES[name]]


def choice_text(value) -> str:
    """A combo box text of an option value (None is :data:`AUTO`)."""
    return AUTO if value is None else str(value)


def choice_value(name: str, text: str):
    """The option value of a combo box text: :data:`AUTO` is None where None is a choice (``scale``
    has a value of its own named "auto"), ``dim`` is an int."""
    if text == AUTO and None in CHOICE_VALUES[name]:
        return None
    return int(text) if name == "dim" else text
