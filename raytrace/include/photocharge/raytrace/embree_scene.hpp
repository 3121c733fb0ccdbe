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

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace photocharge::raytrace
