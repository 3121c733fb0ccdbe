#pragma once
// Text that goes into the study's Markdown and HTML pages as data, never as markup: the one place
// where a user's string (a path, a surface or file name, a warning) is escaped for report.md and
// report.html, and where a page's payloads are encoded.
#include <string>

namespace photocharge::products {

/// Text for HTML: <, >, & and " as entities (the view page's and report.html's).
std::string html_escape(const std::string& text);

/// Bytes as base64 (RFC 4648, padded): a data URI's or an embedded payload's.
std::string base64(const std::string& bytes);

/// Text for a page to carry compressed: zlib-deflated (RFC 1950, the browser's
/// DecompressionStream("deflate")) and base64; a <script type="application/octet-stream"> island
/// of it needs no escaping (base64 has no markup characters). Throws std::runtime_error when zlib
/// fails.
std::string deflated_base64(const std::string& text);

/// A user's string as Markdown text: every ASCII punctuation character that Markdown (or the
/// report's renderer) may read as markup backslash-escaped, control characters (line breaks
/// among them) as spaces. Rendered, it reads as the string itself.
std::string md_text(const std::string& text);

/// A user's string as a Markdown code span: fenced by one backtick more than the longest run of
/// backticks inside it (padded with a space where it starts or ends with one), control
/// characters as spaces.
std::string md_code(const std::string& text);

/// A value with its standard error, to the error's second significant digit: "0.53580 ± 0.00050",
/// "31.98 ± 0.086"; small values in powers of ten, "(8.73 ± 0.07)e-05"; without a positive
/// finite error the value alone (6 significant digits).
std::string pm(double v, double e);

}  // namespace photocharge::products
