#pragma once
// The interactive 3-D view of where a sensor absorbs the UV: one self-contained HTML page (three.js
// and the viewer inlined, the data embedded: no network, no other file), or its fragment for a
// page of its own (report.html).
#include <nlohmann/json.hpp>
#include <string>

#include "photocharge/geometry/sensor_model.hpp"
#include "photocharge/raytrace/tracer.hpp"
#include "photocharge/products/markup.hpp"

namespace photocharge::products {

/// The view's data: the mesh (mm), each face's surface, and per layer (each source, then the
/// total) the absorbed power density per face in W/m² per W emitted (the trace's per-triangle
/// tallies over the face's area, as in ABSORPTION's map.ply). Throws std::runtime_error when the
/// trace has no per-triangle tallies; every number is checked finite.
nlohmann::json view_data(const SensorModel& model, const raytrace::TraceResult& trace);

/// The fragment: its styles, the canvas host, the layer selector, the colour bar, three.js, the
/// data and the viewer script.
std::string view_fragment(const nlohmann::json& data);

/// A whole page: `title`, a line of provenance, the fragment.
std::string view_page(const nlohmann::json& data, const std::string& title, const std::string& provenance_line);

}  // namespace photocharge::products
