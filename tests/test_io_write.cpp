// Tests of the writers: binary and ascii PLY round trips (bit-identical xyz, normals and properties of
// every type), mesh writers read back by read_mesh, input validation, the atomic-write guarantee
// (failure before, during and after writing leaves an existing target untouched and no temporary
// behind; a write failing midway is provoked with RLIMIT_FSIZE in a forked child), check_writable; the binary
// writers' bytes against an independent encoder (new and replaced targets, one thread), expect_size.
#include <dirent.h>
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <random>
#include <sstream>
#include <type_traits>
#include <string>
#include <vector>

#include <tbb/task_arena.h>

#include "helpers/scratch_dir.hpp"
#include "lfsrecon/core/error.hpp"
#include "lfsrecon/io/atomic_file.hpp"
#include "lfsrecon/io/point_cloud_io.hpp"

using namespace lfsrecon;

namespace {

std::string temp_dir() { return lfsrecon_test::scratch_dir("test_io_write"); }

std::string fresh_dir(const std::string& name) {
  const std::string d = temp_dir() + "/" + name;
  mkdir(d.c_str(), 0755);
  return d;
}

std::string slurp(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  std::stringstream s;
  s << f.rdbuf();
  return s.str();
}

void spit(const std::string& path, const std::string& bytes) {
  std::ofstream f(path, std::ios::binary | std::ios::trunc);
  f << bytes;
}

std::vector<std::string> dir_entries(const std::string& dir) {
  std::vector<std::string> out;
  if (DIR* d = opendir(dir.c_str())) {
    while (dirent* e = readdir(d))
      if (std::strcmp(e->d_name, ".") != 0 && std::strcmp(e->d_name, "..") != 0) out.emplace_back(e->d_name);
    closedir(d);
  }
  std::sort(out.begin(), out.end());
  return out;
}

template <typename F>
std::string error_of(F&& f, ErrorCode code) {
  try {
    f();
  } catch (const Error& e) {
    EXPECT_EQ(static_cast<int>(e.code()), static_cast<int>(code)) << e.what();
    return e.what();
  }
  ADD_FAILURE() << "no exception";
  return {};
}

#define EXPECT_CONTAINS(hay, needle) EXPECT_NE(std::string(hay).find(needle), std::string::npos) << (hay)

bool same_bits(double a, double b) { return std::memcmp(&a, &b, sizeof a) == 0; }
bool same_bits(float a, float b) { return std::memcmp(&a, &b, sizeof a) == 0; }

/// A cloud with awkward doubles (subnormal, -0, extremes, long mantissas), normals and one property
/// of every type holding values representable in that type.
PointCloud awkward_cloud(std::size_t n, bool normals) {
  std::mt19937_64 rng(42);
  std::uniform_real_distribution<double> u(-1e3, 1e3);
  PointCloud c;
  const double specials[] = {0.0, -0.0, 5e-324, -2.2250738585072014e-308, 1.7976931348623157e308, 0.1, 1.0 / 3.0, -123456789.123456789};
  for (std::size_t i = 0; i < n; ++i)
    for (int d = 0; d < 3; ++d) c.xyz.push_back(i < 8 && d == 0 ? specials[i] : u(rng));
  if (normals)
    for (std::size_t i = 0; i < 3 * n; ++i) c.normals.push_back(static_cast<float>(u(rng) / 1e3));
  const PropertyType types[] = {PropertyType::i8, PropertyType::u8, PropertyType::i16, PropertyType::u16,
                                PropertyType::i32, PropertyType::u32, PropertyType::f32, PropertyType::f64};
  const double lo[] = {-128, 0, -32768, 0, -2147483648.0, 0, 0, 0};
  const double hi[] = {127, 255, 32767, 65535, 2147483647.0, 4294967295.0, 0, 0};
  for (int t = 0; t < 8; ++t) {
    VertexProperty p{"prop" + std::to_string(t), types[t], {}};
    for (std::size_t i = 0; i < n; ++i) {
      double v;
      if (t < 6) v = i == 0 ? lo[t] : i == 1 ? hi[t] : std::round(lo[t] + (hi[t] - lo[t]) * (static_cast<double>(i % 97) / 96.0));
      else if (t == 6) v = static_cast<double>(static_cast<float>(u(rng)));
      else v = u(rng) * 1e-7;
      p.values.push_back(v);
    }
    c.properties.push_back(std::move(p));
  }
  return c;
}

void expect_identical(const PointCloud& a, const ReadResult& r) {
  const PointCloud& b = r.cloud;
  ASSERT_EQ(a.size(), b.size());
  for (std::size_t i = 0; i < a.xyz.size(); ++i) ASSERT_TRUE(same_bits(a.xyz[i], b.xyz[i])) << i << " " << a.xyz[i] << " " << b.xyz[i];
  ASSERT_EQ(a.normals.size(), b.normals.size());
  for (std::size_t i = 0; i < a.normals.size(); ++i) ASSERT_TRUE(same_bits(a.normals[i], b.normals[i])) << i;
  ASSERT_EQ(a.properties.size(), b.properties.size());
  for (std::size_t k = 0; k < a.properties.size(); ++k) {
    EXPECT_EQ(a.properties[k].name, b.properties[k].name);
    EXPECT_EQ(a.properties[k].type, b.properties[k].type);
    for (std::size_t i = 0; i < a.size(); ++i)
      ASSERT_TRUE(same_bits(a.properties[k].values[i], b.properties[k].values[i])) << a.properties[k].name << " " << i;
  }
  EXPECT_TRUE(r.non_finite.empty());
}

// Runs write() in a forked child whose file size limit is 64 KiB (SIGXFSZ ignored, so a write past
// it fails with EFBIG). The child's exit code: 0 when write() threw Error(io) whose message names
// `named` (any Error(io) when `named` is empty), 2 when it did not throw, 3 for any other exception;
// -1 when the fork failed or the child did not exit normally.
template <typename Write>
int exit_code_under_64k_file_limit(const Write& write, const std::string& named) {
  const pid_t pid = fork();
  if (pid < 0) return -1;
  if (pid == 0) {
    signal(SIGXFSZ, SIG_IGN);
    rlimit lim{65536, 65536};
    setrlimit(RLIMIT_FSIZE, &lim);
    int code = 2;
    try {
      write();
    } catch (const Error& e) {
      code = e.code() == ErrorCode::io && std::string(e.what()).find(named) != std::string::npos ? 0 : 3;
    } catch (...) {
      code = 3;
    }
    _exit(code);
  }
  int status = 0;
  if (waitpid(pid, &status, 0) != pid || !WIFEXITED(status)) return -1;
  return WEXITSTATUS(status);
}

}  // namespace

TEST(PlyWrite, BinaryAndAsciiRoundTripsAreBitIdentical) {
  for (bool normals : {false, true})
    for (PlyEncoding enc : {PlyEncoding::binary_little_endian, PlyEncoding::ascii}) {
      SCOPED_TRACE(std::string(enc == PlyEncoding::ascii ? "ascii" : "binary") + (normals ? " normals" : ""));
      const PointCloud c = awkward_cloud(3000, normals);
      const std::string path = temp_dir() + "/round.ply";
      write_point_cloud_ply(path, c, enc);
      expect_identical(c, read_point_cloud(path));
      const std::string head = slurp(path).substr(0, 40);
      EXPECT_CONTAINS(head, enc == PlyEncoding::ascii ? "format ascii 1.0" : "format binary_little_endian 1.0");
    }
}

TEST(PlyWrite, EmptyCloudAndPlainXyz) {
  const std::string path = temp_dir() + "/empty.ply";
  write_point_cloud_ply(path, PointCloud{});
  EXPECT_EQ(read_point_cloud(path).cloud.size(), 0u);
  PointCloud c;
  c.xyz = {1, 2, 3};
  write_point_cloud_ply(path, c, PlyEncoding::ascii);
  EXPECT_EQ(read_point_cloud(path).cloud.xyz, c.xyz);
}

TEST(PlyWrite, IntegerPropertiesAreRoundedAndClamped) {
  PointCloud c;
  c.xyz = {0, 0, 0, 1, 1, 1, 2, 2, 2, 3, 3, 3};
  c.properties.push_back({"v", PropertyType::u8, {-5.0, 300.0, 2.6, std::nan("")}});
  c.properties.push_back({"w", PropertyType::i16, {-1e9, 1e9, -2.5, 7.0}});
  for (PlyEncoding enc : {PlyEncoding::binary_little_endian, PlyEncoding::ascii}) {
    const std::string path = temp_dir() + "/clamp.ply";
    write_point_cloud_ply(path, c, enc);
    const ReadResult r = read_point_cloud(path);
    EXPECT_EQ(r.cloud.properties[0].values, (std::vector<double>{0, 255, 3, 0}));
    EXPECT_EQ(r.cloud.properties[1].values, (std::vector<double>{-32768, 32767, -3, 7}));
  }
}

TEST(PlyWrite, InvalidCloudsAreRefusedAndNothingIsWritten) {
  const std::string dir = fresh_dir("invalid");
  const std::string path = dir + "/bad.ply";
  PointCloud c;
  c.xyz = {1, 2, 3, 4};
  error_of([&] { write_point_cloud_ply(path, c); }, ErrorCode::invalid_argument);
  c.xyz = {1, 2, 3};
  c.normals = {1, 0};
  error_of([&] { write_point_cloud_ply(path, c); }, ErrorCode::invalid_argument);
  c.normals.clear();
  c.properties.push_back({"has space", PropertyType::f32, {1}});
  error_of([&] { write_point_cloud_ply(path, c); }, ErrorCode::invalid_argument);
  c.properties = {{"x", PropertyType::f32, {1}}};
  error_of([&] { write_point_cloud_ply(path, c); }, ErrorCode::invalid_argument);
  c.properties = {{"q", PropertyType::f32, {1, 2}}};
  error_of([&] { write_point_cloud_ply(path, c); }, ErrorCode::invalid_argument);
  c.properties = {{"q", PropertyType::f32, {1}}, {"q", PropertyType::u8, {1}}};
  error_of([&] { write_point_cloud_ply(path, c); }, ErrorCode::invalid_argument);
  EXPECT_TRUE(dir_entries(dir).empty());
}

TEST(MeshWrite, EveryFormatReadsBackIdentically) {
  TriangleMesh m;
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> u(-10, 10);
  for (int i = 0; i < 200; ++i) m.vertices.push_back(i == 0 ? 0.1 : u(rng));
  m.vertices.resize(201);
  for (index_t t = 0; t + 2 < 67; ++t) m.triangles.insert(m.triangles.end(), {t, t + 1, t + 2});
  for (const char* ext : {"ply", "off", "obj", "OBJ"}) {
    SCOPED_TRACE(ext);
    const std::string path = temp_dir() + "/mesh." + ext;
    write_mesh(path, m);
    const TriangleMesh r = read_mesh(path);
    ASSERT_EQ(r.vertices.size(), m.vertices.size());
    for (std::size_t i = 0; i < m.vertices.size(); ++i) ASSERT_TRUE(same_bits(r.vertices[i], m.vertices[i])) << i;
    EXPECT_EQ(r.triangles, m.triangles);
    // The vertices also read as a point cloud, with the faces counted.
    const ReadResult pc = read_point_cloud(path);
    EXPECT_EQ(pc.cloud.size(), m.vertex_count());
    EXPECT_EQ(pc.faces_skipped, m.triangle_count());
  }
  const std::string empty = temp_dir() + "/empty_mesh.off";
  write_mesh(empty, TriangleMesh{});
  EXPECT_EQ(read_mesh(empty).vertex_count(), 0u);
}

TEST(MeshWrite, InvalidMeshesAndExtensionsAreRefused) {
  TriangleMesh m;
  m.vertices = {0, 0, 0, 1, 0, 0, 0, 1, 0};
  m.triangles = {0, 1, 3};
  error_of([&] { write_mesh(temp_dir() + "/bad.ply", m); }, ErrorCode::invalid_argument);
  m.triangles = {0, 1};
  error_of([&] { write_mesh(temp_dir() + "/bad.ply", m); }, ErrorCode::invalid_argument);
  m.triangles = {0, 1, 2};
  error_of([&] { write_mesh(temp_dir() + "/bad.stl", m); }, ErrorCode::invalid_argument);
}

TEST(AtomicWrite, UnwritableTargetsGiveIoErrorNamingThePath) {
  PointCloud c;
  c.xyz = {1, 2, 3};
  const std::string missing = temp_dir() + "/no/such/dir/out.ply";
  EXPECT_CONTAINS(error_of([&] { write_point_cloud_ply(missing, c); }, ErrorCode::io), missing);
  const std::string file = temp_dir() + "/plainfile";
  spit(file, "x");
  const std::string under_file = file + "/out.ply";
  EXPECT_CONTAINS(error_of([&] { write_point_cloud_ply(under_file, c); }, ErrorCode::io), under_file);
  const std::string dir_target = fresh_dir("target_is_dir.ply");
  EXPECT_CONTAINS(error_of([&] { write_point_cloud_ply(dir_target, c); }, ErrorCode::io), dir_target);
  EXPECT_TRUE(dir_entries(dir_target).empty());
  EXPECT_EQ(slurp(file), "x");
}

TEST(AtomicWrite, FailureInsideTheBodyLeavesTheTargetAndNoTemporary) {
  const std::string dir = fresh_dir("body_throws");
  const std::string target = dir + "/out.bin";
  spit(target, "original");
  EXPECT_THROW(write_file_atomically(target,
                                     [](AtomicFileWriter& out) {
                                       out.write("partial");
                                       throw std::runtime_error("stop");
                                     }),
               std::runtime_error);
  EXPECT_EQ(slurp(target), "original");
  EXPECT_EQ(dir_entries(dir), std::vector<std::string>{"out.bin"});
  write_file_atomically(target, [](AtomicFileWriter& out) { out.write("replaced"); });
  EXPECT_EQ(slurp(target), "replaced");
  EXPECT_EQ(dir_entries(dir), std::vector<std::string>{"out.bin"});
}

TEST(AtomicWrite, WriteErrorMidwayLeavesTheTargetUntouched) {
  // A child process limits its file size to 64 KiB (SIGXFSZ ignored, so write() fails with EFBIG)
  // and writes a ~2.4 MB PLY over an existing file. Exit codes: 0 = Error(io) naming the path,
  // 2 = no error, 3 = another error.
  const std::string dir = fresh_dir("fsize");
  const std::string target = dir + "/big.ply";
  spit(target, "precious");
  const PointCloud c = awkward_cloud(20000, true);
  for (PlyEncoding enc : {PlyEncoding::binary_little_endian, PlyEncoding::ascii}) {
    EXPECT_EQ(exit_code_under_64k_file_limit([&] { write_point_cloud_ply(target, c, enc); }, target), 0);
    EXPECT_EQ(slurp(target), "precious");
    EXPECT_EQ(dir_entries(dir), std::vector<std::string>{"big.ply"});
  }
  // Mesh writers take the same path.
  TriangleMesh m;
  m.vertices.assign(3 * 20000, 0.123456789);
  for (const char* ext : {"ply", "off", "obj"}) {
    const std::string mt = dir + "/m." + ext;
    spit(mt, "precious mesh");
    EXPECT_EQ(exit_code_under_64k_file_limit([&] { write_mesh(mt, m); }, ""), 0) << ext;
    EXPECT_EQ(slurp(mt), "precious mesh");
    ::unlink(mt.c_str());
  }
  EXPECT_EQ(dir_entries(dir), std::vector<std::string>{"big.ply"});
}

TEST(CheckWritable, AcceptsWritableAndRefusesImpossiblePaths) {
  const std::string dir = fresh_dir("checkw");
  check_writable(dir + "/new.ply");
  EXPECT_TRUE(dir_entries(dir).empty());
  const std::string existing = dir + "/existing.ply";
  spit(existing, "keep");
  check_writable(existing);
  EXPECT_EQ(slurp(existing), "keep");
  EXPECT_CONTAINS(error_of([&] { check_writable(dir + "/nodir/x.ply"); }, ErrorCode::io), dir + "/nodir/x.ply");
  EXPECT_CONTAINS(error_of([&] { check_writable(dir); }, ErrorCode::io), "directory");
  EXPECT_CONTAINS(error_of([&] { check_writable(existing + "/x.ply"); }, ErrorCode::io), existing + "/x.ply");
  error_of([&] { check_writable(""); }, ErrorCode::io);
  EXPECT_EQ(dir_entries(dir), std::vector<std::string>{"existing.ply"});
}

TEST(CheckWritable, RelativePathInTheCurrentDirectory) {
  const std::string dir = fresh_dir("relative");
  char old[4096];
  ASSERT_NE(getcwd(old, sizeof old), nullptr);
  ASSERT_EQ(chdir(dir.c_str()), 0);
  check_writable("rel.ply");
  PointCloud c;
  c.xyz = {1, 2, 3};
  write_point_cloud_ply("rel.ply", c);
  EXPECT_EQ(read_point_cloud("rel.ply").cloud.xyz, c.xyz);
  ASSERT_EQ(chdir(old), 0);
}

namespace {

/// The binary PLY bytes of write_point_cloud_ply, encoded independently (one value at a time, little
/// endian by shifts), to check the block-wise, pipelined writer byte for byte.
template <typename T>
void le(std::string& out, T v) {
  using U = std::conditional_t<sizeof(T) == 1, std::uint8_t, std::conditional_t<sizeof(T) == 2, std::uint16_t,
            std::conditional_t<sizeof(T) == 4, std::uint32_t, std::uint64_t>>>;
  U u;
  std::memcpy(&u, &v, sizeof v);
  for (std::size_t b = 0; b < sizeof v; ++b) out += static_cast<char>((u >> (8 * b)) & 0xFF);
}

std::string expected_cloud_ply(const PointCloud& c) {
  const char* names[] = {"char", "uchar", "short", "ushort", "int", "uint", "float", "double"};
  std::string s = "ply\nformat binary_little_endian 1.0\ncomment written by lfsrecon\nelement vertex " +
                  std::to_string(c.size()) + "\nproperty double x\nproperty double y\nproperty double z\n";
  if (c.has_normals()) s += "property float nx\nproperty float ny\nproperty float nz\n";
  for (const VertexProperty& p : c.properties) s += std::string("property ") + names[static_cast<int>(p.type)] + " " + p.name + "\n";
  s += "end_header\n";
  for (std::size_t i = 0; i < c.size(); ++i) {
    for (int d = 0; d < 3; ++d) le(s, c.xyz[3 * i + d]);
    if (c.has_normals())
      for (int d = 0; d < 3; ++d) le(s, c.normals[3 * i + d]);
    for (const VertexProperty& p : c.properties) {
      const double v = p.values[i];  // awkward_cloud's values are representable in their type
      switch (p.type) {
        case PropertyType::i8: le(s, static_cast<std::int8_t>(v)); break;
        case PropertyType::u8: le(s, static_cast<std::uint8_t>(v)); break;
        case PropertyType::i16: le(s, static_cast<std::int16_t>(v)); break;
        case PropertyType::u16: le(s, static_cast<std::uint16_t>(v)); break;
        case PropertyType::i32: le(s, static_cast<std::int32_t>(v)); break;
        case PropertyType::u32: le(s, static_cast<std::uint32_t>(v)); break;
        case PropertyType::f32: le(s, static_cast<float>(v)); break;
        case PropertyType::f64: le(s, v); break;
      }
    }
  }
  return s;
}

std::string expected_mesh_ply(const TriangleMesh& m) {
  std::string s = "ply\nformat binary_little_endian 1.0\ncomment written by lfsrecon\nelement vertex " +
                  std::to_string(m.vertex_count()) + "\nproperty double x\nproperty double y\nproperty double z\nelement face " +
                  std::to_string(m.triangle_count()) + "\nproperty list uchar int vertex_indices\nend_header\n";
  for (double v : m.vertices) le(s, v);
  for (std::size_t t = 0; t < m.triangle_count(); ++t) {
    le(s, std::uint8_t{3});
    for (int d = 0; d < 3; ++d) le(s, m.triangles[3 * t + d]);
  }
  return s;
}

}  // namespace

TEST(PlyWrite, BinaryBytesMatchAnIndependentEncoderForNewAndReplacedTargetsAndAnyThreadCount) {
  // 20000 records of 62 bytes span several 256 KiB blocks and end in a partial one; 0 and 1 points
  // have no full block. A new target takes the preallocating path, an existing one does not.
  const std::string dir = fresh_dir("bytes");
  for (std::size_t n : {std::size_t{0}, std::size_t{1}, std::size_t{20000}})
    for (bool normals : {false, true}) {
      SCOPED_TRACE(std::to_string(n) + (normals ? " normals" : ""));
      const PointCloud c = awkward_cloud(n, normals);
      const std::string expected = expected_cloud_ply(c);
      const std::string path = dir + "/cloud.ply";
      ::unlink(path.c_str());
      write_point_cloud_ply(path, c);
      EXPECT_TRUE(slurp(path) == expected) << "new target";
      write_point_cloud_ply(path, c);
      EXPECT_TRUE(slurp(path) == expected) << "replaced target";
      ::unlink(path.c_str());
      tbb::task_arena one(1);
      one.execute([&] { write_point_cloud_ply(path, c); });
      EXPECT_TRUE(slurp(path) == expected) << "one thread";
    }
  TriangleMesh m;
  m.vertices.resize(3 * 30011);
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> u(-1, 1);
  for (double& v : m.vertices) v = u(rng);
  for (index_t t = 0; t + 2 < 30011; ++t) m.triangles.insert(m.triangles.end(), {t, (t * 7919u) % 30011u, t + 2});
  const std::string expected = expected_mesh_ply(m);
  const std::string path = dir + "/mesh.ply";
  write_mesh(path, m);
  EXPECT_TRUE(slurp(path) == expected) << "new mesh";
  write_mesh(path, m);
  EXPECT_TRUE(slurp(path) == expected) << "replaced mesh";
  tbb::task_arena one(1);
  one.execute([&] { write_mesh(path, m); });
  EXPECT_TRUE(slurp(path) == expected) << "mesh, one thread";
}

TEST(AtomicWrite, ExpectSizeKeepsExactlyTheBytesWritten) {
  const std::string dir = fresh_dir("expect_size");
  const std::string path = dir + "/out.bin";
  const std::string big(200000, 'q');  // >= 64 KiB: written directly, not through the buffer
  // Announced more than written (new target: preallocated, then cut), less than written, and with an
  // existing target (no preallocation).
  write_file_atomically(path, [&](AtomicFileWriter& out) {
    out.write("head");
    out.expect_size(1 << 20);
    out.write(big);
  });
  EXPECT_EQ(slurp(path), "head" + big);
  struct stat st {};
  ASSERT_EQ(::stat(path.c_str(), &st), 0);
  EXPECT_EQ(static_cast<std::size_t>(st.st_size), 4 + big.size());
  ::unlink(path.c_str());
  write_file_atomically(path, [&](AtomicFileWriter& out) {
    out.expect_size(10);
    out.write(big);
    out.write("tail");
  });
  EXPECT_EQ(slurp(path), big + "tail");
  write_file_atomically(path, [&](AtomicFileWriter& out) {
    out.expect_size(1 << 20);
    out.write("small");
  });
  EXPECT_EQ(slurp(path), "small");
  EXPECT_EQ(dir_entries(dir), std::vector<std::string>{"out.bin"});
}

TEST(AtomicWrite, NewTargetBeyondTheFileSizeLimitFailsAndLeavesNothing) {
  // In a child limited to 64 KiB: a new binary PLY target is refused when its size is announced
  // (fallocate: EFBIG), a direct ::write without announcement fails midway; both are Error(io) naming
  // the path and leave no file. Exit codes: 0 = as expected, 2 = no error, 3 = another error.
  const std::string dir = fresh_dir("fsize_new");
  const PointCloud c = awkward_cloud(20000, true);
  for (int variant = 0; variant < 2; ++variant) {
    const std::string target = dir + (variant == 0 ? "/new.ply" : "/new.bin");
    EXPECT_EQ(exit_code_under_64k_file_limit(
                  [&] {
                    if (variant == 0)
                      write_point_cloud_ply(target, c);
                    else
                      write_file_atomically(target, [](AtomicFileWriter& out) { out.write(std::string(300000, 'z')); });
                  },
                  target),
              0)
        << target;
    EXPECT_TRUE(dir_entries(dir).empty());
  }
}
