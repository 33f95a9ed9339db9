// lfsrecon: command-line front end. One binary, one subcommand per pipeline job.
// Exit status: 0 success; 1 bad usage or bad input, with one line "lfsrecon: error: ..." on stderr.
#include <csignal>
#include <exception>
#include <iostream>

#include "cli_common.hpp"
#include "lfsrecon/core/version.hpp"

int main(int argc, char** argv) {
  using namespace lfsrecon::cli;
  // A file-size limit (RLIMIT_FSIZE) would otherwise kill us mid-write with SIGXFSZ; ignored, the
  // write fails with EFBIG and the atomic writer removes its temporary, like on a full disk.
  std::signal(SIGXFSZ, SIG_IGN);
  CLI::App app{"lfsrecon: surface reconstruction from points, boundary-aware local feature size"};
  app.set_version_flag("--version", std::string(lfsrecon::version()));
  app.require_subcommand(1);
  const Subcommand subcommands[] = {register_reconstruct(app), register_sample(app), register_lfs(app),
                                    register_knn(app), register_eval(app), register_info(app)};
  try {
    app.parse(argc, argv);
  } catch (const CLI::CallForHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForAllHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForVersion& e) {
    return app.exit(e);
  } catch (const CLI::ParseError& e) {
    std::cerr << "lfsrecon: error: " << e.what() << " (see lfsrecon --help)\n";
    return 1;
  }
  try {
    for (const Subcommand& sub : subcommands) {
      if (sub.app->parsed()) return sub.run();
    }
  } catch (const std::exception& e) {
    std::cerr << "lfsrecon: error: " << e.what() << '\n';
    return 1;
  }
  std::cerr << "lfsrecon: error: no subcommand given (see lfsrecon --help)\n";
  return 1;
}
