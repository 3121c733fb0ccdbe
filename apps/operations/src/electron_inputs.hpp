#pragma once
// The inputs of `photocharge electrons` (private to apps/operations): the request's checks, its
// table, emission settings, field and sensor read and checked together, the emission sites of a
// source from its trace, the vertices' field the flights read, and the small formatters of the
// outputs. electrons.cpp flies them (operations::trace_electrons).
#include <Eigen/Core>
#include <chrono>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "photocharge/io/field_io.hpp"
#include "photocharge/io/sensor_io.hpp"
#include "photocharge/operations/electrons.hpp"
#include "photocharge/operations/operations.hpp"
#include "photocharge/photoelectrons/ensemble.hpp"
#include "photocharge/raytrace/tracer.hpp"

namespace photocharge::operations::electron_inputs {

namespace pe = photoelectrons;
using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point t);
std::string fmt(const char* f, double v);
/// The electrode roles in the fates' column order.
extern const char* const kRoles[5];

/// The emission sites of a source from its trace's absorptions (see electron_inputs.cpp).
std::vector<pe::EmissionSite> source_sites(const SensorModel& m, const std::vector<raytrace::AbsorptionEvent>& events, const AbsorptionTable& t,
                                           const Source& src, const emission::EmissionConfig& c, const Pairing& pairing,
                                           std::vector<emission::EscapeSpec>& specs, const std::vector<double>* scale_to, double& unsampled);
/// Crossings of zero by linear interpolation on the grid.
nlohmann::json zero_crossings(const std::vector<double>& v, const std::vector<double>& r);
/// The sampled trajectories as VTK PolyData (trajectories.vtp).
std::string vtp(const std::vector<std::vector<Eigen::Vector3d>>& paths, const std::vector<int>& fate, const std::vector<int>& from,
                const std::vector<double>& energy);
/// The request's own ranges, before any file is read.
void check_request(const ElectronsRequest& rq);
/// Whether the request flies this mode ("<source> +" or "<source> -"; all when it names none).
bool wanted(const ElectronsRequest& rq, const std::string& mode);

/// What the flights of a request read: its table, emission settings, field and sensor (checked to
/// belong together), the planar model beside them with the field's capacitances, and the TM's
/// potential per volt on each conductor.
struct ElectronInputs {
  AbsorptionTable table;
  nlohmann::json abs_json;
  emission::EmissionConfig config;  ///< as read, without traced rates or a field of its own
  long long electrons = 0, site_photons_asked = 0;
  unsigned long long seed = 0;
  io::LoadedField field;
  std::string sensor_path, field_sha;
  io::LoadedSensor sensor;
  Pairing pairing;
  EmissionSetup planar;
  std::vector<double> kappa;
};

ElectronInputs read_inputs(const ElectronsRequest& rq);

/// The trace the sites come from: the caller's own trace of the table when it recorded the photons
/// the sites need, else the table's trace rerun with its absorptions recorded (only the sources
/// of the modes asked for).
struct SiteTrace {
  raytrace::TraceResult rerun;
  const raytrace::TraceResult* given = nullptr;
  bool prefix = false;  ///< the sites from a prefix of each source's photons
  const raytrace::TraceResult& result() const { return given ? *given : rerun; }
};

SiteTrace site_trace(const ElectronsRequest& rq, const ElectronInputs& in);

/// Flights read the P1 interpolant of the vertex potentials: the vertices' space, its walk mesh
/// and face locator, and each conductor's basis on the vertices. Built in place (its parts refer
/// to its space).
struct VertexField {
  std::vector<int> vertex_node;
  const electrostatics::FieldSpace space;
  const photoelectrons::FlightMesh mesh;
  const pe::FaceLocator locator;
  std::vector<Eigen::VectorXd> basis;
  explicit VertexField(const io::LoadedField& f)
      : space(electrostatics::vertex_space(f.space, vertex_node)), mesh(space), locator(space) {
    const Eigen::Index nv = static_cast<Eigen::Index>(vertex_node.size());
    for (const auto& b : f.basis) {
      Eigen::VectorXd x(nv);
      for (Eigen::Index i = 0; i < nv; ++i) x[i] = b[vertex_node[static_cast<std::size_t>(i)]];
      basis.push_back(std::move(x));
    }
  }
  VertexField(const VertexField&) = delete;
  VertexField& operator=(const VertexField&) = delete;
  Eigen::Index size() const { return static_cast<Eigen::Index>(vertex_node.size()); }
};

}  // namespace photocharge::operations::electron_inputs
