#pragma once
// RAII wrapper over an Embree 3 device and a ROBUST triangle scene. The only header that
// describes Embree; only embree_scene.cpp includes embree3/rtcore.h.
#include <Eigen/Core>
#include <array>
#include <memory>
#include <vector>

namespace photocharge::raytrace {

class EmbreeScene {
 public:
  EmbreeScene(const std::vector<Eigen::Vector3d>& vertices_m, const std::vector<std::array<int, 3>>& triangles);
  ~EmbreeScene();
  EmbreeScene(const EmbreeScene&) = delete;
  EmbreeScene& operator=(const EmbreeScene&) = delete;

  struct Hit {
    int triangle = -1;
    double t = 0;     ///< distance along the (unit) direction, m
    double u = 0, v = 0;  ///< barycentrics of vertices 1 and 2
  };
  /// Closest hit along origin + t dir, t in [0, inf). Every ray field is set (mask 0xFFFFFFFF,
  /// tnear 0, flags 0). Thread-safe.
  bool intersect(const Eigen::Vector3d& origin, const Eigen::Vector3d& dir, Hit& hit) const;

  struct Nearest {
    int triangle = -1;         ///< -1: no triangle within max_distance_m
    double distance_m = 0;     ///< exact (double precision) distance to that triangle
    Eigen::Vector3d point_m;   ///< the closest point on it
  };
  /// The triangle nearest to p (rtcPointQuery over the BVH, which culls in single precision
  /// with a widened radius; the distances themselves are computed in double from the
  /// original vertices). Thread-safe.
  Nearest nearest(const Eigen::Vector3d& p, double max_distance_m) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace photocharge::raytrace
