// The only translation unit that includes Embree.
#include "photocharge/raytrace/embree_scene.hpp"

#include <embree3/rtcore.h>

#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

#include "photocharge/geometry/triangle.hpp"

namespace photocharge::raytrace {


struct EmbreeScene::Impl {
  std::vector<Eigen::Vector3d> vertices;
  std::vector<std::array<int, 3>> triangles;
  RTCDevice device = nullptr;
  RTCScene scene = nullptr;
  ~Impl() {
    if (scene) rtcReleaseScene(scene);
    if (device) rtcReleaseDevice(device);
  }
};

EmbreeScene::EmbreeScene(const std::vector<Eigen::Vector3d>& v, const std::vector<std::array<int, 3>>& t)
    : impl_(std::make_unique<Impl>()) {
  impl_->vertices = v;
  impl_->triangles = t;
  // No start_threads / set_affinity: Embree joins the caller's TBB arena (a one-thread limit with
  // start_threads=1 deadlocks).
  impl_->device = rtcNewDevice(nullptr);
  if (!impl_->device) throw std::runtime_error("Embree: cannot create a device");
  impl_->scene = rtcNewScene(impl_->device);
  rtcSetSceneFlags(impl_->scene, RTC_SCENE_FLAG_ROBUST);
  rtcSetSceneBuildQuality(impl_->scene, RTC_BUILD_QUALITY_HIGH);
  RTCGeometry geom = rtcNewGeometry(impl_->device, RTC_GEOMETRY_TYPE_TRIANGLE);
  auto* vb = static_cast<float*>(
      rtcSetNewGeometryBuffer(geom, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3, 3 * sizeof(float), v.size()));
  for (std::size_t i = 0; i < v.size(); ++i)
    for (int c = 0; c < 3; ++c) vb[3 * i + c] = static_cast<float>(v[i][c]);
  auto* ib = static_cast<unsigned*>(
      rtcSetNewGeometryBuffer(geom, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3, 3 * sizeof(unsigned), t.size()));
  for (std::size_t i = 0; i < t.size(); ++i)
    for (int c = 0; c < 3; ++c) ib[3 * i + c] = static_cast<unsigned>(t[i][c]);
  rtcSetGeometryMask(geom, 0xFFFFFFFFu);
  rtcCommitGeometry(geom);
  rtcAttachGeometry(impl_->scene, geom);
  rtcReleaseGeometry(geom);
  rtcCommitScene(impl_->scene);
  if (rtcGetDeviceError(impl_->device) != RTC_ERROR_NONE) throw std::runtime_error("Embree: scene build failed");
}

EmbreeScene::~EmbreeScene() = default;

bool EmbreeScene::intersect(const Eigen::Vector3d& o, const Eigen::Vector3d& d, Hit& hit) const {
  RTCIntersectContext ctx;
  rtcInitIntersectContext(&ctx);
  RTCRayHit rh;
  rh.ray.org_x = static_cast<float>(o.x());
  rh.ray.org_y = static_cast<float>(o.y());
  rh.ray.org_z = static_cast<float>(o.z());
  rh.ray.dir_x = static_cast<float>(d.x());
  rh.ray.dir_y = static_cast<float>(d.y());
  rh.ray.dir_z = static_cast<float>(d.z());
  rh.ray.tnear = 0.0f;
  rh.ray.tfar = std::numeric_limits<float>::infinity();
  rh.ray.time = 0.0f;
  rh.ray.mask = 0xFFFFFFFFu;
  rh.ray.id = 0;
  rh.ray.flags = 0;
  rh.hit.geomID = RTC_INVALID_GEOMETRY_ID;
  rh.hit.primID = RTC_INVALID_GEOMETRY_ID;
  rh.hit.instID[0] = RTC_INVALID_GEOMETRY_ID;
  rtcIntersect1(impl_->scene, &ctx, &rh);
  if (rh.hit.geomID == RTC_INVALID_GEOMETRY_ID) return false;
  hit.triangle = static_cast<int>(rh.hit.primID);
  hit.t = rh.ray.tfar;
  hit.u = rh.hit.u;
  hit.v = rh.hit.v;
  return true;
}

namespace {
struct NearestQuery {
  const std::vector<Eigen::Vector3d>* vertices;
  const std::vector<std::array<int, 3>>* triangles;
  Eigen::Vector3d p;
  EmbreeScene::Nearest best;
};

/// Embree calls this for every triangle whose (float) bounds meet the query sphere: the exact
/// distance in double; the sphere shrinks to it (widened by a relative 1e-6 and 1 nm so that the
/// float bounds never cull a triangle that is nearer in double precision).
bool nearest_callback(RTCPointQueryFunctionArguments* args) {
  auto* q = static_cast<NearestQuery*>(args->userPtr);
  const auto& tri = (*q->triangles)[args->primID];
  const auto& V = *q->vertices;
  const Eigen::Vector3d x = closest_on_triangle(q->p, V[tri[0]], V[tri[1]], V[tri[2]]);
  const double d = (x - q->p).norm();
  if (q->best.triangle >= 0 && !(d < q->best.distance_m)) return false;
  q->best.triangle = static_cast<int>(args->primID);
  q->best.distance_m = d;
  q->best.point_m = x;
  args->query->radius = static_cast<float>(d * (1 + 1e-6) + 1e-9);
  return true;
}
}  // namespace

EmbreeScene::Nearest EmbreeScene::nearest(const Eigen::Vector3d& p, double max_distance_m) const {
  NearestQuery q{&impl_->vertices, &impl_->triangles, p, {}};
  RTCPointQuery query;
  query.x = static_cast<float>(p.x());
  query.y = static_cast<float>(p.y());
  query.z = static_cast<float>(p.z());
  query.radius = std::isfinite(max_distance_m) ? static_cast<float>(max_distance_m * (1 + 1e-6) + 1e-9)
                                               : std::numeric_limits<float>::infinity();
  query.time = 0.0f;
  RTCPointQueryContext ctx;
  rtcInitPointQueryContext(&ctx);
  rtcPointQuery(impl_->scene, &query, &ctx, nearest_callback, &q);
  if (q.best.triangle >= 0 && q.best.distance_m > max_distance_m) q.best.triangle = -1;
  return q.best;
}

}  // namespace photocharge::raytrace
