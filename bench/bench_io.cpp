// Benchmarks of the io stage. The headline figure is the ratio of read_point_cloud on a ~1M-point
// binary PLY (float xyz + float normals) to just reading the same file's bytes into memory, measured
// alternately in the same run (target: < 2). Ascii PLY and XYZ reading and the writers' throughput
// are reported for information (bytes/s and the same ratio against a raw read of their files).
// Writers are timed by wall clock (UseRealTime: the binary writers encode on a second thread, and the
// file system's share, e.g. freeing the replaced file, is wall time too). *_vs_RawWrite alternates the
// writer with a raw write of the same byte count into the same directory (temporary, one ::write loop
// from a filled buffer, close, rename), replacing an existing file (arg 1) or creating a new one (arg 0:
// the target is removed outside the timed region), so the writer's overhead is the ratio.
#include <benchmark/benchmark.h>
#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <functional>
#include <memory>
#include <random>
#include <string>

#include "lfsrecon/io/point_cloud_io.hpp"

using namespace lfsrecon;

namespace {

constexpr std::size_t kPoints = 1'000'000;

std::string bench_dir() {
  static std::string dir = [] {
    char tmpl[] = "/tmp/lfsrecon_bench_io_XXXXXX";
    const char* d = mkdtemp(tmpl);
    return std::string(d ? d : "/tmp");
  }();
  return dir;
}

PointCloud make_cloud(std::size_t n) {
  std::mt19937 rng(1);
  std::uniform_real_distribution<float> u(-1, 1);
  PointCloud c;
  c.xyz.resize(3 * n);
  c.normals.resize(3 * n);
  for (std::size_t i = 0; i < 3 * n; ++i) c.xyz[i] = static_cast<double>(u(rng));  // float-representable
  for (std::size_t i = 0; i < 3 * n; ++i) c.normals[i] = u(rng);
  return c;
}

/// Writes a binary PLY with float x y z nx ny nz (the common scanner layout, 24 bytes per point).
void write_float_ply(const std::string& path, const PointCloud& c, bool ascii) {
  std::FILE* f = std::fopen(path.c_str(), "wb");
  if (!f) std::abort();
  std::fprintf(f, "ply\nformat %s 1.0\nelement vertex %zu\nproperty float x\nproperty float y\nproperty float z\n"
                  "property float nx\nproperty float ny\nproperty float nz\nend_header\n",
               ascii ? "ascii" : "binary_little_endian", c.size());
  for (std::size_t i = 0; i < c.size(); ++i) {
    const float r[6] = {static_cast<float>(c.xyz[3 * i]), static_cast<float>(c.xyz[3 * i + 1]), static_cast<float>(c.xyz[3 * i + 2]),
                        c.normals[3 * i], c.normals[3 * i + 1], c.normals[3 * i + 2]};
    if (ascii) std::fprintf(f, "%.9g %.9g %.9g %.9g %.9g %.9g\n", r[0], r[1], r[2], r[3], r[4], r[5]);
    else std::fwrite(r, sizeof r, 1, f);
  }
  std::fclose(f);
}

void write_xyz(const std::string& path, const PointCloud& c) {
  std::FILE* f = std::fopen(path.c_str(), "wb");
  if (!f) std::abort();
  for (std::size_t i = 0; i < c.size(); ++i) std::fprintf(f, "%.9g %.9g %.9g\n", c.xyz[3 * i], c.xyz[3 * i + 1], c.xyz[3 * i + 2]);
  std::fclose(f);
}

const PointCloud& cloud() {
  static PointCloud c = make_cloud(kPoints);
  return c;
}

const std::string& file(const std::string& kind) {
  static std::string bin, asc, xyz;
  if (kind == "binary") {
    if (bin.empty()) write_float_ply(bin = bench_dir() + "/bench_binary.ply", cloud(), false);
    return bin;
  }
  if (kind == "ascii") {
    if (asc.empty()) write_float_ply(asc = bench_dir() + "/bench_ascii.ply", cloud(), true);
    return asc;
  }
  if (xyz.empty()) write_xyz(xyz = bench_dir() + "/bench.xyz", cloud());
  return xyz;
}

/// Baseline: the bytes of the file in memory (open, fstat, one read into a fresh buffer).
std::size_t raw_read(const std::string& path) {
  const int fd = ::open(path.c_str(), O_RDONLY);
  struct stat st {};
  ::fstat(fd, &st);
  const auto n = static_cast<std::size_t>(st.st_size);
  auto buf = std::make_unique_for_overwrite<char[]>(n);
  std::size_t done = 0;
  while (done < n) {
    const ssize_t r = ::read(fd, buf.get() + done, n - done);
    if (r <= 0) break;
    done += static_cast<std::size_t>(r);
  }
  ::close(fd);
  benchmark::DoNotOptimize(buf.get());
  return done;
}

double seconds_of(auto&& f) {
  const auto t0 = std::chrono::steady_clock::now();
  f();
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

/// Alternates the raw read and read_point_cloud on the same file (both from the page cache: the file
/// was just written and is re-read every iteration), swapping which goes first on every iteration so
/// that neither always inherits the other's cache or allocator state; reports both and their ratio.
void read_vs_raw(benchmark::State& state, const std::string& kind) {
  const std::string& path = file(kind);
  double raw = 0, parsed = 0;
  std::size_t bytes = 0;
  bool raw_first = true;
  for (auto _ : state) {
    auto time_raw = [&] { raw += seconds_of([&] { bytes = raw_read(path); }); };
    auto time_parsed = [&] {
      parsed += seconds_of([&] {
        ReadResult r = read_point_cloud(path);
        benchmark::DoNotOptimize(r.cloud.xyz.data());
        if (r.cloud.size() != kPoints) state.SkipWithError("wrong point count");
      });
    };
    if (raw_first) time_raw(), time_parsed();
    else time_parsed(), time_raw();
    raw_first = !raw_first;
  }
  const auto it = static_cast<double>(state.iterations());
  state.counters["raw_read_ms"] = 1e3 * raw / it;
  state.counters["read_point_cloud_ms"] = 1e3 * parsed / it;
  state.counters["ratio"] = parsed / raw;
  state.counters["MB_per_s"] = static_cast<double>(bytes) * it / parsed / 1e6;
}

void BM_ReadBinaryPly_vs_RawRead(benchmark::State& s) { read_vs_raw(s, "binary"); }
void BM_ReadAsciiPly_vs_RawRead(benchmark::State& s) { read_vs_raw(s, "ascii"); }
void BM_ReadXyz_vs_RawRead(benchmark::State& s) { read_vs_raw(s, "xyz"); }

void BM_RawRead_BinaryPly(benchmark::State& state) {
  for (auto _ : state) benchmark::DoNotOptimize(raw_read(file("binary")));
}

void BM_ReadPointCloud_BinaryPly(benchmark::State& state) {
  for (auto _ : state) {
    ReadResult r = read_point_cloud(file("binary"));
    benchmark::DoNotOptimize(r.cloud.xyz.data());
  }
}

void write_bench(benchmark::State& state, PlyEncoding enc) {
  const std::string path = bench_dir() + (enc == PlyEncoding::ascii ? "/w_ascii.ply" : "/w_binary.ply");
  for (auto _ : state) write_point_cloud_ply(path, cloud(), enc);
  struct stat st {};
  ::stat(path.c_str(), &st);
  state.SetBytesProcessed(static_cast<std::int64_t>(state.iterations()) * st.st_size);
  state.counters["points_per_s"] = benchmark::Counter(static_cast<double>(kPoints), benchmark::Counter::kIsIterationInvariantRate);
}

void BM_WritePly_Binary(benchmark::State& s) { write_bench(s, PlyEncoding::binary_little_endian); }
void BM_WritePly_Ascii(benchmark::State& s) { write_bench(s, PlyEncoding::ascii); }

TriangleMesh bench_mesh() {
  TriangleMesh m;
  m.vertices = cloud().xyz;
  for (index_t i = 0; i + 2 < kPoints; i += 3) m.triangles.insert(m.triangles.end(), {i, i + 1, i + 2});
  return m;
}

void BM_WriteMesh(benchmark::State& state, const char* ext) {
  const TriangleMesh m = bench_mesh();
  const std::string path = bench_dir() + "/w_mesh." + ext;
  for (auto _ : state) write_mesh(path, m);
  struct stat st {};
  ::stat(path.c_str(), &st);
  state.SetBytesProcessed(static_cast<std::int64_t>(state.iterations()) * st.st_size);
}

/// The same file-system work as an atomic write of `bytes` bytes without the encoding: a temporary
/// beside `target`, one ::write loop from a filled buffer, close, rename over `target`.
void raw_write(const std::string& target, const char* data, std::size_t bytes) {
  const std::string temp = target + ".raw-tmp";
  const int fd = ::open(temp.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0666);
  if (fd < 0) std::abort();
  std::size_t done = 0;
  while (done < bytes) {
    const ssize_t w = ::write(fd, data + done, bytes - done);
    if (w <= 0) std::abort();
    done += static_cast<std::size_t>(w);
  }
  if (::close(fd) != 0 || ::rename(temp.c_str(), target.c_str()) != 0) std::abort();
}

/// Alternates the writer and raw_write of the same byte count (order swapped every iteration, as in
/// read_vs_raw); state.range(0) = 1: both replace an existing file, 0: both create a new one.
void write_vs_raw(benchmark::State& state, const std::string& name, const std::function<void(const std::string&)>& write) {
  const bool replace = state.range(0) != 0;
  const std::string path = bench_dir() + "/" + name, raw_path = bench_dir() + "/raw_" + name;
  write(path);
  struct stat st {};
  ::stat(path.c_str(), &st);
  const auto bytes = static_cast<std::size_t>(st.st_size);
  // A buffer of the file's bytes (page-faulted in before timing), so the raw write copies real data.
  auto data = std::make_unique_for_overwrite<char[]>(bytes);
  {
    const int fd = ::open(path.c_str(), O_RDONLY);
    std::size_t done = 0;
    while (done < bytes) {
      const ssize_t r = ::read(fd, data.get() + done, bytes - done);
      if (r <= 0) std::abort();
      done += static_cast<std::size_t>(r);
    }
    ::close(fd);
  }
  raw_write(raw_path, data.get(), bytes);
  double raw = 0, writer = 0;
  bool raw_first = true;
  for (auto _ : state) {
    if (!replace) {
      state.PauseTiming();
      ::unlink(path.c_str());
      ::unlink(raw_path.c_str());
      state.ResumeTiming();
    }
    auto time_raw = [&] { raw += seconds_of([&] { raw_write(raw_path, data.get(), bytes); }); };
    auto time_writer = [&] { writer += seconds_of([&] { write(path); }); };
    if (raw_first) time_raw(), time_writer();
    else time_writer(), time_raw();
    raw_first = !raw_first;
  }
  const auto it = static_cast<double>(state.iterations());
  state.counters["raw_write_ms"] = 1e3 * raw / it;
  state.counters["writer_ms"] = 1e3 * writer / it;
  state.counters["ratio"] = writer / raw;
  state.counters["writer_GB_per_s"] = static_cast<double>(bytes) * it / writer / 1e9;
  state.counters["raw_GB_per_s"] = static_cast<double>(bytes) * it / raw / 1e9;
  ::unlink(raw_path.c_str());
}

void BM_WritePlyBinary_vs_RawWrite(benchmark::State& s) {
  write_vs_raw(s, "wr_binary.ply", [](const std::string& p) { write_point_cloud_ply(p, cloud()); });
}
void BM_WriteMeshPly_vs_RawWrite(benchmark::State& s) {
  static const TriangleMesh m = bench_mesh();
  write_vs_raw(s, "wr_mesh.ply", [](const std::string& p) { write_mesh(p, m); });
}

}  // namespace

BENCHMARK(BM_ReadBinaryPly_vs_RawRead)->Unit(benchmark::kMillisecond)->MinTime(2.0);
BENCHMARK(BM_RawRead_BinaryPly)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_ReadPointCloud_BinaryPly)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_ReadAsciiPly_vs_RawRead)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_ReadXyz_vs_RawRead)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_WritePly_Binary)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_WritePlyBinary_vs_RawWrite)->Unit(benchmark::kMillisecond)->UseRealTime()->Arg(1)->Arg(0);
BENCHMARK(BM_WritePly_Ascii)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK_CAPTURE(BM_WriteMesh, ply, "ply")->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_WriteMeshPly_vs_RawWrite)->Unit(benchmark::kMillisecond)->UseRealTime()->Arg(1)->Arg(0);
BENCHMARK_CAPTURE(BM_WriteMesh, off, "off")->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK_CAPTURE(BM_WriteMesh, obj, "obj")->Unit(benchmark::kMillisecond)->UseRealTime();

int main(int argc, char** argv) {
  benchmark::Initialize(&argc, argv);
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  std::remove((bench_dir() + "/bench_binary.ply").c_str());
  std::remove((bench_dir() + "/bench_ascii.ply").c_str());
  std::remove((bench_dir() + "/bench.xyz").c_str());
  for (const char* f : {"/w_ascii.ply", "/w_binary.ply", "/w_mesh.ply", "/w_mesh.off", "/w_mesh.obj", "/wr_binary.ply", "/wr_mesh.ply"})
    std::remove((bench_dir() + f).c_str());
  ::rmdir(bench_dir().c_str());
  return 0;
}
