# Builds the ModalMorph ParaView plugin (ModalMorph.so): the ServerManager XML in xml/ and the
# modalmorph Python package embedded, so it loads without PYTHONPATH. Needs a ParaView built with
# Python (Debian: apt-get install paraview-dev). See docs/paraview.md.
#   cmake -S . -B build/plugin -G Ninja && cmake --build build/plugin
cmake_minimum_required(VERSION 3.12)
project(ModalMorph VERSION 0.1.0 LANGUAGES C CXX)

# Only the components a Python + XML plugin needs: asking for all of them would require the
# development files of every library ParaView was built with (Qt, MPI, ...).
find_package(ParaView REQUIRED COMPONENTS RemotingCore RemotingServerManager ProcessXML)
if (NOT PARAVIEW_USE_PYTHON)
  message(FATAL_ERROR "ModalMorph's filters are Python algorithms: ParaView must be built with Python")
endif ()

include(GNUInstallDirs)
set(BUILD_SHARED_LIBS ON)

paraview_plugin_scan(
  PLUGIN_FILES      "${CMAKE_CURRENT_SOURCE_DIR}/plugin/paraview.plugin"
  PROVIDES_PLUGINS  modalmorph_plugins
  ENABLE_BY_DEFAULT ON)

paraview_plugin_build(
  PLUGINS              ${modalmorph_plugins}
  RUNTIME_DESTINATION  "${CMAKE_INSTALL_BINDIR}"
  LIBRARY_DESTINATION  "${CMAKE_INSTALL_LIBDIR}"
  LIBRARY_SUBDIRECTORY "paraview-${ParaView_VERSION_MAJOR}.${ParaView_VERSION_MINOR}/plugins")
