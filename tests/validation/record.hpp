#pragma once
// The validation tables of the documentation site come from here: each check of a validation test
// against an independent value is a row (the case, the expected value and its source, the value
// this run measured, the tolerance), appended to PHOTOCHARGE_VALIDATION_DIR/<Suite>.<Test>.jsonl;
// scripts/validation_page.py turns the rows of a test run into docs' validation page.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>

namespace photocharge::test {

inline std::string json_string(const std::string& s) {
  std::string out = "\"";
  for (char c : s) {
    if (c == '"' || c == '\\') {
      out += '\\';
      out += c;
    } else if (static_cast<unsigned char>(c) < 0x20) {
      char buf[8];
      std::snprintf(buf, sizeof buf, "\\u%04x", c);
      out += buf;
    } else {
      out += c;
    }
  }
  return out + "\"";
}

inline std::string json_number(double x) {
  if (!std::isfinite(x)) return "null";
  char buf[40];
  std::snprintf(buf, sizeof buf, "%.17g", x);
  return buf;
}

/// kind: "abs" (|measured - expected| <= tolerance), "rel" (|measured / expected - 1| <= tolerance),
/// "max" (measured <= expected), "min" (measured >= expected).
inline bool record_validation(const std::string& what, double measured, double expected, double tolerance,
                              const std::string& kind, const std::string& source) {
  bool passed = false;
  if (kind == "abs") passed = std::abs(measured - expected) <= tolerance;
  if (kind == "rel") passed = std::abs(measured / expected - 1) <= tolerance;
  if (kind == "max") passed = measured <= expected;
  if (kind == "min") passed = measured >= expected;
  const char* dir = std::getenv("PHOTOCHARGE_VALIDATION_DIR");
  const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
  if (dir != nullptr && *dir != '\0' && info != nullptr) {
    const std::string test = std::string(info->test_suite_name()) + "." + info->name();
    std::filesystem::create_directories(dir);
    // The first row of a test process starts its file afresh (ctest runs one test per process).
    static std::string started;
    const auto mode = started == test ? std::ios::app : std::ios::trunc;
    started = test;
    std::ofstream out(std::filesystem::path(dir) / (test + ".jsonl"), mode);
    out << "{\"test\": " << json_string(test) << ", \"case\": " << json_string(what)
        << ", \"measured\": " << json_number(measured) << ", \"expected\": " << json_number(expected)
        << ", \"tolerance\": " << json_number(tolerance) << ", \"kind\": " << json_string(kind)
        << ", \"source\": " << json_string(source) << ", \"passed\": " << (passed ? "true" : "false") << "}\n";
  }
  return passed;
}

}  // namespace photocharge::test

// A validation check that is also a row of the site's validation tables.
#define VALIDATE_NEAR(what, measured, expected, tolerance, source)                                              \
  do {                                                                                                          \
    const double pc_m_ = (measured), pc_e_ = (expected), pc_t_ = (tolerance);                                   \
    EXPECT_TRUE(::photocharge::test::record_validation((what), pc_m_, pc_e_, pc_t_, "abs", (source)))           \
        << (what) << ": measured " << pc_m_ << ", expected " << pc_e_ << " +- " << pc_t_;                       \
  } while (0)
#define VALIDATE_REL(what, measured, expected, tolerance, source)                                               \
  do {                                                                                                          \
    const double pc_m_ = (measured), pc_e_ = (expected), pc_t_ = (tolerance);                                   \
    EXPECT_TRUE(::photocharge::test::record_validation((what), pc_m_, pc_e_, pc_t_, "rel", (source)))           \
        << (what) << ": measured " << pc_m_ << ", expected " << pc_e_ << " within " << pc_t_ << " relative";   \
  } while (0)
#define VALIDATE_AT_MOST(what, measured, bound, source)                                                         \
  do {                                                                                                          \
    const double pc_m_ = (measured), pc_b_ = (bound);                                                           \
    EXPECT_TRUE(::photocharge::test::record_validation((what), pc_m_, pc_b_, 0.0, "max", (source)))             \
        << (what) << ": measured " << pc_m_ << ", at most " << pc_b_;                                           \
  } while (0)
#define VALIDATE_AT_LEAST(what, measured, bound, source)                                                        \
  do {                                                                                                          \
    const double pc_m_ = (measured), pc_b_ = (bound);                                                           \
    EXPECT_TRUE(::photocharge::test::record_validation((what), pc_m_, pc_b_, 0.0, "min", (source)))             \
        << (what) << ": measured " << pc_m_ << ", at least " << pc_b_;                                          \
  } while (0)

namespace photocharge::test {
/// A number as a case name shows it (%g).
inline std::string g(double x) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%g", x);
  return buf;
}
}  // namespace photocharge::test
