# Injected by scripts/setup.sh with -DCMAKE_PROJECT_INCLUDE=... when msg_defs is built
# against ROS 2 wheels from PyPI (never on a full ROS install, whose CMakeLists stays pristine).
#
# The wheels' exported CMake targets name include directories of the machine that built
# them (/opt/python/cp311-cp311/...). CMake refuses imported targets with non-existent
# include paths, so at the end of configuration every imported target's
# INTERFACE_INCLUDE_DIRECTORIES is rewritten: missing Python include dirs are replaced by
# this interpreter's, missing numpy include dirs by the environment's numpy, other missing
# paths are dropped.
cmake_minimum_required(VERSION 3.21)

function(_kuka_cell_fix_imported_includes)
  find_package(Python3 REQUIRED COMPONENTS Interpreter Development.Module NumPy)
  get_property(_targets DIRECTORY "${CMAKE_SOURCE_DIR}" PROPERTY IMPORTED_TARGETS)
  set(_fixed 0)
  foreach(_t IN LISTS _targets)
    get_target_property(_dirs ${_t} INTERFACE_INCLUDE_DIRECTORIES)
    if(NOT _dirs)
      continue()
    endif()
    set(_new "")
    set(_changed FALSE)
    foreach(_d IN LISTS _dirs)
      if(_d MATCHES "^\\$<" OR EXISTS "${_d}")
        list(APPEND _new "${_d}")
      elseif(_d MATCHES "numpy/(_core|core)/include$")
        list(APPEND _new "${Python3_NumPy_INCLUDE_DIRS}")
        set(_changed TRUE)
      elseif(_d MATCHES "include/python3")
        list(APPEND _new "${Python3_INCLUDE_DIRS}")
        set(_changed TRUE)
      else()
        set(_changed TRUE)
      endif()
    endforeach()
    if(_changed)
      list(REMOVE_DUPLICATES _new)
      set_target_properties(${_t} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_new}")
      math(EXPR _fixed "${_fixed} + 1")
    endif()
  endforeach()
  message(STATUS "kuka_cell pip fixups: rewrote include dirs of ${_fixed} imported targets")
endfunction()

cmake_language(DEFER DIRECTORY "${CMAKE_SOURCE_DIR}" CALL _kuka_cell_fix_imported_includes)
