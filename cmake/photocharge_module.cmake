# photocharge_module(<name> SOURCES ... [PUBLIC_LINKS ...] [PRIVATE_LINKS ...])
# One library target per module, exported as photocharge::<name>, headers in
# <module>/include/photocharge/<module>/.
function(photocharge_module name)
  cmake_parse_arguments(ARG "" "DIR" "SOURCES;PUBLIC_LINKS;PRIVATE_LINKS" ${ARGN})
  if(NOT ARG_DIR)
    set(ARG_DIR ${CMAKE_CURRENT_SOURCE_DIR})
  endif()
  add_library(photocharge_${name} STATIC ${ARG_SOURCES})
  add_library(photocharge::${name} ALIAS photocharge_${name})
  set_target_properties(photocharge_${name} PROPERTIES EXPORT_NAME ${name})
  set_property(GLOBAL APPEND PROPERTY PHOTOCHARGE_INSTALLED_MODULES photocharge_${name})
  target_include_directories(photocharge_${name} PUBLIC
    $<BUILD_INTERFACE:${ARG_DIR}/include>
    $<INSTALL_INTERFACE:include>)
  target_compile_options(photocharge_${name} PRIVATE -Wall -Wextra -Wpedantic)
  target_link_libraries(photocharge_${name} PUBLIC ${ARG_PUBLIC_LINKS} PRIVATE ${ARG_PRIVATE_LINKS})
endfunction()
