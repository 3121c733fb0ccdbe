# photocharge::common — what every module may use: physical constants and unit scales
# (units.hpp), the typed errors (error.hpp). Header-only, no dependencies.
add_library(photocharge_common INTERFACE)
add_library(photocharge::common ALIAS photocharge_common)
target_include_directories(photocharge_common INTERFACE $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include> $<INSTALL_INTERFACE:include>)
set_target_properties(photocharge_common PROPERTIES EXPORT_NAME common)
set_property(GLOBAL APPEND PROPERTY PHOTOCHARGE_INSTALLED_MODULES photocharge_common)
