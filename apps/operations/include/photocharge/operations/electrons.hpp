#pragma once
// `photocharge electrons` and the field transport of the photoemission plant: the trace of an
// ABSORPTION.json rerun with every absorption recorded, emission sites weighted by the configured
// yields, photoelectrons launched once per source (common random numbers for every electrode
// setting) and flown through a FIELD.json's basis, per mode (source, bias sign) and V_TM of a grid:
// the net TM charging rate with its batch-means error, the fates of the electrons and the planar
// model's rate beside them.
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "photocharge/emission/model.hpp"
#include "photocharge/photoelectrons/ensemble.hpp"
#include "photocharge/raytrace/tracer.hpp"

namespace photocharge::operations {

struct ElectronsRequest {
  std::string absorption, field, config;
  std::string sensor;                            ///< "" : FIELD.json's provenance.sensor
  std::optional<long long> electrons;            ///< per source; absent: [electrons] electrons
  std::optional<unsigned long long> seed;        ///< absent: [electrons] seed
  std::optional<long long> site_photons;         ///< the sites from each source's first N photons (0: all); absent: [electrons] site_photons
  std::vector<double> vtm_V;                     ///< the grid (sorted, at least 2 points)
  int threads = 0;
  int trajectories = 200;                        ///< drawn into trajectories.vtp (0: none)
  /// Only these modes ("<source> +" or "<source> -"); empty: every source at both bias signs.
  std::vector<std::string> modes;
  /// The table's own trace, run by the caller with record_absorptions (the study): used instead
  /// of a rerun when it recorded the photons the sites need. The caller answers for it being the
  /// trace of `absorption`'s table.
  const raytrace::TraceResult* trace = nullptr;
};

/// One mode: a source lit with the bias electrodes at +-bias_V.
struct ElectronMode {
  int source = 0;
  int bias_sign = 1;
  std::string name;  ///< "<source> +" or "<source> -"
  double bias_V = 0;
};

struct ElectronsResult {
  std::vector<double> vtm_V;
  std::vector<ElectronMode> modes;
  std::vector<std::vector<double>> rate_e_per_s, stderr_e_per_s, planar_e_per_s;  ///< [mode][V_TM]
  /// |rate(h) - rate(2h)|: the same electrons through the field's coarse resolution ([mode][V_TM];
  /// zeros when FIELD.json names none).
  std::vector<std::vector<double>> discretisation_e_per_s;
  nlohmann::json summary;                  ///< electrons.json (photocharge.electrons/1)
  std::string rates_csv, fates_csv, fates_md, trajectories_vtp;
};

/// Throws InputError for bad input (files that disagree on the mesh, ranges), Interrupted.
ElectronsResult trace_electrons(const ElectronsRequest& request);

/// Writes electrons.json, rates.csv, fates.csv, fates.md, trajectories.vtp and, with `figure`,
/// rates.png (when python3 with matplotlib is there) into dir together (an OutputSet).
void write_electrons(const std::string& dir, const ElectronsResult& result, bool figure = true);

}  // namespace photocharge::operations
