#pragma once
// Typed errors thrown by the photocharge libraries. Only apps/ prints or exits.
#include <stdexcept>
#include <string>

namespace photocharge {

/// Bad user input: a file, a key, a value. Carries a source position when one exists
/// (line/column 0 = unknown). Apps turn it into "photocharge: error: file:line:col: what", exit 2.
class InputError : public std::runtime_error {
 public:
  InputError(std::string file, int line, int column, const std::string& what)
      : std::runtime_error(what), file_(std::move(file)), line_(line), column_(column) {}
  explicit InputError(const std::string& what) : InputError("", 0, 0, what) {}
  const std::string& file() const { return file_; }
  int line() const { return line_; }
  int column() const { return column_; }
  /// "file:line:col: what" with the parts that are known.
  std::string located() const {
    std::string s;
    if (!file_.empty()) {
      s.append(file_);
      if (line_ > 0) {
        s.append(":").append(std::to_string(line_));
        s.append(":").append(std::to_string(column_));
      }
      s.append(": ");
    }
    s.append(what());
    return s;
  }

 private:
  std::string file_;
  int line_;
  int column_;
};

/// A run that was asked to stop (SIGINT/SIGTERM) before completing.
class Interrupted : public std::runtime_error {
 public:
  Interrupted() : std::runtime_error("interrupted") {}
};

}  // namespace photocharge
