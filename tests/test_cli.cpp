// The lfsrecon command line as users script it: exit status, the one-line error format, the JSON
// report's keys, and the knn / sample / lfs / reconstruct / eval subcommands on small inputs.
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

#include "helpers/scratch_dir.hpp"
#include "lfsrecon/io/point_cloud_io.hpp"

namespace {

namespace fs = std::filesystem;

struct RunResult {
  int status = -1;
  std::string out, err;
};

fs::path scratch_dir() { return fs::path(lfsrecon_test::scratch_dir("test_cli")); }

std::string slurp(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

// Runs the CLI with a shell command line (arguments are ours, quoted where needed).
RunResult run(const std::string& args) {
  const fs::path out = scratch_dir() / "stdout.txt", err = scratch_dir() / "stderr.txt";
  const std::string cmd = std::string("'") + LFSRECON_CLI_PATH + "' " + args + " >'" + out.string() + "' 2>'" + err.string() + "' </dev/null";
  const int raw = std::system(cmd.c_str());
  RunResult r;
  r.status = WIFEXITED(raw) ? WEXITSTATUS(raw) : 128 + (WIFSIGNALED(raw) ? WTERMSIG(raw) : 0);
  r.out = slurp(out);
  r.err = slurp(err);
  return r;
}

std::string path(const std::string& name) { return (scratch_dir() / name).string(); }

void write_text(const std::string& p, const std::string& text) {
  std::ofstream f(p, std::ios::binary);
  f << text;
}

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
  ASSERT_EQ(run("reconstruct '" + sample + "' -o '" + path("t8.ply") + "' --threads 8 --quiet").status, 0);
  const std::string a = slurp(path("t1.ply"));
  EXPECT_FALSE(a.empty());
  EXPECT_EQ(a, slurp(path("t2.ply")));
  EXPECT_EQ(a, slurp(path("t8.ply")));
}

}  // namespace
