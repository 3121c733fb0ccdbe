// The escaping of users' strings for the study's Markdown and HTML pages, and numbers with their
// errors (markup.hpp).
#include "photocharge/products/markup.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <stdexcept>

#include <zlib.h>

namespace photocharge::products {

namespace {
/// Control characters (< 0x20 and DEL) as spaces: a string stays on its line.
std::string one_line(const std::string& s) {
  std::string o = s;
  for (char& c : o)
    if (static_cast<unsigned char>(c) < 0x20 || c == 0x7f) c = ' ';
  return o;
}
}  // namespace

std::string html_escape(const std::string& s) {
  std::string o;
  o.reserve(s.size());
  for (char c : s) {
    if (c == '<') o += "&lt;";
    else if (c == '>') o += "&gt;";
    else if (c == '&') o += "&amp;";
    else if (c == '"') o += "&quot;";
    else o += c;
  }
  return o;
}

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

std::string deflated_base64(const std::string& text) {
  uLongf size = compressBound(static_cast<uLong>(text.size()));
  std::string out(size, '\0');
  if (compress2(reinterpret_cast<Bytef*>(out.data()), &size, reinterpret_cast<const Bytef*>(text.data()), static_cast<uLong>(text.size()), 9) != Z_OK)
    throw std::runtime_error("zlib could not compress a page's payload");
  out.resize(size);
  return base64(out);
}

std::string md_text(const std::string& s) {
  static const char* kMarkup = "\\`*_[]<>!|~&";
  std::string o;
  o.reserve(s.size() + 8);
  for (char c : one_line(s)) {
    if (c != '\0' && std::strchr(kMarkup, c)) o += '\\';
    o += c;
  }
  return o;
}

std::string md_code(const std::string& s) {
  const std::string t = one_line(s);
  std::size_t longest = 0;
  for (std::size_t i = 0; i < t.size();) {
    std::size_t j = i;
    while (j < t.size() && t[j] == '`') ++j;
    longest = std::max(longest, j - i);
    i = j == i ? i + 1 : j;
  }
  const std::string fence(longest + 1, '`');
  const bool pad = !t.empty() && (t.front() == '`' || t.back() == '`');
  return fence + (pad ? " " : "") + t + (pad ? " " : "") + fence;
}

/// "0.53580 ± 0.00050": the value to the error's second significant digit; small fractions
/// in powers of ten, "(8.73 ± 0.07)e-05".
std::string pm(double v, double e) {
  char b[96];
  if (!std::isfinite(e) || e <= 0) {
    std::snprintf(b, sizeof b, v != 0 && std::abs(v) < 1e-3 ? "%.4e" : "%.6g", v);
    return b;
  }
  if (std::abs(v) < 1e-3) {
    const int ex = static_cast<int>(std::floor(std::log10(std::max(std::abs(v), e))));
    const double sc = std::pow(10.0, -ex);
    const int dec = std::clamp(1 - static_cast<int>(std::floor(std::log10(e * sc))), 0, 6);
    std::snprintf(b, sizeof b, "(%.*f ± %.*f)e%03d", dec, v * sc, dec, e * sc, ex);
    return b;
  }
  const int place = static_cast<int>(std::floor(std::log10(e))) - 1;  // the error's second significant digit
  if (place >= 0) {
    // Whole numbers rounded at that digit: 538049.7 +- 3414.9 is "538000 ± 3400".
    const double unit = std::pow(10.0, place);
    std::snprintf(b, sizeof b, "%.0f ± %.0f", std::round(v / unit) * unit + 0.0, std::round(e / unit) * unit);  // + 0.0: no "-0"
    return b;
  }
  const int dec = std::min(-place, 9);
  const double shown = std::abs(v) < 0.5 * std::pow(10.0, -dec) ? 0.0 : v;  // no "-0.00"
  std::snprintf(b, sizeof b, "%.*f ± %.*f", dec, shown, dec, e);
  return b;
}

}  // namespace photocharge::products
