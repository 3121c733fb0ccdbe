# apps/: the rooms above the physics modules, each its own library (docs/DESIGN.md, "Modules"):
#   io/         photocharge::io         photocharge's files: read, validate, write (and the built-in data)
#   services/   photocharge::services   stop requests, warnings, threads, child programs, MPI
#   products/   photocharge::products   maps, review tables, systematics, the view, figures, markup
#   operations/ photocharge::operations one call per operation, shared by every front end
#   study/      photocharge::study      the end-to-end study: config, pipeline, sweeps, report
#   cli/   photocharge::cli   the command line (the binary is cli/src/main.cpp on top)
#   plots/                    plots.py, the figures (built into the binary; run by the study)
set(PHOTOCHARGE_GENERATED ${CMAKE_CURRENT_BINARY_DIR}/generated)
configure_file(io/include/photocharge/io/version.hpp.in ${PHOTOCHARGE_GENERATED}/photocharge/io/version.hpp @ONLY)

# Built-in data compiled into the binary (no run-time file dependency): gold's optical constants,
# the default study's configuration files and the plotting script.
include(cmake_embed.cmake)
set(PHOTOCHARGE_EMBEDDED "")
photocharge_embed(PHOTOCHARGE_EMBEDDED gold_jc1972_csv ${PROJECT_SOURCE_DIR}/data/gold-JC1972.csv)
photocharge_embed(PHOTOCHARGE_EMBEDDED emission_paper_toml ${PROJECT_SOURCE_DIR}/examples/emission-paper.toml)
foreach(s normal variation disturbance normal-noisy variation-noisy disturbance-noisy mrac mrac-noisy)
  string(REPLACE "-" "_" id ${s})
  photocharge_embed(PHOTOCHARGE_EMBEDDED paper_${id}_toml ${PROJECT_SOURCE_DIR}/examples/paper/${s}.toml)
endforeach()
foreach(s normal variation disturbance normal-noisy variation-noisy disturbance-noisy disturbance-saturated)
  string(REPLACE "-" "_" id ${s})
  photocharge_embed(PHOTOCHARGE_EMBEDDED photoemission_${id}_toml ${PROJECT_SOURCE_DIR}/examples/photoemission/${s}.toml)
endforeach()
photocharge_embed(PHOTOCHARGE_EMBEDDED plots_py ${PROJECT_SOURCE_DIR}/apps/plots/plots.py)
configure_file(io/src/builtin_data.hpp.in ${PHOTOCHARGE_GENERATED}/photocharge/io/builtin_data.hpp @ONLY)

# The self-contained HTML views (photocharge view, report.html): three.js from npm, pinned by
# web/package-lock.json and fetched by scripts/setup (npm ci), and the viewer; in their own header,
# included by the one source that writes the pages.
set(PHOTOCHARGE_THREE_JS ${PROJECT_SOURCE_DIR}/web/node_modules/three/build/three.min.js)
if(NOT EXISTS ${PHOTOCHARGE_THREE_JS})
  message(FATAL_ERROR "three.js is missing (${PHOTOCHARGE_THREE_JS}): run scripts/setup, or `npm ci` in web/")
endif()
set(PHOTOCHARGE_WEB "")
photocharge_embed(PHOTOCHARGE_WEB three_min_js ${PHOTOCHARGE_THREE_JS})
photocharge_embed(PHOTOCHARGE_WEB view_js ${PROJECT_SOURCE_DIR}/web/view.js)
file(READ ${PROJECT_SOURCE_DIR}/web/package-lock.json PHOTOCHARGE_WEB_LOCK)
string(REGEX MATCH "\"node_modules/three\": {[^}]*\"version\": \"([0-9.]+)\"" _three ${PHOTOCHARGE_WEB_LOCK})
set(PHOTOCHARGE_THREE_VERSION ${CMAKE_MATCH_1})
configure_file(products/src/web_assets.hpp.in ${PHOTOCHARGE_GENERATED}/photocharge/products/web_assets.hpp @ONLY)

add_subdirectory(io)
add_subdirectory(services)
add_subdirectory(products)
add_subdirectory(operations)
add_subdirectory(study)
add_subdirectory(cli)
