// Runs the lfsrecon binary from a test through the shell and captures its exit status, stdout
// and stderr (files in the test's scratch directory). Needs LFSRECON_CLI_PATH (tests/CMakeLists.txt).
// Test-only.
#pragma once
#include <sys/wait.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

namespace lfsrecon_test {

struct RunResult {
  int status = -1;  ///< exit status, or 128 + signal
  std::string out, err;
};

inline std::string slurp(const std::filesystem::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

inline void write_text(const std::string& p, const std::string& text) {
  std::ofstream f(p, std::ios::binary);
  f << text;
}

/// Runs `'LFSRECON_CLI_PATH' args` (arguments are the caller's, quoted where needed) with stdin
/// from /dev/null; `shell_prefix` runs first in the same shell (e.g. a ulimit).
inline RunResult run_cli(const std::filesystem::path& scratch, const std::string& args, const std::string& shell_prefix = "") {
  const std::filesystem::path out = scratch / "stdout.txt", err = scratch / "stderr.txt";
  const std::string cmd = shell_prefix + "'" + LFSRECON_CLI_PATH + "' " + args + " >'" + out.string() + "' 2>'" +
                          err.string() + "' </dev/null";
  const int raw = std::system(cmd.c_str());
  RunResult r;
  r.status = WIFEXITED(raw) ? WEXITSTATUS(raw) : 128 + (WIFSIGNALED(raw) ? WTERMSIG(raw) : 0);
  r.out = slurp(out);
  r.err = slurp(err);
  return r;
}

}  // namespace lfsrecon_test
