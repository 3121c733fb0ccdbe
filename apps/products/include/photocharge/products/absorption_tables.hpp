#pragma once
// Review tables of an absorption table: ABS.csv (one row per split entry, electrode role,
// surface and pair side, per source), ABS.md (the same as Markdown tables with provenance) and
// the short per-source split `trace` prints.
#include <string>

#include "photocharge/geometry/absorption_table.hpp"

namespace photocharge::products {

/// `source,table,name,body,electrode,area_mm2,gap_mm,absorbed_fraction,stderr_fraction`, tables
/// `split` (test_mass, housing, housing_paired, housing_unpaired, escaped, terminated),
/// `electrode` (housing by role), `surface`, `pair_tm`, `pair_housing`. An empty stderr: not
/// recorded (tables from before the groups existed).
std::string absorption_csv(const AbsorptionTable& t);
std::string absorption_markdown(const AbsorptionTable& t);
/// Per source: TM, housing, paired housing, unpaired housing (grooves, port walls), escaped, each
/// +- its standard error; a few lines for a terminal.
std::string absorption_split_summary(const AbsorptionTable& t);
/// "ABS.csv" and "ABS.md" beside "ABS.json" (the extension replaced; appended where there is none).
std::string sibling_path(const std::string& json_path, const std::string& extension);

}  // namespace photocharge::products
