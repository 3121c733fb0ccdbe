#pragma once
// What every subcommand's file uses: the registration API, and the operations, their products
// and the process services by their short names.
#include "photocharge/cli/subcommands.hpp"
#include "photocharge/operations/operations.hpp"
#include "photocharge/products/plots.hpp"
#include "photocharge/services/runtime.hpp"

#include "photocharge/io/absorption_io.hpp"
#include "photocharge/io/sensor_io.hpp"

namespace photocharge::cli {
using namespace photocharge::operations;
using namespace photocharge::products;
using namespace photocharge::services;

/// An ABSORPTION.json and the SENSOR.toml it was traced from, checked to share one mesh: what
/// `map` and `view` rerun.
struct TracedInputs {
  AbsorptionTable table;
  nlohmann::json abs_json;
  io::LoadedSensor sensor;
  Pairing pairing;
};
TracedInputs read_traced_inputs(const std::string& absorption, const std::string& sensor);
}  // namespace photocharge::cli
