// A per-process scratch directory for tests that write files: created on first use under /tmp
// (mkdtemp), removed with everything in it when the process exits. Test-only.
#pragma once
#include <cstdlib>
#include <filesystem>
#include <string>
#include <system_error>

namespace lfsrecon_test {

/// The scratch directory of this test executable; `tag` names it (/tmp/lfsrecon_<tag>_XXXXXX).
/// Only the first call's tag counts.
inline const std::string& scratch_dir(const std::string& tag) {
  struct Dir {
    std::string path;
    explicit Dir(const std::string& t) {
      std::string tmpl = "/tmp/lfsrecon_" + t + "_XXXXXX";
      const char* d = mkdtemp(tmpl.data());
      path = d ? std::string(d) : std::string();
    }
    ~Dir() {
      if (path.empty()) return;
      std::error_code ec;
      std::filesystem::remove_all(path, ec);
    }
  };
  static const Dir dir(tag);
  return dir.path;
}

}  // namespace lfsrecon_test
