// report.html: report.md as one self-contained page (the figures embedded, the styles inline,
// the tables sortable by a click on a header) with the 3-D view of the study's absorbed UV.
#include <fstream>
#include <sstream>

#include "photocharge/study/view.hpp"
#include "study_internal.hpp"

namespace photocharge::study {

namespace {

std::string base64(const std::string& bytes) {
  static const char* k = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  std::string o;
  o.reserve((bytes.size() + 2) / 3 * 4);
  for (std::size_t i = 0; i < bytes.size(); i += 3) {
    const unsigned a = static_cast<unsigned char>(bytes[i]);
    const unsigned b = i + 1 < bytes.size() ? static_cast<unsigned char>(bytes[i + 1]) : 0;
    const unsigned c = i + 2 < bytes.size() ? static_cast<unsigned char>(bytes[i + 2]) : 0;
    const unsigned n = (a << 16) | (b << 8) | c;
    o += k[(n >> 18) & 63];
    o += k[(n >> 12) & 63];
    o += i + 1 < bytes.size() ? k[(n >> 6) & 63] : '=';
    o += i + 2 < bytes.size() ? k[n & 63] : '=';
  }
  return o;
}

/// Inline Markdown of the report: `code`, images ![alt](file) (embedded from `dir`), the rest text.
std::string inline_md(const std::string& s, const fs::path& dir) {
  std::string o;
  for (std::size_t i = 0; i < s.size();) {
    if (s[i] == '`') {
      const std::size_t j = s.find('`', i + 1);
      if (j != std::string::npos) {
        o += "<code>" + html_escape(s.substr(i + 1, j - i - 1)) + "</code>";
        i = j + 1;
        continue;
      }
    }
    if (s.compare(i, 2, "![") == 0) {
      const std::size_t close = s.find("](", i), end = close == std::string::npos ? close : s.find(')', close);
      if (end != std::string::npos) {
        const std::string alt = s.substr(i + 2, close - i - 2), file = s.substr(close + 2, end - close - 2);
        std::ifstream in(dir / file, std::ios::binary);
        std::ostringstream bytes;
        bytes << in.rdbuf();
        if (in && !bytes.str().empty())
          o += "<img alt=\"" + html_escape(alt) + "\" src=\"data:image/png;base64," + base64(bytes.str()) + "\">";
        else
          o += "<em>(figure " + html_escape(file) + " not drawn)</em>";
        i = end + 1;
        continue;
      }
    }
    o += html_escape(std::string(1, s[i]));
    ++i;
  }
  return o;
}

std::vector<std::string> cells(const std::string& row) {
  std::vector<std::string> out;
  std::string cur;
  bool code = false;
  for (std::size_t i = 1; i < row.size(); ++i) {  // the row starts with '|'
    const char c = row[i];
    if (c == '`') code = !code;
    if (c == '|' && !code) {
      out.push_back(cur);
      cur.clear();
    } else {
      cur += c;
    }
  }
  for (auto& c : out) {
    const auto a = c.find_first_not_of(' '), b = c.find_last_not_of(' ');
    c = a == std::string::npos ? "" : c.substr(a, b - a + 1);
  }
  return out;
}

const char* kSortScript = R"JS(
document.querySelectorAll("table.sortable").forEach((table) => {
  table.querySelectorAll("th").forEach((th, col) => {
    th.title = "click to sort";
    th.addEventListener("click", () => {
      const body = table.tBodies[0], rows = Array.from(body.rows);
      const up = th.dataset.order !== "up";
      table.querySelectorAll("th").forEach((h) => delete h.dataset.order);
      th.dataset.order = up ? "up" : "down";
      const key = (r) => {
        const t = r.cells[col] ? r.cells[col].textContent.trim() : "";
        const n = parseFloat(t.replace("−", "-"));
        return isNaN(n) ? t : n;
      };
      rows.sort((a, b) => {
        const x = key(a), y = key(b);
        const c = typeof x === "number" && typeof y === "number" ? x - y : String(x).localeCompare(String(y));
        return up ? c : -c;
      });
      rows.forEach((r) => body.appendChild(r));
    });
  });
});
)JS";

}  // namespace

std::string report_html(const std::string& markdown, const fs::path& dir, const json* view, const std::string& title) {
  std::ostringstream o;
  o << "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<title>" << html_escape(title) << "</title>\n<style>\n"
       "body{font:14px/1.45 sans-serif;margin:1em auto;max-width:1100px;padding:0 1.5em;color:#111}\n"
       "table{border-collapse:collapse;margin:.6em 0;font-size:13px}th,td{border:1px solid #ccc;padding:2px 7px;text-align:left}\n"
       "th{background:#f0f0f0;cursor:pointer}th[data-order=up]::after{content:' ▲'}th[data-order=down]::after{content:' ▼'}\n"
       "img{max-width:100%}code{background:#f4f4f4;padding:0 3px}h2{border-bottom:1px solid #ddd;margin-top:1.6em}\n"
       "</style>\n</head>\n<body>\n";
  std::istringstream in(markdown);
  std::vector<std::string> lines;
  for (std::string l; std::getline(in, l);) lines.push_back(l);
  bool view_done = false;
  for (std::size_t i = 0; i < lines.size();) {
    const std::string& l = lines[i];
    if (l.empty()) {
      ++i;
      continue;
    }
    if (l[0] == '#') {
      std::size_t h = 0;
      while (h < l.size() && l[h] == '#') ++h;
      const std::string text = l.substr(std::min(l.size(), h + 1));
      // The 3-D view goes before the first section after the absorption one.
      if (h == 2 && view && !view_done && text.rfind("Absorption", 0) != 0 && i > 0) {
        o << "<h2>Where the light is absorbed, in 3-D</h2>\n<p>Absorbed power per face area per watt each source emits, from this "
             "study's trace; choose the layer, drag to rotate, right-drag to pan, wheel to zoom, hover for the surface.</p>\n"
          << view_fragment(*view);
        view_done = true;
      }
      o << "<h" << h << ">" << inline_md(text, dir) << "</h" << h << ">\n";
      ++i;
    } else if (l[0] == '|') {
      std::vector<std::string> rows;
      while (i < lines.size() && !lines[i].empty() && lines[i][0] == '|') rows.push_back(lines[i++]);
      o << "<table class=\"sortable\">\n<thead><tr>";
      for (const auto& c : cells(rows[0])) o << "<th>" << inline_md(c, dir) << "</th>";
      o << "</tr></thead>\n<tbody>\n";
      for (std::size_t r = 2; r < rows.size(); ++r) {
        o << "<tr>";
        for (const auto& c : cells(rows[r])) o << "<td>" << inline_md(c, dir) << "</td>";
        o << "</tr>\n";
      }
      o << "</tbody></table>\n";
    } else if (l.rfind("- ", 0) == 0) {
      o << "<ul>\n";
      while (i < lines.size() && lines[i].rfind("- ", 0) == 0) o << "<li>" << inline_md(lines[i++].substr(2), dir) << "</li>\n";
      o << "</ul>\n";
    } else {
      std::string para;
      while (i < lines.size() && !lines[i].empty() && lines[i][0] != '#' && lines[i][0] != '|' && lines[i].rfind("- ", 0) != 0)
        para += (para.empty() ? "" : " ") + lines[i++];
      o << "<p>" << inline_md(para, dir) << "</p>\n";
    }
  }
  if (view && !view_done) o << "<h2>Where the light is absorbed, in 3-D</h2>\n" << view_fragment(*view);
  o << "<script>" << kSortScript << "</script>\n</body>\n</html>\n";
  return o.str();
}

}  // namespace photocharge::study
