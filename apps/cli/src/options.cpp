// Validators of the options several subcommands share.
#include <string>

#include "photocharge/cli/subcommands.hpp"

namespace photocharge::cli {

CLI::Validator seed_validator() {
  return CLI::Validator(
      [](std::string& v) {
        const bool digits = !v.empty() && v.size() <= 19 && v.find_first_not_of("0123456789") == std::string::npos;
        return digits ? std::string() : std::string("must be a whole number in 0..9223372036854775807, not '" + v + "'");
      },
      "UINT");
}

}  // namespace photocharge::cli
