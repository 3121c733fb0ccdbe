// report.html: report.md as one self-contained page (the figures embedded, the styles inline,
// the tables sortable by a click on a header) with the 3-D view of the study's absorbed UV.
#include <fstream>
#include <sstream>

#include "photocharge/common/names.hpp"
#include "photocharge/products/markup.hpp"
#include "photocharge/products/view.hpp"
#include "study_internal.hpp"

namespace photocharge::study {

namespace {

/// The end of the code span that opens at `i` (a run of n backticks closed by the next run of
/// exactly n), or npos when it is not closed; `n` gets the run's length.
std::size_t code_span_end(const std::string& s, std::size_t i, std::size_t& n) {
  n = 0;
  while (i + n < s.size() && s[i + n] == '`') ++n;
  for (std::size_t j = i + n; j < s.size();) {
    if (s[j] != '`') {
      ++j;
      continue;
    }
    std::size_t m = 0;
    while (j + m < s.size() && s[j + m] == '`') ++m;
    if (m == n) return j;
    j += m;
  }
  return std::string::npos;
}

/// A figure's bytes: a regular file (not a link) of at most kMaxFigureBytes, else "".
std::string read_figure(const fs::path& file) {
  std::error_code ec;
  const auto st = fs::symlink_status(file, ec);
  if (ec || !fs::is_regular_file(st)) return {};
  const auto size = fs::file_size(file, ec);
  if (ec || size == 0 || size > kMaxFigureBytes) return {};
  std::ifstream in(file, std::ios::binary);
  std::string bytes(static_cast<std::size_t>(size), '\0');
  if (!in.read(bytes.data(), static_cast<std::streamsize>(size))) return {};
  return bytes;
}

bool is_ascii_punct(char c) { return (c >= 0x21 && c <= 0x2f) || (c >= 0x3a && c <= 0x40) || (c >= 0x5b && c <= 0x60) || (c >= 0x7b && c <= 0x7e); }

/// Inline Markdown of the report: backslash escapes, `code` spans (of any fence), images
/// ![alt](figures/NAME) when NAME is one of the study's own figures (embedded from its file; any
/// other target is shown as text), the rest text.
std::string inline_md(const std::string& s, const ReportFigures& figures) {
  std::string o;
  for (std::size_t i = 0; i < s.size();) {
    if (s[i] == '\\' && i + 1 < s.size() && is_ascii_punct(s[i + 1])) {
      o += html_escape(std::string(1, s[i + 1]));
      i += 2;
      continue;
    }
    if (s[i] == '`') {
      std::size_t n = 0;
      const std::size_t j = code_span_end(s, i, n);
      if (j != std::string::npos) {
        std::string code = s.substr(i + n, j - i - n);
        if (code.size() >= 2 && code.front() == ' ' && code.back() == ' ' && code.find_first_not_of(' ') != std::string::npos) code = code.substr(1, code.size() - 2);
        o += "<code>" + html_escape(code) + "</code>";
        i = j + n;
        continue;
      }
      o += std::string(n, '`');
      i += n;
      continue;
    }
    if (s.compare(i, 2, "![") == 0) {
      const std::size_t close = s.find("](", i), end = close == std::string::npos ? close : s.find(')', close);
      if (end != std::string::npos) {
        const std::string alt = s.substr(i + 2, close - i - 2), target = s.substr(close + 2, end - close - 2);
        const auto it = figures.find(target);
        std::string bytes;
        if (it != figures.end()) bytes = read_figure(it->second);
        if (!bytes.empty())
          o += "<img alt=\"" + html_escape(alt) + "\" src=\"data:image/png;base64," + products::base64(bytes) + "\">";
        else
          o += "<em>(figure " + html_escape(target) + " not drawn)</em>";
        i = end + 1;
        continue;
      }
    }
    o += html_escape(std::string(1, s[i]));
    ++i;
  }
  return o;
}

/// A table row's cells: split at '|' outside code spans and not escaped.
std::vector<std::string> cells(const std::string& row) {
  std::vector<std::string> out;
  std::string cur;
  for (std::size_t i = 1; i < row.size();) {  // the row starts with '|'
    const char c = row[i];
    if (c == '\\' && i + 1 < row.size()) {
      cur += row.substr(i, 2);
      i += 2;
    } else if (c == '`') {
      std::size_t n = 0;
      const std::size_t j = code_span_end(row, i, n);
      const std::size_t to = j == std::string::npos ? i + n : j + n;
      cur += row.substr(i, to - i);
      i = to;
    } else if (c == '|') {
      out.push_back(cur);
      cur.clear();
      ++i;
    } else {
      cur += c;
      ++i;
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

ReportFigures report_figures(const fs::path& figures_dir) {
  ReportFigures out;
  std::error_code ec;
  if (!fs::is_directory(fs::symlink_status(figures_dir, ec))) return out;
  for (const auto& e : fs::directory_iterator(figures_dir, ec)) {
    const std::string name = e.path().filename().string();
    const bool png = name.size() > 4 && name.compare(name.size() - 4, 4, ".png") == 0 &&
                     has_plain_characters(name, ".");
    if (png && fs::is_regular_file(e.symlink_status(ec))) out["figures/" + name] = e.path();
  }
  return out;
}

std::string report_html(const std::string& markdown, const ReportFigures& figures, const json* view, const std::string& title) {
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
      o << "<h" << h << ">" << inline_md(text, figures) << "</h" << h << ">\n";
      ++i;
    } else if (l[0] == '|') {
      std::vector<std::string> rows;
      while (i < lines.size() && !lines[i].empty() && lines[i][0] == '|') rows.push_back(lines[i++]);
      o << "<table class=\"sortable\">\n<thead><tr>";
      for (const auto& c : cells(rows[0])) o << "<th>" << inline_md(c, figures) << "</th>";
      o << "</tr></thead>\n<tbody>\n";
      for (std::size_t r = 2; r < rows.size(); ++r) {
        o << "<tr>";
        for (const auto& c : cells(rows[r])) o << "<td>" << inline_md(c, figures) << "</td>";
        o << "</tr>\n";
      }
      o << "</tbody></table>\n";
    } else if (l.rfind("- ", 0) == 0) {
      o << "<ul>\n";
      while (i < lines.size() && lines[i].rfind("- ", 0) == 0) o << "<li>" << inline_md(lines[i++].substr(2), figures) << "</li>\n";
      o << "</ul>\n";
    } else {
      std::string para;
      while (i < lines.size() && !lines[i].empty() && lines[i][0] != '#' && lines[i][0] != '|' && lines[i].rfind("- ", 0) != 0)
        para += (para.empty() ? "" : " ") + lines[i++];
      o << "<p>" << inline_md(para, figures) << "</p>\n";
    }
  }
  if (view && !view_done) o << "<h2>Where the light is absorbed, in 3-D</h2>\n" << view_fragment(*view);
  o << "<script>" << kSortScript << "</script>\n</body>\n</html>\n";
  return o.str();
}

}  // namespace photocharge::study
