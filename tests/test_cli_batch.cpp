// `lfsrecon reconstruct A B C -o FOLDER`: one mesh per input named after its stem (--format), the
// same bytes as one run per input (also with --jobs 2), one report per input inside the --report
// summary, bad inputs reported on stderr and skipped with exit status 1, whole-job problems (name
// collisions, a folder that cannot be made) refused before any work, and the memory budget per input.
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>
#include <vector>

#include "helpers/cli_runner.hpp"
#include "helpers/scratch_dir.hpp"
#include "lfsrecon/io/point_cloud_io.hpp"

namespace {

namespace fs = std::filesystem;

using lfsrecon_test::RunResult;
using lfsrecon_test::slurp;
using lfsrecon_test::write_text;

fs::path scratch_dir() { return fs::path(lfsrecon_test::scratch_dir("test_cli_batch")); }

RunResult run(const std::string& args) { return lfsrecon_test::run_cli(scratch_dir(), args); }

std::string path(const std::string& name) { return (scratch_dir() / name).string(); }
std::string q(const std::string& s) { return "'" + s + "'"; }

std::vector<std::string> lines_starting_with(const std::string& text, const std::string& prefix) {
  std::vector<std::string> out;
  std::istringstream in(text);
  for (std::string line; std::getline(in, line);)
    if (line.rfind(prefix, 0) == 0) out.push_back(line);
  return out;
}

std::vector<std::string> dir_entries(const std::string& dir) {
  std::vector<std::string> names;
  for (const auto& e : fs::directory_iterator(dir)) names.push_back(e.path().filename().string());
  std::sort(names.begin(), names.end());
  return names;
}

// Three inputs of three formats, written once: a disk (PLY), a hemisphere (XYZ text) and a
// torus (OFF, vertices only), 1500-2500 points each.
struct Inputs {
  std::string ply, xyz, off;
};

const Inputs& inputs() {
  static const Inputs in = [] {
    Inputs i{path("disk.ply"), path("hemi.xyz"), path("torus.off")};
    EXPECT_EQ(run("sample --shape disk --n 2000 --seed 2 --no-sampling-radius --quiet -o " + q(i.ply)).status, 0);
    const std::string hemi = path("hemi_src.ply"), torus = path("torus_src.ply");
    EXPECT_EQ(run("sample --shape hemisphere --n 1500 --seed 3 --no-sampling-radius --quiet -o " + q(hemi)).status, 0);
    EXPECT_EQ(run("sample --shape torus --n 2500 --seed 4 --no-sampling-radius --quiet -o " + q(torus)).status, 0);
    const lfsrecon::ReadResult h = lfsrecon::read_point_cloud(hemi);
    std::string text = "# hemisphere\n";
    char buf[128];
    for (std::size_t p = 0; p < h.cloud.size(); ++p) {
      std::snprintf(buf, sizeof buf, "%.17g %.17g %.17g\n", h.cloud.xyz[3 * p], h.cloud.xyz[3 * p + 1], h.cloud.xyz[3 * p + 2]);
      text += buf;
    }
    write_text(i.xyz, text);
    lfsrecon::TriangleMesh points_only;
    points_only.vertices = lfsrecon::read_point_cloud(torus).cloud.xyz;
    lfsrecon::write_mesh(i.off, points_only);
    return i;
  }();
  return in;
}

// One run per input in single-file mode: the reference bytes a batch must reproduce.
std::string single_run(const std::string& input, const std::string& ext) {
  const std::string out = path("single_" + fs::path(input).stem().string() + "." + ext);
  const RunResult r = run("reconstruct " + q(input) + " -o " + q(out) + " --quiet");
  EXPECT_EQ(r.status, 0) << r.err;
  return slurp(out);
}

TEST(CliBatch, OneMeshPerInputSameBytesAsSingleRunsAndOneReportEach) {
  const Inputs& in = inputs();
  const std::string folder = path("batch_out/nested");  // created with its parent
  fs::remove_all(path("batch_out"));
  const RunResult r = run("reconstruct " + q(in.ply) + " " + q(in.xyz) + " " + q(in.off) + " -o " + q(folder) +
                          " --report " + q(path("batch.json")));
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_TRUE(lines_starting_with(r.err, "lfsrecon: error").empty()) << r.err;
  EXPECT_EQ(dir_entries(folder), (std::vector<std::string>{"disk.ply", "hemi.ply", "torus.ply"}));
  for (const std::string& input : {in.ply, in.xyz, in.off}) {
    const std::string stem = fs::path(input).stem().string();
    const std::string got = slurp(folder + "/" + stem + ".ply");
    EXPECT_FALSE(got.empty()) << stem;
    EXPECT_EQ(got, single_run(input, "ply")) << stem;
  }
  const nlohmann::json j = nlohmann::json::parse(slurp(path("batch.json")));
  EXPECT_EQ(j["command"], "reconstruct");
  EXPECT_EQ(j["status"], "ok");
  EXPECT_EQ(j["batch"], true);
  EXPECT_EQ(j["inputs"], 3);
  EXPECT_EQ(j["succeeded"], 3);
  EXPECT_EQ(j["failed"], 0);
  EXPECT_EQ(j["points"], 2000 + 1500 + 2500);
  ASSERT_EQ(j["reports"].size(), 3u);
  std::size_t triangles = 0;
  const std::vector<std::string> order = {in.ply, in.xyz, in.off};
  for (std::size_t i = 0; i < 3; ++i) {
    const nlohmann::json& rep = j["reports"][i];
    EXPECT_EQ(rep["status"], "ok");
    EXPECT_EQ(rep["input"], order[i]) << "reports follow the order of the inputs";
    EXPECT_EQ(rep["output"], folder + "/" + fs::path(order[i]).stem().string() + ".ply");
    EXPECT_EQ(rep["stages"].size(), 10u);
    EXPECT_TRUE(rep.contains("diagnostics"));
    EXPECT_GT(rep["peak_rss_bytes"].get<std::uint64_t>(), 0u);
    EXPECT_LE(rep["peak_rss_bytes"].get<std::uint64_t>(), j["peak_rss_bytes"].get<std::uint64_t>());
    triangles += rep["triangles"].get<std::size_t>();
  }
  EXPECT_EQ(j["triangles"], triangles);
  EXPECT_EQ(j["reports"][0]["boundary_loops"], 1);  // disk
  EXPECT_EQ(j["reports"][2]["boundary_loops"], 0);  // torus
  // The summary line on stderr.
  EXPECT_EQ(lines_starting_with(r.err, "reconstruct: 3 inputs, 3 done, 0 failed").size(), 1u) << r.err;

  // Concurrent inputs (--jobs 2) on the shared arena: the same bytes.
  const std::string folder2 = path("batch_jobs");
  const RunResult r2 = run("reconstruct " + q(in.ply) + " " + q(in.xyz) + " " + q(in.off) + " -o " + q(folder2) +
                           " --jobs 2 --threads 2 --quiet --report -");
  ASSERT_EQ(r2.status, 0) << r2.err;
  EXPECT_TRUE(r2.err.empty()) << r2.err;
  EXPECT_EQ(nlohmann::json::parse(r2.out)["jobs"], 2);
  for (const char* stem : {"disk", "hemi", "torus"})
    EXPECT_EQ(slurp(folder2 + "/" + stem + ".ply"), slurp(folder + "/" + stem + ".ply")) << stem;
}

TEST(CliBatch, BadInputsAreReportedAndSkippedTheOthersComplete) {
  const Inputs& in = inputs();
  write_text(path("broken.xyz"), "0 0 0\n1 0 zero\n");
  const std::string missing = path("missing.ply"), folder = path("bad_out");
  fs::remove_all(folder);
  const RunResult r = run("reconstruct " + q(in.ply) + " " + q(path("broken.xyz")) + " " + q(missing) + " " + q(in.off) +
                          " -o " + q(folder) + " --report " + q(path("bad.json")));
  EXPECT_EQ(r.status, 1) << "any failed input: exit status 1";
  const auto errors = lines_starting_with(r.err, "lfsrecon: error: ");
  ASSERT_EQ(errors.size(), 2u) << r.err;
  EXPECT_EQ(errors[0].rfind("lfsrecon: error: " + path("broken.xyz") + ":", 0), 0u) << errors[0];
  EXPECT_NE(errors[0].find("line 2"), std::string::npos) << errors[0];
  EXPECT_EQ(errors[1].rfind("lfsrecon: error: " + missing + ":", 0), 0u) << errors[1];
  EXPECT_EQ(dir_entries(folder), (std::vector<std::string>{"disk.ply", "torus.ply"}));
  EXPECT_EQ(slurp(folder + "/disk.ply"), single_run(in.ply, "ply"));
  const nlohmann::json j = nlohmann::json::parse(slurp(path("bad.json")));
  EXPECT_EQ(j["status"], "error");
  EXPECT_EQ(j["inputs"], 4);
  EXPECT_EQ(j["succeeded"], 2);
  EXPECT_EQ(j["failed"], 2);
  EXPECT_EQ(j["failed_inputs"], (nlohmann::json{path("broken.xyz"), missing}));
  ASSERT_EQ(j["reports"].size(), 4u);
  EXPECT_EQ(j["reports"][0]["status"], "ok");
  EXPECT_EQ(j["reports"][1]["status"], "error");
  EXPECT_NE(j["reports"][1]["error"].get<std::string>().find("line 2"), std::string::npos);
  EXPECT_EQ(j["reports"][2]["status"], "error");
  EXPECT_EQ(j["reports"][3]["status"], "ok");
  EXPECT_EQ(j["points"], 2000 + 2500);
  EXPECT_EQ(lines_starting_with(r.err, "reconstruct: 4 inputs, 2 done, 2 failed").size(), 1u) << r.err;
}

TEST(CliBatch, FormatOptionNamesTheOutputs) {
  const Inputs& in = inputs();
  for (const char* format : {"off", "obj"}) {
    const std::string folder = path(std::string("fmt_") + format);
    const RunResult r = run("reconstruct " + q(in.ply) + " " + q(in.xyz) + " -o " + q(folder) + " --format " + format + " --quiet");
    ASSERT_EQ(r.status, 0) << r.err;
    EXPECT_EQ(dir_entries(folder), (std::vector<std::string>{std::string("disk.") + format, std::string("hemi.") + format}));
    const lfsrecon::TriangleMesh m = lfsrecon::read_mesh(folder + "/disk." + format);
    EXPECT_EQ(m.vertices.size(), 3u * 2000u);
    EXPECT_GT(m.triangles.size(), 0u);
  }
  EXPECT_EQ(run("reconstruct " + q(in.ply) + " " + q(in.xyz) + " -o " + q(path("fmt_bad")) + " --format stl").status, 1);
  EXPECT_FALSE(fs::exists(path("fmt_bad")));
  // One input and a trailing '/': folder mode too.
  const RunResult r = run("reconstruct " + q(in.off) + " -o " + q(path("fmt_one") + "/") + " --quiet");
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_EQ(dir_entries(path("fmt_one")), std::vector<std::string>{"torus.ply"});
}

TEST(CliBatch, WholeJobProblemsAreRefusedBeforeAnyWork) {
  const Inputs& in = inputs();
  // Two inputs with the same stem would overwrite each other.
  fs::create_directories(path("other"));
  fs::copy_file(in.xyz, path("other/disk.xyz"), fs::copy_options::overwrite_existing);
  const std::string folder = path("collide");
  RunResult r = run("reconstruct " + q(in.ply) + " " + q(path("other/disk.xyz")) + " -o " + q(folder));
  EXPECT_EQ(r.status, 1);
  ASSERT_EQ(lines_starting_with(r.err, "lfsrecon: error: ").size(), 1u) << r.err;
  EXPECT_NE(r.err.find("disk.xyz"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find(folder + "/disk.ply"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(folder)) << "refused before the folder is made";
  // -o is an existing file.
  write_text(path("a_file"), "x");
  r = run("reconstruct " + q(in.ply) + " " + q(in.xyz) + " -o " + q(path("a_file")));
  EXPECT_EQ(r.status, 1);
  EXPECT_EQ(r.err.rfind("lfsrecon: error: ", 0), 0u) << r.err;
  EXPECT_NE(r.err.find("a_file"), std::string::npos) << r.err;
  EXPECT_EQ(slurp(path("a_file")), "x");
  // An unwritable report: nothing is started.
  r = run("reconstruct " + q(in.ply) + " " + q(in.xyz) + " -o " + q(path("rep_out")) + " --report " + q(path("nope/r.json")));
  EXPECT_EQ(r.status, 1);
  EXPECT_NE(r.err.find("nope/r.json"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(path("rep_out"))) << "refused before the folder is made";
}

TEST(CliBatch, MemoryBudgetRefusesOnlyTheInputsThatDoNotFit) {
  const Inputs& in = inputs();
  // A 200-point input fits a budget the 2500-point torus does not (estimates: 16 MiB + ~320 B/point).
  write_text(path("tiny.xyz"), [] {
    std::string s;
    for (int i = 0; i < 20; ++i)
      for (int j = 0; j < 10; ++j)  // jittered, so that no four points are co-circular
        s += std::to_string(0.1 * i + 0.02 * std::sin(7.0 * i + 3.0 * j)) + " " +
             std::to_string(0.1 * j + 0.02 * std::cos(5.0 * i - 2.0 * j)) + " 0\n";
    return s;
  }());
  const std::string folder = path("budget_out");
  const RunResult r = run("reconstruct " + q(path("tiny.xyz")) + " " + q(in.off) + " -o " + q(folder) +
                          " --max-memory 16.5M --quiet --report -");
  EXPECT_EQ(r.status, 1);
  const auto errors = lines_starting_with(r.err, "lfsrecon: error: ");
  ASSERT_EQ(errors.size(), 1u) << r.err;
  EXPECT_NE(errors[0].find(in.off), std::string::npos) << errors[0];
  EXPECT_NE(errors[0].find("16.5 MiB"), std::string::npos) << errors[0];
  EXPECT_NE(errors[0].find("2500 points"), std::string::npos) << errors[0];
  EXPECT_EQ(dir_entries(folder), std::vector<std::string>{"tiny.ply"});
  const nlohmann::json j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["failed"], 1);
  EXPECT_EQ(j["max_memory_bytes"], 16.5 * 1024 * 1024);
  EXPECT_TRUE(j["reports"][1]["stages"].empty()) << "refused before reading";
  EXPECT_GT(j["reports"][1]["memory_estimate_bytes"].get<std::uint64_t>(), j["max_memory_bytes"].get<std::uint64_t>());

  // Concurrent inputs share the budget: when two would not fit together they run one at a time.
  for (const auto& [budget, jobs] : {std::pair<std::string, int>{"20M", 1}, {"40M", 2}}) {
    const RunResult c = run("reconstruct " + q(path("tiny.xyz")) + " " + q(in.ply) + " -o " + q(path("budget_jobs")) +
                            " --jobs 2 --threads 2 --quiet --report - --max-memory " + budget);
    ASSERT_EQ(c.status, 0) << c.err;
    EXPECT_EQ(nlohmann::json::parse(c.out)["jobs"], jobs) << budget;
  }
}

}  // namespace
