# The Python module: photocharge/_core (pybind11) beside the pure-Python package, laid out in
# ${CMAKE_BINARY_DIR}/python so that PYTHONPATH=build/<preset>/python finds `import photocharge`.
set(PHOTOCHARGE_PYTHON_DIR ${CMAKE_BINARY_DIR}/python/photocharge)
# NO_EXTRAS: no LTO (minutes of serial link-time work for no measurable gain in a binding layer).
pybind11_add_module(photocharge_python MODULE NO_EXTRAS src/module.cpp src/convert.cpp src/sensor.cpp src/emission.cpp src/field.cpp)
set_target_properties(photocharge_python PROPERTIES OUTPUT_NAME _core LIBRARY_OUTPUT_DIRECTORY ${PHOTOCHARGE_PYTHON_DIR})
target_compile_options(photocharge_python PRIVATE -Wall -Wextra)
target_link_libraries(photocharge_python PRIVATE photocharge::study)

# The pure-Python files, copied at build time (edits show up on the next build).
set(PHOTOCHARGE_PY_SOURCES __init__.py py.typed)
set(copied "")
foreach(f ${PHOTOCHARGE_PY_SOURCES})
  add_custom_command(OUTPUT ${PHOTOCHARGE_PYTHON_DIR}/${f}
                     COMMAND ${CMAKE_COMMAND} -E copy ${CMAKE_CURRENT_SOURCE_DIR}/photocharge/${f} ${PHOTOCHARGE_PYTHON_DIR}/${f}
                     DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/photocharge/${f})
  list(APPEND copied ${PHOTOCHARGE_PYTHON_DIR}/${f})
endforeach()
add_custom_target(photocharge_python_files ALL DEPENDS ${copied})
add_dependencies(photocharge_python photocharge_python_files)

if(NOT PHOTOCHARGE_PYTHON_INSTALL_DIR)
  set(PHOTOCHARGE_PYTHON_INSTALL_DIR ${CMAKE_INSTALL_LIBDIR}/python${Python3_VERSION_MAJOR}.${Python3_VERSION_MINOR}/site-packages)
endif()
set(PHOTOCHARGE_PYTHON_INSTALL_DIR ${PHOTOCHARGE_PYTHON_INSTALL_DIR} PARENT_SCOPE)
install(TARGETS photocharge_python LIBRARY DESTINATION ${PHOTOCHARGE_PYTHON_INSTALL_DIR}/photocharge)
foreach(f ${PHOTOCHARGE_PY_SOURCES})
  install(FILES photocharge/${f} DESTINATION ${PHOTOCHARGE_PYTHON_INSTALL_DIR}/photocharge)
endforeach()
