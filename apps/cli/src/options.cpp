// Validators of the options several subcommands share.
#include <charconv>
#include <limits>
#include <string>

#include "photocharge/cli/subcommands.hpp"

namespace photocharge::cli {

CLI::Validator whole_number(long long min, long long max) {
  return CLI::Validator(
      [min, max](std::string& v) {
        long long x = 0;
        const char* end = v.data() + v.size();
        const auto [p, ec] = std::from_chars(v.data(), end, x);
        const bool ok = !v.empty() && v[0] != '+' && ec == std::errc() && p == end && x >= min && x <= max;
        return ok ? std::string() : "must be a whole number in " + std::to_string(min) + ".." + std::to_string(max) + ", not '" + v + "'";
      },
      "INT");
}

CLI::Validator seed_validator() { return whole_number(0, std::numeric_limits<long long>::max()); }

}  // namespace photocharge::cli
