# paraview_add_plugin names each PYTHON_MODULES entry by its path relative to the directory it is
# called from: "<folder>/<name>.py" becomes module "<folder>.<name>", with only "." mangled in the
# generated C++ names (ParaView 5.11), so a "/" in a deeper folder breaks the build.  Each
# subpackage is therefore staged in a folder named by its dotted package name
# (<binary dir>/embed/modalmorph.fem/modes.py -> module modalmorph.fem.modes) and the plugin is
# added from there (ModalMorphPlugin.cmake becomes that directory's CMakeLists.txt).
set(modalmorph_package_dir "${PROJECT_SOURCE_DIR}/python/modalmorph")
set(modalmorph_stage_dir "${CMAKE_CURRENT_BINARY_DIR}/embed")
set(modalmorph_xml "${PROJECT_SOURCE_DIR}/xml/ModalMorph.xml")

file(GLOB_RECURSE modalmorph_sources CONFIGURE_DEPENDS RELATIVE "${modalmorph_package_dir}"
  "${modalmorph_package_dir}/*.py")
list(SORT modalmorph_sources)
set(modalmorph_python_modules)
foreach (source IN LISTS modalmorph_sources)
  get_filename_component(folder "${source}" DIRECTORY)
  get_filename_component(name "${source}" NAME)
  set(package "modalmorph")
  if (folder)
    string(REPLACE "/" "." folder "${folder}")
    set(package "modalmorph.${folder}")
  endif ()
  configure_file("${modalmorph_package_dir}/${source}" "${modalmorph_stage_dir}/${package}/${name}"
    COPYONLY)
  list(APPEND modalmorph_python_modules "${package}/${name}")
endforeach ()

configure_file(ModalMorphPlugin.cmake "${modalmorph_stage_dir}/CMakeLists.txt" COPYONLY)
add_subdirectory("${modalmorph_stage_dir}" "${CMAKE_CURRENT_BINARY_DIR}/embed-build")
