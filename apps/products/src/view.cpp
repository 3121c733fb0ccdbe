// The self-contained 3-D view of a sensor's absorbed UV (photocharge view, report.html).
#include "photocharge/products/view.hpp"

#include <cmath>
#include <cstdio>
#include <sstream>
#include <stdexcept>

#include "photocharge/common/units.hpp"
#include "photocharge/products/web_assets.hpp"

namespace photocharge::products {

namespace {
/// A number with `digits` significant digits (the page's size, not its precision, is at stake).
double rounded(double v, int digits) {
  if (v == 0 || !std::isfinite(v)) return v;
  char b[40];
  std::snprintf(b, sizeof b, "%.*g", digits, v);
  return std::strtod(b, nullptr);
}
}  // namespace

nlohmann::json view_data(const SensorModel& m, const raytrace::TraceResult& r) {
  const std::size_t nt = m.triangles.size(), ns = r.triangle_absorbed.size();
  if (ns == 0 || ns != r.table.sources.size()) throw std::runtime_error("the 3-D view needs the trace's per-triangle tallies");
  nlohmann::json d;
  std::vector<double> v;
  v.reserve(3 * m.vertices_m.size());
  for (const auto& p : m.vertices_m)
    for (int a = 0; a < 3; ++a) v.push_back(rounded(p[a] / units::mm, 7));
  std::vector<int> tri, face_surface;
  tri.reserve(3 * nt);
  for (std::size_t t = 0; t < nt; ++t) {
    for (int k = 0; k < 3; ++k) tri.push_back(m.triangles[t][static_cast<std::size_t>(k)]);
    face_surface.push_back(m.triangle_surface[t]);
  }
  nlohmann::json surfaces = nlohmann::json::array();
  for (const auto& s : m.surfaces) surfaces.push_back(s.name);
  nlohmann::json layers = nlohmann::json::array();
  std::vector<double> total(nt, 0.0);
  for (std::size_t s = 0; s < ns; ++s) {
    std::vector<double> dens(nt);
    for (std::size_t t = 0; t < nt; ++t) {
      const double area = m.triangle_area_m2(t);
      const double x = area > 0 ? r.triangle_absorbed[s][t] / area : 0.0;
      if (!std::isfinite(x)) throw std::runtime_error("the 3-D view: a face density is not finite");
      dens[t] = rounded(x, 4);
      total[t] += x;
    }
    layers.push_back({{"name", r.table.sources[s].name}, {"density", dens}});
  }
  for (auto& x : total) x = rounded(x, 4);
  layers.push_back({{"name", "total (every source at 1 W)"}, {"density", total}});
  d["vertices_mm"] = v;
  d["triangles"] = tri;
  d["face_surface"] = face_surface;
  d["surfaces"] = surfaces;
  d["layers"] = layers;
  d["unit"] = "W/m² per W emitted";
  d["decades"] = 4;
  return d;
}

namespace {
/// The page carries three.js, the view's data and its code deflated (a third of their size): the
/// browser inflates them (DecompressionStream, no network) and runs three.js, then the view.
constexpr const char* kLoader = R"JS((async () => {
  const inflate = async (id) => {
    const text = atob(document.getElementById(id).textContent.trim());
    const bytes = new Uint8Array(text.length);
    for (let i = 0; i < text.length; ++i) bytes[i] = text.charCodeAt(i);
    const stream = new Blob([bytes]).stream().pipeThrough(new DecompressionStream("deflate"));
    return await new Response(stream).text();
  };
  const run = (code) => {
    const s = document.createElement("script");
    s.textContent = code;
    document.body.appendChild(s);
  };
  run(await inflate("photocharge-three"));
  window.photochargeViewData = JSON.parse(await inflate("photocharge-view-data"));
  run(await inflate("photocharge-view-code"));
})();)JS";
}  // namespace

std::string view_fragment(const nlohmann::json& data) {
  std::ostringstream o;
  o << "<style>\n"
       "#photocharge-view-box{position:relative;border:1px solid #ccc;max-width:1000px}\n"
       "#photocharge-view{width:100%;height:560px;cursor:grab}\n"
       "#photocharge-controls{display:flex;flex-wrap:wrap;gap:.4em 1em;align-items:center;padding:4px 8px;font:13px sans-serif;background:#f6f6f6}\n"
       "#photocharge-bar-caption{font-size:12px;max-width:22em}\n"
       "#photocharge-tip{position:fixed;display:none;pointer-events:none;background:#222;color:#fff;font:12px sans-serif;"
       "padding:2px 6px;border-radius:3px;z-index:10}\n"
       "</style>\n"
       "<div id=\"photocharge-view-box\">\n<div id=\"photocharge-controls\"><label>layer <select id=\"photocharge-layer\"></select></label>"
       "<canvas id=\"photocharge-bar\" width=\"420\" height=\"34\"></canvas><span id=\"photocharge-bar-caption\"></span>"
       "<span>drag: rotate · right-drag or shift: pan · wheel: zoom</span></div>\n"
       "<div id=\"photocharge-view\"></div>\n</div>\n<div id=\"photocharge-tip\"></div>\n"
       "<script type=\"application/octet-stream\" id=\"photocharge-three\">"
    << deflated_base64("/* three.js r" + std::string(web::three_version) + ", MIT licence, from npm (web/package-lock.json) */\n" + std::string(web::three_min_js))
    << "</script>\n"
    << "<script type=\"application/octet-stream\" id=\"photocharge-view-data\">" << deflated_base64(data.dump()) << "</script>\n"
    << "<script type=\"application/octet-stream\" id=\"photocharge-view-code\">" << deflated_base64(web::view_js) << "</script>\n"
    << "<script>\n" << kLoader << "\n</script>\n";
  return o.str();
}

std::string view_page(const nlohmann::json& data, const std::string& title, const std::string& provenance_line) {
  std::ostringstream o;
  o << "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<title>" << html_escape(title) << "</title>\n"
    << "<style>body{font:14px sans-serif;margin:1em 2em;color:#111}</style>\n</head>\n<body>\n<h1>" << html_escape(title) << "</h1>\n<p>"
    << html_escape(provenance_line) << "</p>\n"
    << view_fragment(data) << "</body>\n</html>\n";
  return o.str();
}

}  // namespace photocharge::products
