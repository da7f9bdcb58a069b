cmake_minimum_required(VERSION 3.16.3...3.19.7 FATAL_ERROR)

project(ModalMorph)

#-----------------------------------------------------------------------------
# Extension meta-information
set(EXTENSION_HOMEPAGE "") # the project has no public page yet; fill in when it is published
set(EXTENSION_CATEGORY "Shape Analysis")
set(EXTENSION_CONTRIBUTORS "ModalMorph developers")
set(EXTENSION_DESCRIPTION "Physics-based morphing of two models (contours or surfaces) by finite-element modal matching and Lagrange's equation, written as a browsable sequence of transitional shapes.")
set(EXTENSION_ICONURL "")
set(EXTENSION_SCREENSHOTURLS "")
set(EXTENSION_DEPENDS "NA") # Sequences is part of Slicer core
set(EXTENSION_BUILD_SUBDIRECTORY inner-build)

#-----------------------------------------------------------------------------
# Extension dependencies
find_package(Slicer REQUIRED)
include(${Slicer_USE_FILE})

#-----------------------------------------------------------------------------
# Extension modules
add_subdirectory(ModalMorph)

#-----------------------------------------------------------------------------
include(${Slicer_EXTENSION_GENERATE_CONFIG})
include(${Slicer_EXTENSION_CPACK})
