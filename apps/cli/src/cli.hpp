#pragma once
// What every subcommand's file uses: the registration API, and the study's operations and
// process services by their short names.
#include "photocharge/cli/subcommands.hpp"
#include "photocharge/study/operations.hpp"
#include "photocharge/study/plots.hpp"
#include "photocharge/study/runtime.hpp"

namespace photocharge::cli {
using namespace photocharge::study;
}  // namespace photocharge::cli
