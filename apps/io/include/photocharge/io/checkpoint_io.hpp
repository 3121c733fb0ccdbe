#pragma once
// Trace checkpoints (photocharge.trace-checkpoint/1): `trace --checkpoint` writes them, `--resume`
// reads them back. What the fingerprint holds must match the resumed trace; the rest is checked
// against it by raytrace::validate_checkpoint.
#include <nlohmann/json.hpp>
#include <string>

#include "photocharge/raytrace/tracer.hpp"

namespace photocharge::io {

/// What must match for a resume to continue the same trace.
nlohmann::json checkpoint_fingerprint(const std::string& mesh_sha256, const raytrace::TraceOptions& options, std::size_t sources);
std::string checkpoint_json(const raytrace::TraceCheckpoint& checkpoint, const nlohmann::json& fingerprint);
/// Reads a checkpoint; InputError(path, ...) when it is malformed or its fingerprint differs.
raytrace::TraceCheckpoint read_checkpoint(const std::string& path, const nlohmann::json& fingerprint);

}  // namespace photocharge::io
