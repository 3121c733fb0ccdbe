#include "photocharge/apps/absorption_map.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <sstream>

#include "photocharge/common/units.hpp"

namespace photocharge::io {

namespace {
/// Viridis through 9 control points (perceptually uniform), t in [0, 1].
std::array<int, 3> viridis(double t) {
  static const double c[9][3] = {{68, 1, 84},    {71, 44, 122},  {59, 81, 139},  {44, 113, 142}, {33, 144, 141},
                                 {39, 173, 129}, {92, 200, 99},  {170, 220, 50}, {253, 231, 37}};
  t = std::clamp(t, 0.0, 1.0) * 8;
  const int i = std::min(7, static_cast<int>(t));
  const double f = t - i;
  return {static_cast<int>(std::lround(c[i][0] + f * (c[i + 1][0] - c[i][0]))), static_cast<int>(std::lround(c[i][1] + f * (c[i + 1][1] - c[i][1]))),
          static_cast<int>(std::lround(c[i][2] + f * (c[i + 1][2] - c[i][2])))};
}

}  // namespace

std::string absorption_map_ply(const SensorModel& m, const raytrace::TraceResult& r) {
  const std::size_t nt = m.triangles.size(), nsrc = r.triangle_absorbed.size();
  std::vector<double> total(nt, 0), area(nt);
  for (std::size_t t = 0; t < nt; ++t) {
    area[t] = m.triangle_area_m2(t);
    for (std::size_t s = 0; s < nsrc; ++s) total[t] += r.triangle_absorbed[s][t];
  }
  // Vertex colour: log10 of the area-weighted power density of the adjacent faces, 4 decades.
  std::vector<double> vnum(m.vertices_m.size(), 0), vden(m.vertices_m.size(), 0);
  double dmax = 0;
  for (std::size_t t = 0; t < nt; ++t) {
    const double d = area[t] > 0 ? total[t] / area[t] : 0;
    dmax = std::max(dmax, d);
    for (int v : m.triangles[t]) {
      vnum[v] += total[t];
      vden[v] += area[t];
    }
  }
  std::ostringstream o;
  o << "ply\nformat ascii 1.0\ncomment photocharge absorption map: coordinates in mm; face densities in W/m^2 per W emitted\n"
    << "comment vertex colour: viridis of log10(density / max) over 4 decades\n"
    << "element vertex " << m.vertices_m.size() << "\nproperty float x\nproperty float y\nproperty float z\n"
    << "property uchar red\nproperty uchar green\nproperty uchar blue\n"
    << "element face " << nt << "\nproperty list uchar int vertex_indices\nproperty int surface\n"
    << "property float density_total_W_per_m2_per_W\n";
  for (const auto& s : r.table.sources) o << "property float density_" << s.name << "_W_per_m2_per_W\n";
  o << "end_header\n";
  o.precision(7);
  for (std::size_t v = 0; v < m.vertices_m.size(); ++v) {
    const double d = vden[v] > 0 ? vnum[v] / vden[v] : 0;
    const double t = (d > 0 && dmax > 0) ? 1.0 + std::log10(d / dmax) / 4.0 : 0.0;
    const auto c = viridis(t);
    const auto& p = m.vertices_m[v];
    o << p.x() / units::mm << " " << p.y() / units::mm << " " << p.z() / units::mm << " " << c[0] << " " << c[1] << " " << c[2] << "\n";
  }
  for (std::size_t t = 0; t < nt; ++t) {
    const auto& tri = m.triangles[t];
    o << "3 " << tri[0] << " " << tri[1] << " " << tri[2] << " " << m.triangle_surface[t] << " " << (area[t] > 0 ? total[t] / area[t] : 0);
    for (std::size_t s = 0; s < nsrc; ++s) o << " " << (area[t] > 0 ? r.triangle_absorbed[s][t] / area[t] : 0);
    o << "\n";
  }
  return o.str();
}


}  // namespace photocharge::io
