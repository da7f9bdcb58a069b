# Copied by plugin/CMakeLists.txt next to the staged package; the variables come from there.
# XML_DOCUMENTATION OFF: the HTML help pages need Qt's help tools; the panels' tooltips come from
# the XML's Documentation elements either way.
paraview_add_plugin(ModalMorph
  VERSION            "${PROJECT_VERSION}"
  SERVER_MANAGER_XML "${modalmorph_xml}"
  PYTHON_MODULES     ${modalmorph_python_modules}
  XML_DOCUMENTATION  OFF)
