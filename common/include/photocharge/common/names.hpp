#pragma once
// The rule for names a user or a mesh gives that end up in CSV columns, Markdown and HTML tables,
// PLY comments and file names: short, printable, and free of every character those formats treat
// specially (comma, quotes, '|', '<', '>', '&', '#', newlines).
#include <cstddef>
#include <string>
#include <string_view>

namespace photocharge {

inline constexpr std::size_t kMaxNameLength = 64;

/// Every character a letter, a digit, '_', '-', '+' or one of `extra` (any length).
inline bool has_plain_characters(std::string_view text, std::string_view extra = {}) {
  for (const char c : text) {
    const bool alnum = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9');
    if (!alnum && c != '_' && c != '-' && c != '+' && extra.find(c) == std::string_view::npos) return false;
  }
  return true;
}

/// 1..kMaxNameLength characters, each a letter, a digit, '_', '-', '+' or one of `extra`.
inline bool is_plain_name(std::string_view name, std::string_view extra = {}) {
  return !name.empty() && name.size() <= kMaxNameLength && has_plain_characters(name, extra);
}

/// A mesh part's name as a surface name: a plain name that may also hold '.' and inner spaces
/// (CAD exports name parts "Body 1.001").
inline bool is_surface_name(std::string_view name) {
  return is_plain_name(name, ". ") && name.front() != ' ' && name.back() != ' ';
}

/// Text from a file shown in a one-line message: control characters as '?', cut at 80 characters.
inline std::string printable(std::string_view text) {
  std::string out;
  for (const char c : text.substr(0, 80)) out += (static_cast<unsigned char>(c) < 0x20 || c == 0x7f) ? '?' : c;
  if (text.size() > 80) out += "...";
  return out;
}

}  // namespace photocharge
