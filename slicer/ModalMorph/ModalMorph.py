"""ModalMorph: physics-based morphing of two models into a browsable sequence (3D Slicer module).

The work is done by :class:`ModalMorphLib.logic.MorphLogic`, which needs no Slicer application;
this file holds what Slicer loads: the module description, the widget, the module logic and the
self-test run by Slicer's test runner.
"""
from __future__ import annotations

import traceback
from pathlib import Path

import slicer
from slicer.ScriptedLoadableModule import (ScriptedLoadableModule, ScriptedLoadableModuleLogic,
                                           ScriptedLoadableModuleTest, ScriptedLoadableModuleWidget)

from ModalMorphLib import dependencies

MODULE_DIR = Path(__file__).resolve().parent


class ModalMorph(ScriptedLoadableModule):
    """Module description shown by Slicer."""

    def __init__(self, parent) -> None:
        super().__init__(parent)
        parent.title = "ModalMorph"
        parent.categories = ["Shape Analysis"]
        parent.dependencies = ["Sequences"]
        parent.contributors = ["ModalMorph developers"]
        parent.helpText = (
            "Morph a source model into a target model by finite-element modal matching and "
            "Lagrange's equation. Apply adds a copy of the source carrying the match as point "
            "arrays, and a sequence of the transitional shapes with a sequence browser: scrub it "
            "with the Sequences toolbar. Contours (constant z) are morphed in 2D, surfaces in 3D.")
        parent.acknowledgementText = (
            "After Sclaroff and Pentland's modal matching and the physics-based morphing of "
            "Sclaroff's isoparametric Gaussian element. Sample data: Sunnybrook Cardiac Data (CC0).")


class ModalMorphWidget(ScriptedLoadableModuleWidget):
    """Inputs, parameters with the engine's defaults and help, Apply, progress and status."""

    def setup(self) -> None:
        super().setup()
        ui_widget = slicer.util.loadUI(self.resourcePath("UI/ModalMorph.ui"))
        self.layout.addWidget(ui_widget)
        self.ui = slicer.util.childWidgetVariables(ui_widget)
        ui_widget.setMRMLScene(slicer.mrmlScene)
        self.logic = None
        self.ui.sourceSelector.connect("currentNodeChanged(vtkMRMLNode*)", self.updateApplyButton)
        self.ui.targetSelector.connect("currentNodeChanged(vtkMRMLNode*)", self.updateApplyButton)
        self.ui.applyButton.connect("clicked(bool)", self.onApply)
        self.ui.defaultsButton.connect("clicked(bool)", self.showDefaults)
        if self.engineReady():
            self.setUpParameters()
        else:
            self.setParametersEnabled(False)
            self.setStatus("ModalMorph needs Python packages Slicer lacks ("
                           + ", ".join(dependencies.missing_requirements() or ["modalmorph"])
                           + "); Apply offers to install them.")
        self.updateApplyButton()

    # --- engine and its dependencies ------------------------------------------------------------

    @staticmethod
    def engineReady() -> bool:
        """Whether the engine and its packages can be imported without installing anything."""
        return dependencies.make_engine_importable(MODULE_DIR) and not dependencies.missing_requirements()

    def installDependencies(self) -> bool:
        """Install the missing packages with pip once the user agrees; True when all are there."""
        missing = dependencies.missing_requirements()
        if missing:
            question = ("ModalMorph needs these Python packages, which this Slicer lacks:\n\n  "
                        + "\n  ".join(missing) + "\n\nInstall them now with pip (needs a network "
                        "connection; Slicer may need a restart afterwards)?")
            if not slicer.util.confirmOkCancelDisplay(question, windowTitle="ModalMorph"):
                self.setStatus("Not installed: " + ", ".join(missing) + ".")
                return False
            self.setStatus("Installing " + ", ".join(missing) + " ...")
            with slicer.util.tryWithErrorDisplay("Could not install " + ", ".join(missing),
                                                 waitCursor=True):
                slicer.util.pip_install(" ".join(missing))
        if not self.engineReady():
            self.setStatus("The ModalMorph engine (Python package modalmorph) was not found next to "
                           "the module nor in a source checkout; see the module's README.")
            return False
        return True

    # --- parameters -----------------------------------------------------------------------------

    def setUpParameters(self) -> None:
        """Fill the choices and tooltips from the engine and show its defaults (once)."""
        from ModalMorphLib import parameters

        help_texts = parameters.option_descriptions()
        for name, widget_name in parameters.CHOICE_WIDGETS.items():
            combo = getattr(self.ui, widget_name)
            combo.clear()
            combo.addItems(parameters.choices(name))
            combo.toolTip = help_texts[name]
        for name, widget_name in parameters.NUMBER_WIDGETS.items():
            getattr(self.ui, widget_name).toolTip = help_texts[name]
        for name, widget_name in parameters.AUTO_WIDGETS.items():
            spin = getattr(self.ui, widget_name)
            spin.toolTip = f"{help_texts[name]} The lowest value, '{spin.specialValueText}', " \
                           "leaves it to the engine (the material preset for E, nu, rho)."
        for widget_name in parameters.DAMPING_WIDGETS:
            getattr(self.ui, widget_name).toolTip = help_texts["damping"]
        self.showDefaults()
        self.setParametersEnabled(True)

    def showDefaults(self) -> None:
        """Put the engine's defaults (modalmorph.DEFAULTS) into every parameter widget."""
        from modalmorph import DEFAULTS
        from ModalMorphLib import parameters

        for name, widget_name in parameters.CHOICE_WIDGETS.items():
            combo = getattr(self.ui, widget_name)
            combo.currentIndex = combo.findText(parameters.choice_text(getattr(DEFAULTS, name)))
        for name, widget_name in parameters.NUMBER_WIDGETS.items():
            getattr(self.ui, widget_name).value = getattr(DEFAULTS, name)
        for name, widget_name in parameters.AUTO_WIDGETS.items():
            spin = getattr(self.ui, widget_name)
            value = getattr(DEFAULTS, name)
            spin.value = spin.minimum if value is None else value
        for widget_name, value in zip(parameters.DAMPING_WIDGETS, DEFAULTS.damping):
            getattr(self.ui, widget_name).value = value

    def options(self) -> dict:
        """The engine options the widgets show."""
        from ModalMorphLib import parameters

        options = {name: parameters.choice_value(name, getattr(self.ui, w).currentText)
                   for name, w in parameters.CHOICE_WIDGETS.items()}
        for name, widget_name in parameters.NUMBER_WIDGETS.items():
            options[name] = getattr(self.ui, widget_name).value
        for name, widget_name in parameters.AUTO_WIDGETS.items():
            spin = getattr(self.ui, widget_name)
            options[name] = None if spin.value == spin.minimum else spin.value
        options["damping"] = tuple(getattr(self.ui, w).value for w in parameters.DAMPING_WIDGETS)
        for name in ("steps", "frames", "match_modes"):
            if options[name] is not None:
                options[name] = int(options[name])
        return options

    def setParametersEnabled(self, enabled: bool) -> None:
        self.ui.parametersCollapsibleButton.enabled = enabled
        self.ui.advancedCollapsibleButton.enabled = enabled
        self.ui.defaultsButton.enabled = enabled

    # --- running ----------------------------------------------------------------------------------

    def updateApplyButton(self, *_) -> None:
        source, target = self.ui.sourceSelector.currentNode(), self.ui.targetSelector.currentNode()
        self.ui.applyButton.enabled = source is not None and target is not None

    def setStatus(self, text: str) -> None:
        self.ui.statusLabel.text = text

    def onProgress(self, fraction: float, message: str) -> None:
        self.ui.progressBar.value = int(round(100 * fraction))
        self.setStatus(message)
        slicer.app.processEvents()

    def onApply(self) -> None:
        """Morph and show the sequence; on first use, install what is missing (asked first)."""
        if not self.engineReady():
            if self.installDependencies():
                self.setUpParameters()
                self.setStatus("Installed. Check the parameters, then press Apply.")
            return
        if self.logic is None:
            self.logic = ModalMorphLogic()
        self.ui.applyButton.enabled = False
        self.ui.progressBar.value = 0
        self.ui.progressBar.visible = True
        try:
            with slicer.util.WaitCursor():
                nodes = self.logic.run(self.ui.sourceSelector.currentNode(),
                                       self.ui.targetSelector.currentNode(), self.options(),
                                       progress=self.onProgress)
        except ValueError as error:
            self.setStatus(f"Not morphed: {error}")
            return
        except Exception as error:
            self.setStatus(f"Failed: {error}")
            slicer.util.errorDisplay(f"ModalMorph failed: {error}", detailedText=traceback.format_exc())
            return
        finally:
            self.ui.progressBar.visible = False
            self.updateApplyButton()
        slicer.modules.sequences.showSequenceBrowser(nodes.browser)
        morph = nodes.morph
        self.setStatus(f"{len(morph.times)} frames in '{nodes.sequence.GetName()}'; "
                       f"{morph.match.n_matched} of {len(morph.match.target_index)} source nodes "
                       f"matched; final mean distance {morph.metrics['mean_distance'][-1]:.3g} "
                       "of the target's size."
                       + (f" Warning: {morph.metrics['folds']} frames fold (self-intersections or "
                          "flipped triangles)." if morph.metrics.get("folds") else ""))


class ModalMorphLogic(ScriptedLoadableModuleLogic):
    """The module logic Slicer knows; the morphing itself is MorphLogic's (no application needed)."""

    def __init__(self) -> None:
        super().__init__()
        dependencies.make_engine_importable(MODULE_DIR)
        from ModalMorphLib.logic import MorphLogic

        self._logic = MorphLogic()

    def run(self, source_node, target_node, options=None, progress=None):
        """See :meth:`ModalMorphLib.logic.MorphLogic.run`."""
        return self._logic.run(source_node, target_node, options, progress)

    def runSequence(self, keyframes_node, options=None, periodic=False, frames_per_segment=None,
                    progress=None):
        """See :meth:`ModalMorphLib.logic.SequenceLogic.run` (a sequence of models in)."""
        from ModalMorphLib.logic import SequenceLogic

        return SequenceLogic().run(keyframes_node, options, periodic, frames_per_segment, progress)


class ModalMorphTest(ScriptedLoadableModuleTest):
    """Run by Slicer's test runner (and by Reload and Test): real models, real sequence module."""

    def setUp(self) -> None:
        slicer.mrmlScene.Clear(0)

    def runTest(self) -> None:
        self.setUp()
        self.test_contours_become_a_browsable_sequence()
        self.setUp()
        self.test_bad_input_leaves_the_scene_unchanged()

    def _sunnybrook_models(self):
        import modalmorph

        folder = Path(modalmorph.__file__).parent / "data" / "sunnybrook" / "SC-N-02" / "2d"
        return [slicer.util.loadModel(str(folder / f"slice05_{phase}.vtp")) for phase in ("ED", "ES")]

    def test_contours_become_a_browsable_sequence(self) -> None:
        self.delayDisplay("Morphing a Sunnybrook LV contour from ED to ES")
        if not ModalMorphWidget.engineReady():
            self.skipTest("the engine's packages are not installed")
        import modalmorph
        from modalmorph.io.vtkio import polydata_points, shape_from_polydata
        from ModalMorphLib import logic as lib

        source, target = self._sunnybrook_models()
        options = {"steps": 20}
        nodes = ModalMorphLogic().run(source, target, options)
        expected = modalmorph.morph(shape_from_polydata(source.GetPolyData()),
                                    shape_from_polydata(target.GetPolyData()), **options)
        sequence = nodes.sequence
        self.assertEqual(sequence.GetNumberOfDataNodes(), len(expected.times))
        self.assertEqual(sequence.GetIndexUnit(), lib.TIME_UNIT)
        last = sequence.GetNumberOfDataNodes() - 1
        self.assertAlmostEqual(float(sequence.GetNthIndexValue(last)), expected.times[-1], places=6)
        points = polydata_points(sequence.GetNthDataNode(last).GetPolyData())[:, :2]
        self.assertLess(float(abs(points - expected.frames[-1]).max()), 1e-6)
        self.assertIsNotNone(nodes.proxy)
        nodes.browser.SetSelectedItemNumber(last)
        proxy_points = polydata_points(nodes.proxy.GetPolyData())[:, :2]
        self.assertLess(float(abs(proxy_points - expected.frames[-1]).max()), 1e-6)
        self.delayDisplay("Sequence and proxy match the engine")

    def test_bad_input_leaves_the_scene_unchanged(self) -> None:
        self.delayDisplay("Refusing a source that is also the target")
        if not ModalMorphWidget.engineReady():
            self.skipTest("the engine's packages are not installed")
        import modalmorph

        source, _ = self._sunnybrook_models()
        count = slicer.mrmlScene.GetNumberOfNodes()
        with self.assertRaises(modalmorph.ModalMorphError):
            ModalMorphLogic().run(source, source, {})
        self.assertEqual(slicer.mrmlScene.GetNumberOfNodes(), count)
        self.delayDisplay("Scene unchanged")
