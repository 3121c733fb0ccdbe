#pragma once
// Parametric generator of an LPF-like gravitational reference sensor: a cubic test mass in a
// box-shaped electrode housing whose walls carry rectangular electrodes with V-shaped isolation
// grooves, square UV ports and the UV sources behind them. Defaults: ../shared/reference/physics-data.md.
#include <array>
#include <string>
#include <vector>

#include "photocharge/geometry/sensor_model.hpp"

namespace photocharge {

/// Faces of the housing, by outward axis direction of the TM face they oppose.
enum class Face { x_pos, x_neg, y_pos, y_neg, z_pos, z_neg };
std::string_view to_string(Face f);  ///< "+x", "-x", ...
std::optional<Face> face_from_string(std::string_view s);

/// A rectangle on a housing wall in the wall's (u, v) coordinates: +-x walls (y, z),
/// +-y walls (x, z), +-z walls (x, y), metres, centred on the TM.
struct WallRect {
  Face face = Face::x_pos;
  double center_u_m = 0, center_v_m = 0;
  double size_u_m = 0, size_v_m = 0;
};

struct GrsElectrode {
  std::string name;
  Electrode role = Electrode::sensing;
  WallRect rect;
};

struct GrsPort {
  std::string name;
  WallRect rect;
};

struct GrsSource {
  std::string name;
  std::string port;            ///< the port it shines through
  double azimuth_deg = 0;      ///< in the wall plane, from the wall's u axis towards v
  double elevation_deg = 15;   ///< above the wall plane, into the cavity
  double standoff_m = 1e-6;    ///< behind the wall plane
  Profile profile = Profile::cone;
  double half_angle_deg = 5.0;
  double center_nm = 250.0;
  double fwhm_nm = 11.0;
};

/// Where the electrodes and ports of a GrsConfig are. absolute: in metres of wall coordinates,
/// as given. walls: given for a reference housing (the reference TM size and gaps) and scaled,
/// per axis, with the housing's inner size (TM size + 2 gaps), so that they keep their places
/// relative to the TM and the walls when the TM size or a gap changes (groove width and depth
/// stay as given).
enum class LayoutFollow { absolute, walls };

struct GrsConfig {
  double tm_size_m = 46e-3;
  double gap_x_m = 4.0e-3, gap_y_m = 2.9e-3, gap_z_m = 3.5e-3;
  double max_edge_m = 4e-3;      ///< mesh resolution
  double groove_width_m = 0.2e-3;
  double groove_depth_m = 0.6e-3;
  std::vector<GrsElectrode> electrodes;
  std::vector<GrsPort> ports;
  std::vector<GrsSource> sources;
  Material gold;
  LayoutFollow layout = LayoutFollow::absolute;
  double layout_reference_tm_size_m = 46e-3;
  std::array<double, 3> layout_reference_gap_m{4.0e-3, 2.9e-3, 3.5e-3};
};

/// The electrodes and ports at their places in this housing (LayoutFollow::walls scaled, else as
/// given); layout set to absolute.
GrsConfig resolved_layout(const GrsConfig& config);

/// The default LPF-like sensor (YZ-injection layout, 18 electrodes, two ports near -z corners).
GrsConfig default_grs_config();

/// Builds the sensor model. Throws InputError on non-positive sizes, electrodes that overlap
/// each other (grooves included) or leave their wall, ports that overlap electrodes, unknown ports.
SensorModel build_grs(const GrsConfig& config);

}  // namespace photocharge
