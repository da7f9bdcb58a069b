#-----------------------------------------------------------------------------
set(MODULE_NAME ModalMorph)

#-----------------------------------------------------------------------------
set(MODULE_PYTHON_SCRIPTS
  ${MODULE_NAME}.py
  ModalMorphLib/__init__.py
  ModalMorphLib/dependencies.py
  ModalMorphLib/logic.py
  ModalMorphLib/parameters.py
  )

set(MODULE_PYTHON_RESOURCES
  Resources/Icons/${MODULE_NAME}.png
  Resources/UI/${MODULE_NAME}.ui
  )

#-----------------------------------------------------------------------------
slicerMacroBuildScriptedModule(
  NAME ${MODULE_NAME}
  SCRIPTS ${MODULE_PYTHON_SCRIPTS}
  RESOURCES ${MODULE_PYTHON_RESOURCES}
  WITH_GENERIC_TESTS
  )

#-----------------------------------------------------------------------------
# The engine: the repository's python/modalmorph package, placed next to the module (where
# Slicer's Python finds it) in the build tree and in the installed extension.
set(_engine_root ${CMAKE_CURRENT_SOURCE_DIR}/../../python)
file(GLOB_RECURSE _engine_files RELATIVE ${_engine_root}
  ${_engine_root}/modalmorph/*.py
  ${_engine_root}/modalmorph/data/*
  )
foreach(_file IN LISTS _engine_files)
  configure_file(${_engine_root}/${_file}
    ${CMAKE_BINARY_DIR}/${Slicer_QTSCRIPTEDMODULES_LIB_DIR}/${_file} COPYONLY)
  get_filename_component(_folder ${_file} DIRECTORY)
  install(FILES ${_engine_root}/${_file}
    DESTINATION ${Slicer_INSTALL_QTSCRIPTEDMODULES_LIB_DIR}/${_folder}
    COMPONENT RuntimeLibraries)
endforeach()

#-----------------------------------------------------------------------------
if(BUILD_TESTING)
  # Register the module's ScriptedLoadableModuleTest with Slicer's test runner.
  slicer_add_python_unittest(SCRIPT ${MODULE_NAME}.py)
endif()
