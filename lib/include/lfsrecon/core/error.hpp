// The library's one exception type. Library functions never print and never exit: they either
// return a value (possibly with diagnostics) or throw lfsrecon::Error with a category and a message
// that names the problem (file, line or element, what was expected).
#pragma once
#include <stdexcept>
#include <string>

namespace lfsrecon {

enum class ErrorCode {
  invalid_argument,  ///< API misuse: bad stride, null pointer with n > 0, bad option value
  parse,             ///< a malformed input file (message names file, line/element, expectation)
  io,                ///< the file system refused: cannot open, read, write or rename
  resource,          ///< the input would exceed a memory or size limit
  cancelled,         ///< the caller's progress callback asked to stop
};

/// Thrown by library functions documented as throwing. what() is one line, suitable for
/// "lfsrecon: error: <what()>".
class Error : public std::runtime_error {
 public:
  Error(ErrorCode code, const std::string& message) : std::runtime_error(message), code_(code) {}
  [[nodiscard]] ErrorCode code() const noexcept { return code_; }

 private:
  ErrorCode code_;
};

}  // namespace lfsrecon
