// The lfsrecon command line as users script it: exit status, the one-line error format, the JSON
// report's keys, and the knn / sample / lfs / reconstruct / eval subcommands on small inputs; the
// report on stdout, per-stage memory and counts, the progress line, the memory budget, and faults
// (outputs that cannot be written, a write failing midway under a file-size limit).
// Batch reconstruction (several inputs, -o a folder) is in test_cli_batch.cpp.
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <algorithm>
#include <array>
#include <unistd.h>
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

fs::path scratch_dir() { return fs::path(lfsrecon_test::scratch_dir("test_cli")); }

// Runs the CLI with a shell command line (arguments are ours, quoted where needed); `shell_prefix`
// runs first in the same shell (e.g. a ulimit).
RunResult run(const std::string& args, const std::string& shell_prefix = "") {
  return lfsrecon_test::run_cli(scratch_dir(), args, shell_prefix);
}

std::string path(const std::string& name) { return (scratch_dir() / name).string(); }

// A planar 6 x 5 lattice with spacing 1 as XYZ text.
std::string lattice_xyz() {
  std::string s = "# lattice\n";
  for (int i = 0; i < 6; ++i)
    for (int j = 0; j < 5; ++j) s += std::to_string(i) + " " + std::to_string(j) + " 0\n";
  return s;
}

void expect_one_error_line(const RunResult& r) {
  EXPECT_EQ(r.status, 1);
  EXPECT_EQ(r.err.rfind("lfsrecon: error: ", 0), 0u) << r.err;
  EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
}

TEST(Cli, HelpAndVersionSucceed) {
  EXPECT_EQ(run("--help").status, 0);
  for (const char* sub : {"reconstruct", "sample", "lfs", "knn", "eval", "info"}) {
    const RunResult r = run(std::string(sub) + " --help");
    EXPECT_EQ(r.status, 0) << sub;
    EXPECT_NE(r.out.find("--threads"), std::string::npos) << sub;
    EXPECT_NE(r.out.find("--report"), std::string::npos) << sub;
  }
  EXPECT_EQ(run("--version").status, 0);
}

TEST(Cli, UsageErrorsAreOneLineAndStatusOne) {
  expect_one_error_line(run(""));
  expect_one_error_line(run("frobnicate"));
  expect_one_error_line(run("knn"));                       // missing INPUT and -o
  expect_one_error_line(run("knn x.xyz -k 0 -o y.txt"));   // k out of range
}

// Non-finite option values are usage errors before any file is read (CLI11's range checks let
// "nan" through to the library, which then failed after reading the input), with a short message.
TEST(Cli, NonFiniteOptionValuesAreUsageErrors) {
  for (const char* c : {"nan", "inf", "-inf", "0.5", "17", "2x"}) {
    const RunResult r = run(std::string("reconstruct does_not_exist.xyz -o y.ply --c ") + c);
    expect_one_error_line(r);
    EXPECT_NE(r.err.find(std::string("--c: Value ") + c + " is not a finite number in [1, 16]"), std::string::npos) << r.err;
  }
  for (const char* opt : {"--noise", "--outliers"})
    for (const char* v : {"nan", "inf", "-1"}) {
      const RunResult r = run(std::string("sample --shape disk --n 100 -o y.ply ") + opt + " " + v);
      expect_one_error_line(r);
      EXPECT_NE(r.err.find(std::string(opt) + ": Value " + v + " is not a finite number >= 0"), std::string::npos) << r.err;
    }
  // A fraction that would ask for more points than the 32-bit indices take is named, not an
  // allocation failure ("out of memory").
  const RunResult big = run("sample --shape disk --n 1000 --outliers 1e9 -o '" + path("big.ply") + "'");
  expect_one_error_line(big);
  EXPECT_NE(big.err.find("exceeds 2^31 points"), std::string::npos) << big.err;
}

TEST(Cli, MissingAndMalformedInputsNameTheFile) {
  RunResult r = run("knn '" + path("does_not_exist.xyz") + "' -k 3 -o '" + path("o.txt") + "'");
  expect_one_error_line(r);
  EXPECT_NE(r.err.find("does_not_exist.xyz"), std::string::npos) << r.err;

  write_text(path("bad.xyz"), "0 0 0\n1 abc 0\n");
  r = run("info '" + path("bad.xyz") + "'");
  expect_one_error_line(r);
  EXPECT_NE(r.err.find("bad.xyz"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("line 2"), std::string::npos) << r.err;

  write_text(path("lying.ply"), "ply\nformat binary_little_endian 1.0\nelement vertex 1000000000\nproperty float x\n"
                                "property float y\nproperty float z\nend_header\n");
  r = run("info '" + path("lying.ply") + "'");
  expect_one_error_line(r);
  EXPECT_NE(r.err.find("lying.ply"), std::string::npos) << r.err;
}

TEST(Cli, UnwritableOutputIsRefusedBeforeWork) {
  write_text(path("lat.xyz"), lattice_xyz());
  const RunResult r = run("knn '" + path("lat.xyz") + "' -k 3 -o '" + path("no_such_dir/out.txt") + "' --report '" + path("r_unwritable.json") + "'");
  expect_one_error_line(r);
  const nlohmann::json j = nlohmann::json::parse(slurp(path("r_unwritable.json")));
  EXPECT_EQ(j["status"], "error");
  // Refused before reading: no stage ran.
  EXPECT_TRUE(j["stages"].empty()) << j.dump();
}

TEST(Cli, KnnTextOutputMatchesBruteForceAndReportHasTheKeys) {
  write_text(path("lat.xyz"), lattice_xyz());
  const RunResult r = run("knn '" + path("lat.xyz") + "' -k 4 -o '" + path("lat.knn.txt") + "' --threads 2 --quiet --report '" +
                          path("knn.json") + "'");
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_TRUE(r.err.empty()) << "--quiet printed: " << r.err;
  std::vector<std::array<double, 3>> pts;
  for (int i = 0; i < 6; ++i)
    for (int j = 0; j < 5; ++j) pts.push_back({double(i), double(j), 0.0});
  std::istringstream lines(slurp(path("lat.knn.txt")));
  std::string line;
  std::size_t row = 0;
  while (std::getline(lines, line)) {
    ASSERT_LT(row, pts.size());
    std::vector<std::pair<double, std::size_t>> expected;
    for (std::size_t j = 0; j < pts.size(); ++j) {
      if (j == row) continue;
      const double dx = pts[j][0] - pts[row][0], dy = pts[j][1] - pts[row][1];
      expected.push_back({dx * dx + dy * dy, j});
    }
    std::sort(expected.begin(), expected.end());
    std::istringstream fields(line);
    for (std::size_t c = 0; c < 4; ++c) {
      std::size_t got = 0;
      ASSERT_TRUE(fields >> got) << "row " << row;
      EXPECT_EQ(got, expected[c].second) << "row " << row << " column " << c;
    }
    ++row;
  }
  EXPECT_EQ(row, pts.size());

  const nlohmann::json j = nlohmann::json::parse(slurp(path("knn.json")));
  for (const char* key : {"command", "points", "threads", "stages", "total_seconds", "peak_rss_bytes"})
    EXPECT_TRUE(j.contains(key)) << key;
  EXPECT_EQ(j["command"], "knn");
  EXPECT_EQ(j["points"], 30);
  EXPECT_EQ(j["threads"], 2);
  std::vector<std::string> names;
  for (const auto& s : j["stages"]) {
    names.push_back(s["name"].get<std::string>());
    EXPECT_GE(s["seconds"].get<double>(), 0.0);
  }
  EXPECT_EQ(names, (std::vector<std::string>{"read", "knn", "write"}));
}

TEST(Cli, NonFinitePointsAreDroppedCountedAndKeptAsEmptyRows) {
  write_text(path("nan.xyz"), "0 0 0\nnan 0 0\n1 0 0\n0 1 0\n1 1 inf\n1 1 0\n");
  const RunResult r = run("knn '" + path("nan.xyz") + "' -k 2 -o '" + path("nan.knn.txt") + "' --quiet --report '" + path("nan.json") + "'");
  ASSERT_EQ(r.status, 0) << r.err;
  std::istringstream lines(slurp(path("nan.knn.txt")));
  std::vector<std::string> rows;
  for (std::string line; std::getline(lines, line);) rows.push_back(line);
  ASSERT_EQ(rows.size(), 6u);
  EXPECT_TRUE(rows[1].empty());
  EXPECT_TRUE(rows[4].empty());
  EXPECT_FALSE(rows[0].empty());
  // Neighbour indices are file element indices: point 5 (1,1,0) has 2 (1,0,0) and 3 (0,1,0).
  EXPECT_EQ(rows[5], "2 3");
  const nlohmann::json j = nlohmann::json::parse(slurp(path("nan.json")));
  EXPECT_EQ(j["non_finite_points"], 2);
  EXPECT_EQ(j["points"], 4);
}

// reconstruct drops such points from the mesh's vertex list; the user is told which (on stderr and
// in the report's warnings), not only counted in non_finite_points.
TEST(Cli, ReconstructNamesTheNonFinitePointsItDropped) {
  const std::string sample = path("nf_disk.ply"), xyz = path("nf_disk.xyz");
  ASSERT_EQ(run("sample --shape disk --n 2000 --sampling blue --seed 3 --no-sampling-radius -o '" + sample + "' --quiet").status, 0);
  const lfsrecon::ReadResult cloud = lfsrecon::read_point_cloud(sample);
  std::string text;
  for (std::size_t i = 0; i < cloud.cloud.size(); ++i) {
    if (i == 7) text += "nan 0 0\n";
    if (i == 11) text += "0 -inf 0\n";
    for (int c = 0; c < 3; ++c) text += std::to_string(cloud.cloud.xyz[3 * i + c]) + (c < 2 ? " " : "\n");
  }
  write_text(xyz, text);
  const RunResult r = run("reconstruct '" + xyz + "' -o '" + path("nf_disk.off") + "' --report '" + path("nf.json") + "'");
  ASSERT_EQ(r.status, 0) << r.err;
  const nlohmann::json j = nlohmann::json::parse(slurp(path("nf.json")));
  EXPECT_EQ(j["non_finite_points"], 2);
  EXPECT_EQ(j["points"], 2000);
  bool named = false;
  for (const auto& w : j["warnings"]) named |= w.get<std::string>().find("elements 7, 12 of") != std::string::npos;
  EXPECT_TRUE(named) << j["warnings"].dump();
  EXPECT_NE(r.err.find("2 input points with a NaN or infinite coordinate were dropped"), std::string::npos) << r.err;
}

TEST(Cli, SampleReconstructEvalRoundTrip) {
  const std::string sample = path("disk.ply"), truth = path("disk.truth.json"), mesh = path("disk.mesh.off");
  RunResult r = run("sample --shape disk --n 3000 --sampling blue --seed 3 --no-sampling-radius -o '" + sample + "' --truth '" + truth + "' --quiet");
  ASSERT_EQ(r.status, 0) << r.err;
  const lfsrecon::ReadResult cloud = lfsrecon::read_point_cloud(sample);
  EXPECT_EQ(cloud.cloud.size(), 3000u);
  EXPECT_TRUE(cloud.cloud.has_normals());
  const nlohmann::json t = nlohmann::json::parse(slurp(truth));
  EXPECT_EQ(t["boundary_loops"], 1);
  EXPECT_EQ(t["euler_characteristic"], 1);

  r = run("reconstruct '" + sample + "' -o '" + mesh + "' --quiet --report '" + path("rec.json") + "'");
  ASSERT_EQ(r.status, 0) << r.err;
  const nlohmann::json rep = nlohmann::json::parse(slurp(path("rec.json")));
  EXPECT_EQ(rep["status"], "ok");
  std::vector<std::string> names;
  for (const auto& s : rep["stages"]) names.push_back(s["name"].get<std::string>());
  EXPECT_EQ(names, (std::vector<std::string>{"read", "knn", "lfs", "graph", "subsample", "voronoi", "adjacency", "faces",
                                             "reinsert", "write"}));

  r = run("eval '" + mesh + "' --points '" + sample + "' --truth '" + truth + "' --json");
  ASSERT_EQ(r.status, 0) << r.err;
  const nlohmann::json e = nlohmann::json::parse(r.out);
  EXPECT_EQ(e["non_manifold_edges"], 0);
  EXPECT_EQ(e["non_manifold_vertices"], 0);
  EXPECT_EQ(e["boundary_loops"], 1);
  EXPECT_EQ(e["euler_characteristic"], 1);
  EXPECT_GE(e["points_used"].get<double>(), 0.999);
}

TEST(Cli, LfsWritesTheDocumentedProperties) {
  const std::string sample = path("sphere.ply"), out = path("sphere.lfs.ply");
  ASSERT_EQ(run("sample --shape sphere --n 2000 --sampling blue --no-sampling-radius -o '" + sample + "' --quiet").status, 0);
  const RunResult r = run("lfs '" + sample + "' -o '" + out + "' -k 16 --quiet");
  ASSERT_EQ(r.status, 0) << r.err;
  const lfsrecon::ReadResult lfs = lfsrecon::read_point_cloud(out);
  ASSERT_EQ(lfs.cloud.size(), 2000u);
  EXPECT_TRUE(lfs.cloud.has_normals());
  std::vector<std::string> names;
  for (const auto& p : lfs.cloud.properties) names.push_back(p.name);
  EXPECT_EQ(names, (std::vector<std::string>{"phi", "boundary"}));
  // A closed sphere: no boundary points, φ finite and positive.
  for (double b : lfs.cloud.properties[1].values) EXPECT_EQ(b, 0.0);
  for (double p : lfs.cloud.properties[0].values) EXPECT_GT(p, 0.0);
}

TEST(Cli, ResultsDoNotDependOnThreadCount) {
  const std::string sample = path("torus.ply");
  ASSERT_EQ(run("sample --shape torus --n 4000 --sampling blue --no-sampling-radius -o '" + sample + "' --quiet").status, 0);
  ASSERT_EQ(run("reconstruct '" + sample + "' -o '" + path("t1.ply") + "' --threads 1 --quiet").status, 0);
  ASSERT_EQ(run("reconstruct '" + sample + "' -o '" + path("t2.ply") + "' --threads 2 --quiet").status, 0);
  // More threads than cores are honoured (a scoped tbb::global_control): without it TBB ignored
  // the request and printed "TBB Warning: The number of workers is currently limited" despite --quiet.
  const RunResult r8 = run("reconstruct '" + sample + "' -o '" + path("t8.ply") + "' --threads 8 --quiet");
  ASSERT_EQ(r8.status, 0);
  EXPECT_EQ(r8.err, "");
  const std::string a = slurp(path("t1.ply"));
  EXPECT_FALSE(a.empty());
  EXPECT_EQ(a, slurp(path("t2.ply")));
  EXPECT_EQ(a, slurp(path("t8.ply")));
}

// ---- report on stdout, per-stage memory and counts, progress, memory budget, faults ----

// A small disk sample shared by the tests below (written once).
const std::string& disk_sample() {
  static const std::string p = [] {
    const std::string s = path("budget_disk.ply");
    const RunResult r = run("sample --shape disk --n 2000 --sampling blue --seed 5 --no-sampling-radius -o '" + s + "' --quiet");
    EXPECT_EQ(r.status, 0) << r.err;
    return s;
  }();
  return p;
}

std::vector<std::string> dir_entries(const std::string& dir) {
  std::vector<std::string> names;
  for (const auto& e : fs::directory_iterator(dir)) names.push_back(e.path().filename().string());
  std::sort(names.begin(), names.end());
  return names;
}

std::string fresh_dir(const std::string& name) {
  const std::string d = path(name);
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

TEST(Cli, ReportDashIsTheOnlyThingOnStdout) {
  RunResult r = run("reconstruct '" + disk_sample() + "' -o '" + path("dash.ply") + "' --report - --progress");
  ASSERT_EQ(r.status, 0) << r.err;
  const nlohmann::json j = nlohmann::json::parse(r.out);  // throws if anything else is on stdout
  EXPECT_EQ(j["command"], "reconstruct");
  EXPECT_EQ(j["status"], "ok");
  EXPECT_NE(r.err.find("reconstruct:"), std::string::npos) << "the summary line belongs on stderr: " << r.err;
  // info and eval print on stdout by default; with --report - that goes to stderr.
  r = run("info '" + disk_sample() + "' --report -");
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_EQ(nlohmann::json::parse(r.out)["points"], 2000);
  EXPECT_NE(r.err.find("2000 points"), std::string::npos) << r.err;
  r = run("eval '" + path("dash.ply") + "' --points '" + disk_sample() + "' --json --report -");
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_EQ(nlohmann::json::parse(r.out)["command"], "eval");
  EXPECT_EQ(nlohmann::json::parse(r.err)["boundary_loops"], 1);
}

TEST(Cli, ReportHasPerStageMemoryAndTheCountsOfEveryStage) {
  const RunResult r = run("reconstruct '" + disk_sample() + "' -o '" + path("counts.ply") + "' --quiet --report '" +
                          path("counts.json") + "'");
  ASSERT_EQ(r.status, 0) << r.err;
  const nlohmann::json j = nlohmann::json::parse(slurp(path("counts.json")));
  std::uint64_t previous = 0;
  for (const auto& s : j["stages"]) {
    ASSERT_TRUE(s.contains("peak_rss_bytes")) << s.dump();
    const std::uint64_t peak = s["peak_rss_bytes"].get<std::uint64_t>();
    EXPECT_GT(peak, 0u) << s.dump();
    EXPECT_GE(peak, previous) << "a high-water mark never falls within one run: " << s.dump();
    previous = peak;
  }
  EXPECT_GE(j["peak_rss_bytes"].get<std::uint64_t>(), previous);
  EXPECT_GT(j["memory_estimate_bytes"].get<std::uint64_t>(), 0u);
  const nlohmann::json& d = j["diagnostics"];
  for (const char* stage : {"knn", "lfs", "graph", "subsample", "voronoi", "adjacency", "faces", "reinsert"})
    EXPECT_TRUE(d.contains(stage) && d[stage].is_object() && !d[stage].empty()) << stage;
  // The counts agree with each other and with the mesh.
  EXPECT_EQ(d["points"], 2000);
  EXPECT_EQ(d["knn"]["k"], 16);
  EXPECT_EQ(d["lfs"]["points"], 2000);
  EXPECT_EQ(d["lfs"]["ok"].get<std::size_t>() + d["lfs"]["degenerate"].get<std::size_t>() +
                d["lfs"]["cut_by_hs"].get<std::size_t>(),
            2000u);
  EXPECT_GT(d["graph"]["edges"].get<std::size_t>(), 2000u);
  EXPECT_EQ(d["subsample"]["sites"], d["sites"]);
  EXPECT_EQ(d["voronoi"]["sites"], d["sites"]);
  EXPECT_EQ(d["adjacency"]["sites"], d["sites"]);
  EXPECT_EQ(d["faces"]["sites"], d["sites"]);
  EXPECT_GT(d["faces"]["consensus_triangles"].get<std::size_t>(), 0u);
  // A disk has no hole to keep open (its rim is the sample's front, not a loop the fill sees).
  ASSERT_TRUE(d["faces"].contains("holes_kept_open")) << d["faces"].dump();
  EXPECT_EQ(d["faces"]["holes_kept_open"], 0);
  EXPECT_EQ(d["reinsert"]["inserted"].get<std::size_t>() + d["sites"].get<std::size_t>() + d["unused_points"].get<std::size_t>(),
            2000u);
  // Long sides (triangles bridging the sample) are counted, and rare on a clean disk.
  ASSERT_TRUE(d.contains("long_sides") && d["long_sides"].is_number_unsigned()) << d.dump();
  EXPECT_LE(50 * d["long_sides"].get<std::size_t>(), 3 * j["triangles"].get<std::size_t>());
  ASSERT_TRUE(d.contains("very_long_sides") && d["very_long_sides"].is_number_unsigned()) << d.dump();
  EXPECT_LE(d["very_long_sides"].get<std::size_t>(), d["long_sides"].get<std::size_t>());
  // The final mesh's topology checks: one disk, its rim flagged as boundary by the φ stage.
  ASSERT_TRUE(d.contains("mesh_components") && d.contains("split_components") && d.contains("unflagged_loops")) << d.dump();
  EXPECT_EQ(d["mesh_components"], 1);
  EXPECT_EQ(d["split_components"], 0);
  EXPECT_EQ(d["unflagged_loops"], 0);
  EXPECT_EQ(j["output"], path("counts.ply"));
  // A clean disk: the warnings list is there, and empty.
  ASSERT_TRUE(j.contains("warnings") && j["warnings"].is_array()) << j.dump();
  EXPECT_TRUE(j["warnings"].empty()) << j["warnings"].dump();
}

TEST(Cli, ProgressOnlyWhenAskedForOffATerminalAndNeverWithQuiet) {
  const std::string in = disk_sample(), out = path("progress.ply");
  // stderr is a file here, not a terminal: no progress without --progress, only the summary line.
  RunResult r = run("reconstruct '" + in + "' -o '" + out + "'");
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
  EXPECT_EQ(r.err.find('%'), std::string::npos) << r.err;
  r = run("reconstruct '" + in + "' -o '" + out + "' --progress");
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_TRUE(r.out.empty()) << r.out;
  EXPECT_EQ(r.err.find('\r'), std::string::npos) << "off a terminal, progress is whole lines";
  for (const char* stage : {"knn", "lfs", "graph", "reinsert"}) EXPECT_NE(r.err.find(stage), std::string::npos) << stage << "\n" << r.err;
  EXPECT_NE(r.err.find("100.0%"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("points/s"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find(" left"), std::string::npos) << r.err;
  r = run("reconstruct '" + in + "' -o '" + out + "' --progress --quiet");
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_TRUE(r.err.empty()) << r.err;
}

TEST(Cli, MaxMemoryRefusesAnInputThatWouldNotFitBeforeReadingIt) {
  const std::string in = disk_sample(), out = path("budget.ply");
  fs::remove(out);
  RunResult r = run("reconstruct '" + in + "' -o '" + out + "' --max-memory 1M --report '" + path("budget.json") + "'");
  expect_one_error_line(r);
  EXPECT_NE(r.err.find(in), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("--max-memory"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("1.00 MiB"), std::string::npos) << "names the budget: " << r.err;
  EXPECT_NE(r.err.find("2000 points"), std::string::npos) << "names what the estimate rests on: " << r.err;
  EXPECT_FALSE(fs::exists(out));
  const nlohmann::json j = nlohmann::json::parse(slurp(path("budget.json")));
  EXPECT_EQ(j["status"], "error");
  EXPECT_TRUE(j["stages"].empty()) << "refused from the header, before reading: " << j.dump();
  EXPECT_GT(j["memory_estimate_bytes"].get<std::uint64_t>(), 1024u * 1024u);

  // XYZ has no header: its line count bounds the points.
  write_text(path("budget.xyz"), lattice_xyz());
  r = run("reconstruct '" + path("budget.xyz") + "' -o '" + out + "' --max-memory 1000");
  expect_one_error_line(r);
  EXPECT_NE(r.err.find("budget.xyz"), std::string::npos) << r.err;

  // A budget that fits runs; suffixes K/M/G(/T), optional B or iB, any case.
  for (const char* ok : {"4G", "4g", "4GiB", "4096M", "1.5G", "5000000K"})
    EXPECT_EQ(run("reconstruct '" + in + "' -o '" + out + "' --quiet --max-memory " + ok).status, 0) << ok;
  EXPECT_TRUE(fs::exists(out));
  for (const char* bad : {"12X", "G", "-5M", "0", "1.2.3M", "''"}) {
    r = run("reconstruct '" + in + "' -o '" + path("never.ply") + "' --max-memory " + bad);
    expect_one_error_line(r);
    EXPECT_NE(r.err.find("--max-memory"), std::string::npos) << bad << ": " << r.err;
  }
  EXPECT_FALSE(fs::exists(path("never.ply")));
}

TEST(Cli, OutputsThatCannotBeWrittenAreRefusedBeforeWork) {
  const std::string in = disk_sample();
  const std::string dir = fresh_dir("unwritable");
  fs::create_directories(dir + "/a_dir.ply");
  struct Case {
    std::string args, names;
  };
  const std::vector<Case> cases = {
      {"-o '" + dir + "/missing/out.ply'", "missing"},                // missing folder
      {"-o '" + dir + "/a_dir.ply'", "a_dir.ply"},                    // an existing folder named like a file
      {"-o '" + dir + "/out.stl'", "out.stl"},                        // a format we cannot write
      {"-o '" + dir + "/out.ply' --format off", "--format"},          // contradicting the extension
  };
  for (const Case& c : cases) {
    const RunResult r = run("reconstruct '" + in + "' " + c.args + " --report '" + path("unw.json") + "'");
    // An existing folder as -o means folder output: a_dir.ply/<stem>.ply is written, not an error.
    if (c.names == "a_dir.ply") {
      ASSERT_EQ(r.status, 0) << r.err;
      EXPECT_TRUE(fs::exists(dir + "/a_dir.ply/budget_disk.ply"));
      continue;
    }
    expect_one_error_line(r);
    EXPECT_NE(r.err.find(c.names), std::string::npos) << c.args << ": " << r.err;
    if (c.names != "--format") {
      const nlohmann::json j = nlohmann::json::parse(slurp(path("unw.json")));
      EXPECT_EQ(j["status"], "error");
      EXPECT_TRUE(j["stages"].empty()) << c.args << ": " << j.dump();
    }
  }
  // An unwritable report is refused before the work too: no mesh appears.
  const RunResult r = run("reconstruct '" + in + "' -o '" + dir + "/out.ply' --report '" + dir + "/missing/r.json'");
  expect_one_error_line(r);
  EXPECT_NE(r.err.find("missing/r.json"), std::string::npos) << r.err;
  EXPECT_EQ(dir_entries(dir), std::vector<std::string>{"a_dir.ply"});
  if (geteuid() != 0) {  // root writes anywhere: the permission case needs an ordinary user
    const std::string ro = fresh_dir("read_only");
    fs::permissions(ro, fs::perms::owner_read | fs::perms::owner_exec);
    const RunResult p = run("reconstruct '" + in + "' -o '" + ro + "/out.ply'");
    expect_one_error_line(p);
    EXPECT_NE(p.err.find(ro), std::string::npos) << p.err;
    fs::permissions(ro, fs::perms::owner_all);
    EXPECT_TRUE(dir_entries(ro).empty());
  }
}

TEST(Cli, WriteFailingMidwayKeepsTheOldFileAndLeavesNoPartialOne) {
  // The mesh (2000 vertices as doubles + 4000 triangles, > 100 KB) exceeds a 40-block file-size limit
  // (20 or 40 KB: sh counts 512-byte blocks, bash 1024); the report (a few KB) fits under it.
  const std::string in = disk_sample();
  const std::string dir = fresh_dir("fsize");
  const std::string existing = dir + "/mesh.ply", fresh = dir + "/new.off";
  write_text(existing, "precious");
  for (const std::string& target : {existing, fresh}) {
    const RunResult r = run("reconstruct '" + in + "' -o '" + target + "' --report '" + dir + "/r.json'", "ulimit -f 40; ");
    expect_one_error_line(r);
    EXPECT_NE(r.err.find(target), std::string::npos) << r.err;
    const nlohmann::json j = nlohmann::json::parse(slurp(dir + "/r.json"));
    EXPECT_EQ(j["status"], "error");
    ASSERT_FALSE(j["stages"].empty());
    EXPECT_EQ(j["stages"].back()["name"], "write") << "failed while writing, after the work: " << j.dump();
    fs::remove(dir + "/r.json");
  }
  EXPECT_EQ(slurp(existing), "precious");
  EXPECT_EQ(dir_entries(dir), std::vector<std::string>{"mesh.ply"}) << "no temporary, no partial new.off";
  // Without the limit the same command succeeds and replaces the file.
  ASSERT_EQ(run("reconstruct '" + in + "' -o '" + existing + "' --quiet").status, 0);
  EXPECT_NE(slurp(existing), "precious");
  EXPECT_EQ(lfsrecon::read_mesh(existing).vertices.size(), 3u * 2000u);
}

}  // namespace
