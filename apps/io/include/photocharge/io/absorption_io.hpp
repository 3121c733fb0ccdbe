#pragma once
// ABSORPTION.json (photocharge.absorption/1): writer and strict reader.
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "photocharge/geometry/absorption_table.hpp"

namespace photocharge::io {

inline constexpr const char* kAbsorptionFormat = "photocharge.absorption/1";

nlohmann::json absorption_json(const AbsorptionTable& table, const nlohmann::json& extra_provenance = {});
/// Reads and validates; throws InputError naming the file and the offending JSON path.
AbsorptionTable read_absorption(const std::string& path);
AbsorptionTable read_absorption_json(const nlohmann::json& j, const std::string& path);

/// Notes for the user on a traced table: a source that hits no geometry, or that lights only one
/// body (the switching principle needs the TM lit to charge and the housing lit to discharge).
std::vector<std::string> absorption_warnings(const AbsorptionTable& table);

/// Parses a JSON file; syntax errors become InputError(file:line:col).
nlohmann::json parse_json_file(const std::string& path);
/// Throws InputError(cause, ...) when a number in `j` is NaN or infinite (nlohmann would write
/// it as null): every computed output is checked before it is written. `cause` names the input
/// that produced it.
void require_finite(const nlohmann::json& j, const std::string& cause);

}  // namespace photocharge::io
