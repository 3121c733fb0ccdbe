#pragma once
// The absorption map: the sensor mesh as ASCII PLY with per-face absorbed power densities
// (W/m^2 per W emitted, per source and summed) and viridis vertex colours (log scale, 4 decades).
#include <string>

#include "photocharge/geometry/sensor_model.hpp"
#include "photocharge/raytrace/tracer.hpp"

namespace photocharge::io {

std::string absorption_map_ply(const SensorModel& model, const raytrace::TraceResult& result);

}  // namespace photocharge::io
