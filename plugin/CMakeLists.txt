# paraview_add_plugin names each PYTHON_MODULES entry by its path relative to the directory it is
# called from, so the package is staged as <binary dir>/embed/modalmorph/*.py and the plugin is
# added from there (ModalMorphPlugin.cmake becomes that directory's CMakeLists.txt).
set(modalmorph_package_dir "${PROJECT_SOURCE_DIR}/python/modalmorph")
set(modalmorph_stage_dir "${CMAKE_CURRENT_BINARY_DIR}/embed")
set(modalmorph_xml "${PROJECT_SOURCE_DIR}/xml/ModalMorph.xml")

file(GLOB_RECURSE modalmorph_sources CONFIGURE_DEPENDS RELATIVE "${modalmorph_package_dir}"
  "${modalmorph_package_dir}/*.py")
list(SORT modalmorph_sources)
set(modalmorph_python_modules)
foreach (source IN LISTS modalmorph_sources)
  configure_file("${modalmorph_package_dir}/${source}" "${modalmorph_stage_dir}/modalmorph/${source}"
    COPYONLY)
  list(APPEND modalmorph_python_modules "modalmorph/${source}")
endforeach ()

configure_file(ModalMorphPlugin.cmake "${modalmorph_stage_dir}/CMakeLists.txt" COPYONLY)
add_subdirectory("${modalmorph_stage_dir}" "${CMAKE_CURRENT_BINARY_DIR}/embed-build")
