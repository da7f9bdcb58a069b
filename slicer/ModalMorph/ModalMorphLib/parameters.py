"""Help texts of the engine options, read from :class:`modalmorph.Options`'s docstring.

The widget's tooltips come from here, so they state the same units and meanings as the engine.
"""
from __future__ import annotations

import inspect
import re

from modalmorph.options import OPTION_NAMES, Options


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
