#pragma once
// CAP.json (photocharge.capacitance/1): the TM's capacitances from `photocharge capacitance`.
#include <map>
#include <nlohmann/json.hpp>
#include <string>

#include "photocharge/electrostatics/capacitance.hpp"
#include "photocharge/geometry/absorption_table.hpp"
#include "photocharge/geometry/analysis.hpp"

namespace photocharge::io {

inline constexpr const char* kCapacitanceFormat = "photocharge.capacitance/1";

/// What the emission model and the study take from a CAP.json.
struct SensorCapacitance {
  double C_T_F = 0, C_T_stderr_F = 0;
  std::map<std::string, double> surface_C_F;  ///< housing surface name -> C_k
  double parallel_plate_F = 0;
  std::string mesh_sha256, path;
};

/// The CAP.json document: C_T with its error, one entry per housing surface (with the pair's
/// parallel-plate estimate beside it where the surface faces the TM), the sum rule, the method's
/// parameters and the provenance.
nlohmann::json capacitance_json(const SensorModel& model, const Pairing& pairing, const electrostatics::CapacitanceResult& r,
                                const nlohmann::json& provenance);
/// Reads and validates a CAP.json; throws InputError naming the file and the JSON path.
SensorCapacitance read_capacitance(const std::string& path);
SensorCapacitance read_capacitance_json(const nlohmann::json& j, const std::string& path);
/// Refuses (InputError naming the capacitance file) couplings that are not those of `table`'s
/// sensor: every housing surface of the table named once, no other name.
void check_capacitance_surfaces(const SensorCapacitance& cap, const AbsorptionTable& table, const std::string& table_path);
/// The same numbers straight from a computed result.
SensorCapacitance sensor_capacitance(const SensorModel& model, const Pairing& pairing, const electrostatics::CapacitanceResult& r);

}  // namespace photocharge::io
