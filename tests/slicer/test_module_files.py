"""The Slicer module's files agree with each other and with the engine (no MRML needed)."""
import ast
import re
import subprocess
import sys
import tomllib
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from modalmorph.options import DEFAULTS, OPTION_NAMES
from ModalMorphLib import dependencies, parameters

REPO = Path(__file__).resolve().parents[2]
MODULE_DIR = REPO / "slicer" / "ModalMorph"
UI = ET.parse(MODULE_DIR / "Resources" / "UI" / "ModalMorph.ui").getroot()
WIDGETS = {w.get("name"): w for w in UI.iter("widget")}
SPIN_BOXES = ("QSpinBox", "QDoubleSpinBox")


def ui_property(widget, name: str):
    for prop in widget.findall("property"):
        if prop.get("name") == name:
            return prop[0].text
    return None


def widget_range(name: str) -> tuple:
    w = WIDGETS[name]
    return float(ui_property(w, "minimum")), float(ui_property(w, "maximum"))


def test_every_option_has_exactly_one_widget():
    mapped = (list(parameters.CHOICE_WIDGETS) + list(parameters.NUMBER_WIDGETS)
              + list(parameters.AUTO_WIDGETS) + ["damping"])
    assert sorted(mapped) == sorted(OPTION_NAMES)


@pytest.mark.parametrize("name", sorted(parameters.CHOICE_WIDGETS))
def test_choice_widgets_are_combo_boxes_offering_the_default(name):
    assert WIDGETS[parameters.CHOICE_WIDGETS[name]].get("class") == "QComboBox"
    default = getattr(DEFAULTS, name)
    assert parameters.choice_text(default) in parameters.choices(name)
    assert parameters.choice_value(name, parameters.choice_text(default)) == default


@pytest.mark.parametrize("name", sorted(parameters.NUMBER_WIDGETS))
def test_number_widgets_can_show_the_default_exactly(name):
    widget = WIDGETS[parameters.NUMBER_WIDGETS[name]]
    assert widget.get("class") in SPIN_BOXES
    low, high = widget_range(parameters.NUMBER_WIDGETS[name])
    default = getattr(DEFAULTS, name)
    assert low <= default <= high
    if widget.get("class") == "QDoubleSpinBox":
        assert round(default, int(ui_property(widget, "decimals"))) == default


@pytest.mark.parametrize("name", sorted(parameters.AUTO_WIDGETS))
def test_auto_widgets_show_none_as_their_minimum(name):
    widget = WIDGETS[parameters.AUTO_WIDGETS[name]]
    assert widget.get("class") in SPIN_BOXES
    assert ui_property(widget, "specialValueText")
    assert getattr(DEFAULTS, name) is None


def test_damping_widgets_can_show_the_default():
    for widget_name, default in zip(parameters.DAMPING_WIDGETS, DEFAULTS.damping):
        low, high = widget_range(widget_name)
        assert low <= default <= high
        assert round(default, int(ui_property(WIDGETS[widget_name], "decimals"))) == default


def test_every_option_has_a_help_text_with_its_unit():
    texts = parameters.option_descriptions()
    assert sorted(texts) == sorted(OPTION_NAMES)
    assert "Pa" in texts["E"] and "kg/m^3" in texts["rho"] and "omega_1" in texts["dt"]
    assert not any("``" in t or ":data:" in t for t in texts.values())


def test_widget_code_uses_only_widgets_of_the_ui_file():
    source = (MODULE_DIR / "ModalMorph.py").read_text()
    ast.parse(source)
    used = set(re.findall(r"self\.ui\.(\w+)", source))
    used |= {*parameters.CHOICE_WIDGETS.values(), *parameters.NUMBER_WIDGETS.values(),
             *parameters.AUTO_WIDGETS.values(), *parameters.DAMPING_WIDGETS}
    assert used - set(WIDGETS) == set()
    assert {"sourceSelector", "targetSelector", "applyButton", "statusLabel",
            "advancedCollapsibleButton"} <= used


def test_widget_code_defines_the_module_classes():
    tree = ast.parse((MODULE_DIR / "ModalMorph.py").read_text())
    classes = {node.name for node in tree.body if isinstance(node, ast.ClassDef)}
    assert {"ModalMorph", "ModalMorphWidget", "ModalMorphLogic", "ModalMorphTest"} <= classes


def test_module_cmake_lists_every_script_and_resource():
    cmake = (MODULE_DIR / "CMakeLists.txt").read_text()
    scripts = sorted(p.relative_to(MODULE_DIR).as_posix() for p in MODULE_DIR.rglob("*.py"))
    listed = [s.replace("${MODULE_NAME}", "ModalMorph") for s in
              re.search(r"set\(MODULE_PYTHON_SCRIPTS(.*?)\)", cmake, re.S).group(1).split()]
    assert sorted(listed) == scripts
    resources = re.search(r"set\(MODULE_PYTHON_RESOURCES(.*?)\)", cmake, re.S).group(1).split()
    for resource in resources:
        assert (MODULE_DIR / resource.replace("${MODULE_NAME}", "ModalMorph")).is_file(), resource
    assert "slicerMacroBuildScriptedModule" in cmake


def test_extension_cmake_has_the_metadata():
    cmake = (REPO / "slicer" / "CMakeLists.txt").read_text()
    for variable in ("EXTENSION_HOMEPAGE", "EXTENSION_CATEGORY", "EXTENSION_CONTRIBUTORS",
                     "EXTENSION_DESCRIPTION", "EXTENSION_ICONURL", "EXTENSION_SCREENSHOTURLS",
                     "EXTENSION_DEPENDS"):
        assert f"set({variable} " in cmake
    assert "add_subdirectory(ModalMorph)" in cmake and "find_package(Slicer REQUIRED)" in cmake


def test_requirements_are_the_engine_dependencies():
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    assert sorted(dependencies.REQUIREMENTS.values()) == sorted(project["dependencies"])


def test_missing_requirements_lists_what_cannot_be_imported(monkeypatch):
    monkeypatch.setattr(dependencies, "REQUIREMENTS",
                        {"numpy": "numpy>=1.24", "no_such_module_mm": "no-such-module>=1"})
    assert dependencies.missing_requirements() == ["no-such-module>=1"]


def test_checkout_python_dir_is_found_from_the_module(tmp_path):
    assert dependencies.checkout_python_dir(MODULE_DIR) == REPO / "python"
    (tmp_path / "a" / "b").mkdir(parents=True)
    assert dependencies.checkout_python_dir(tmp_path / "a" / "b") is None


def test_engine_is_made_importable_from_a_source_checkout(tmp_path):
    """In a Python that has no modalmorph (-I -S: no site-packages, no PYTHONPATH)."""
    script = (
        "import sys, importlib.util, pathlib\n"
        f"module_dir = pathlib.Path({str(MODULE_DIR)!r})\n"
        "sys.path.insert(0, str(module_dir))\n"
        "from ModalMorphLib import dependencies\n"
        "print(importlib.util.find_spec('modalmorph') is not None)\n"
        "print(dependencies.make_engine_importable(module_dir))\n"
        "print(importlib.util.find_spec('modalmorph').origin)\n")
    out = subprocess.run([sys.executable, "-I", "-S", "-c", script], cwd=tmp_path,
                         capture_output=True, text=True, check=True)
    assert out.stdout.splitlines() == ["False", "True",
                                       str(REPO / "python" / "modalmorph" / "__init__.py")]
