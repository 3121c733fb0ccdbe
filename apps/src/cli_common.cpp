#include <iostream>

#include "commands.hpp"

namespace photocharge::cli {

namespace {
std::atomic<bool> g_stop{false};
}  // namespace

void warn(const std::string& what) { std::cerr << "photocharge: warning: " << what << "\n"; }
const std::atomic<bool>& stop_flag() { return g_stop; }
extern "C" void on_stop_signal(int) { g_stop.store(true); }

}  // namespace photocharge::cli
