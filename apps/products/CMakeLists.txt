# photocharge::products — what is made from an absorption table and a sensor: the illumination
# maps, the review tables (CSV, Markdown), the systematics reruns, the 3-D view's page, the figures
# (plots.py run beside its data) and the markup helpers (numbers with their errors, escaping).
find_package(ZLIB REQUIRED)
photocharge_module(products
  SOURCES src/absorption_map.cpp src/absorption_tables.cpp src/systematics.cpp src/view.cpp src/plots.cpp src/markup.cpp
  PUBLIC_LINKS photocharge::services photocharge::io photocharge::raytrace
  PRIVATE_LINKS ZLIB::ZLIB)
