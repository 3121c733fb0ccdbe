#pragma once
// Absorption maps. The PLY: the sensor mesh with per-face absorbed power densities (W/m^2 per W
// emitted, per source and summed), per-face viridis colours and each face's surface name. The
// illumination map: the housing walls and the TM faces unfolded into the plane (a cube net for a
// box-like sensor, one panel per surface otherwise), absorbed power tallied on a fine grid of
// cells in each panel's plane (not per triangle), with electrode outlines, names and each
// source's first-hit spot.
#include <Eigen/Core>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "photocharge/geometry/sensor_model.hpp"
#include "photocharge/raytrace/tracer.hpp"

namespace photocharge::products {

std::string absorption_map_ply(const SensorModel& model, const raytrace::TraceResult& result);

/// One flat panel of the unfolded map: a wall or TM face of a box-like sensor (cube net), or one
/// surface. A point p of its triangles sits at layout (u, v) = (ou + p.U, ov + p.V) on its sheet.
struct MapPanel {
  std::string name;   ///< "-z wall", "TM +x face", or the surface's name
  std::string sheet;  ///< "housing" | "test_mass" | "surfaces"
  Eigen::Vector3d U = Eigen::Vector3d::UnitX(), V = Eigen::Vector3d::UnitY();
  double ou_m = 0, ov_m = 0;
  double u0_m = 0, v0_m = 0;  ///< the cell grid's corner on the sheet
  int nu = 0, nv = 0;
  std::size_t first_cell = 0;
};

/// The map's panels and cells; as raytrace::HitCells it tells the tracer the cell of each hit.
class MapLayout : public raytrace::HitCells {
 public:
  /// Box-like (>= 80 % of the housing's and of the TM's area axis-aligned): two cube nets;
  /// otherwise one panel per surface in its mean plane. cell_m: the cells' side.
  MapLayout(const SensorModel& model, double cell_m);
  std::size_t cell_count() const override { return cells_; }
  long cell(std::size_t triangle, const Eigen::Vector3d& p) const override;
  /// The layout coordinates of p on triangle's panel.
  Eigen::Vector2d layout_uv(std::size_t triangle, const Eigen::Vector3d& p) const;
  const std::vector<MapPanel>& panels() const { return panels_; }
  int panel_of(std::size_t triangle) const { return tri_panel_[triangle]; }
  double cell_m() const { return cell_m_; }
  bool box_like() const { return box_; }

 private:
  std::vector<MapPanel> panels_;
  std::vector<int> tri_panel_;
  double cell_m_;
  std::size_t cells_ = 0;
  bool box_ = false;
};

/// map.json (photocharge.map/1): panels, surface outlines and labels, first-hit spots, totals and
/// provenance; `density` (sources + 1 rows: each source, then their sum) and `stderr` hold W/m^2
/// per W emitted per cell, written as .npy beside it by the caller.
struct MapData {
  nlohmann::json meta;
  std::vector<std::vector<double>> density, stderr_;
};
MapData illumination_map(const SensorModel& model, const MapLayout& layout, const raytrace::TraceResult& result);

/// A float64 array (rows x cols) in NumPy's .npy format (version 1.0, little endian, C order).
std::string npy_bytes(const std::vector<std::vector<double>>& rows);

}  // namespace photocharge::products
