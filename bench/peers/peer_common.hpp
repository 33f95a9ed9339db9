// Shared plumbing of the peer executables (bench/peers/peer_*.cpp): command line, input through
// lfsrecon's reader, output through lfsrecon's writer, timing, peak RSS and the one-line JSON
// result every peer prints on stdout.
// Contract: `peer_X INPUT.(ply|xyz|off|obj) -o OUT.(ply|off|obj) [--threads N]`. The mesh written
// keeps only the input points that some triangle references (their original double coordinates),
// so `lfsrecon eval --points` counts exactly the points the peer used. Wall time is measured from
// after the read to before the write (I/O excluded) and covers the spacing estimate, normals and
// the reconstruction. Peak RSS is the process maximum (getrusage), the read buffers included, as
// in lfsrecon's own report. Exit status 0 on success, 1 with one line on stderr otherwise.
// Complexity: O(n) around the peer's own work. Thread-safety: single-threaded driver code.
#pragma once
#include <sys/resource.h>

#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <functional>
#include <iostream>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "lfsrecon/core/point_cloud.hpp"
#include "lfsrecon/core/types.hpp"
#include "lfsrecon/io/point_cloud_io.hpp"

namespace lfsrecon::peers {

struct PeerArgs {
  std::string input;
  std::string output;
  int threads = 0;  ///< 0: the peer's default (all cores where it is parallel)
};

/// What a peer hands back to the driver: triangles indexing the input cloud, how many threads its
/// busiest phase used, the parameters it derived (name -> value) and per-phase seconds.
struct PeerResult {
  std::vector<index_t> triangles;
  int threads = 1;
  std::vector<std::pair<std::string, double>> parameters;
  std::vector<std::pair<std::string, double>> phases;
};

inline double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

inline std::uint64_t peak_rss_bytes() {
  rusage usage{};
  getrusage(RUSAGE_SELF, &usage);
  return static_cast<std::uint64_t>(usage.ru_maxrss) * 1024u;  // Linux reports KiB
}

inline PeerArgs parse_args(int argc, char** argv, const char* name) {
  PeerArgs a;
  for (int i = 1; i < argc; ++i) {
    const std::string s = argv[i];
    if ((s == "-o" || s == "--output") && i + 1 < argc) {
      a.output = argv[++i];
    } else if (s == "--threads" && i + 1 < argc) {
      a.threads = std::atoi(argv[++i]);
    } else if (!s.empty() && s[0] != '-' && a.input.empty()) {
      a.input = s;
    } else {
      std::cerr << name << ": error: unexpected argument '" << s << "'\n";
      std::exit(1);
    }
  }
  if (a.input.empty() || a.output.empty()) {
    std::cerr << name << ": error: usage: " << name << " INPUT -o OUTPUT [--threads N]\n";
    std::exit(1);
  }
  return a;
}

inline std::string json_string(const std::string& s) {
  std::string out = "\"";
  for (char c : s) {
    if (c == '"' || c == '\\') {
      out += '\\';
      out += c;
    } else if (static_cast<unsigned char>(c) < 0x20) {
      char buf[8];
      std::snprintf(buf, sizeof buf, "\\u%04x", static_cast<unsigned>(static_cast<unsigned char>(c)));
      out += buf;
    } else {
      out += c;
    }
  }
  return out + "\"";
}

inline std::string json_number(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.9g", v);
  return buf;
}

/// Reads the input, times `run`, writes the compacted mesh and prints the JSON line.
/// `run` receives the cloud (finite points, file order) and the parsed arguments.
inline int run_peer(int argc, char** argv, const char* name, const char* method,
                    const std::function<PeerResult(const PointCloud&, const PeerArgs&)>& run) {
  try {
    const PeerArgs args = parse_args(argc, argv, name);
    const auto t_read = std::chrono::steady_clock::now();
    const ReadResult read = read_point_cloud(args.input);
    const double read_seconds = seconds_since(t_read);
    const PointCloud& cloud = read.cloud;
    if (cloud.size() < 3) throw std::runtime_error(args.input + ": fewer than 3 finite points");

    const auto t0 = std::chrono::steady_clock::now();
    PeerResult r = run(cloud, args);
    // The mesh is part of the result: building it (dropping unreferenced points) is timed too.
    TriangleMesh mesh;
    {
      std::vector<index_t> remap(cloud.size(), invalid_index);
      for (index_t& v : r.triangles) {
        if (v >= cloud.size()) throw std::runtime_error(std::string(name) + ": triangle index out of range");
        if (remap[v] == invalid_index) {
          remap[v] = static_cast<index_t>(mesh.vertex_count());
          mesh.vertices.insert(mesh.vertices.end(), cloud.xyz.begin() + 3 * static_cast<std::ptrdiff_t>(v),
                               cloud.xyz.begin() + 3 * static_cast<std::ptrdiff_t>(v) + 3);
        }
        v = remap[v];
      }
      mesh.triangles = std::move(r.triangles);
    }
    const double wall = seconds_since(t0);

    const auto t_write = std::chrono::steady_clock::now();
    write_mesh(args.output, mesh);
    const double write_seconds = seconds_since(t_write);

    // Built by appends only: GCC 12 reports a false -Wrestrict on chains of operator+.
    std::string j;
    auto field = [&j](const char* key, const std::string& value) {
      j += j.empty() ? "{" : ",";
      j += json_string(key);
      j += ':';
      j += value;
    };
    field("tool", json_string(name));
    field("method", json_string(method));
    field("input", json_string(args.input));
    field("output", json_string(args.output));
    field("points", std::to_string(cloud.size()));
    field("non_finite_points", std::to_string(read.non_finite.size()));
    field("vertices", std::to_string(mesh.vertex_count()));
    field("triangles", std::to_string(mesh.triangle_count()));
    field("threads", std::to_string(r.threads));
    field("wall_seconds", json_number(wall));
    field("read_seconds", json_number(read_seconds));
    field("write_seconds", json_number(write_seconds));
    field("peak_rss_bytes", std::to_string(peak_rss_bytes()));
    std::string params = "{";
    for (std::size_t i = 0; i < r.parameters.size(); ++i) {
      if (i) params += ',';
      params += json_string(r.parameters[i].first);
      params += ':';
      params += json_number(r.parameters[i].second);
    }
    params += '}';
    field("parameters", params);
    std::string phases = "[";
    for (std::size_t i = 0; i < r.phases.size(); ++i) {
      if (i) phases += ',';
      phases += "{\"name\":";
      phases += json_string(r.phases[i].first);
      phases += ",\"seconds\":";
      phases += json_number(r.phases[i].second);
      phases += '}';
    }
    phases += ']';
    field("phases", phases);
    field("status", json_string("ok"));
    j += '}';
    std::cout << j << std::endl;
    return 0;
  } catch (const std::exception& e) {
    std::cerr << name << ": error: " << e.what() << "\n";
    return 1;
  }
}

/// Mean distance to the nearest other point, from squared NN distances (the unit every peer's
/// parameters are expressed in; the same definition as lfsrecon eval's error unit).
inline double mean_from_squared(const std::vector<double>& d2) {
  double sum = 0;
  std::size_t count = 0;
  for (double v : d2)
    if (v >= 0 && v < 1e300) {
      sum += std::sqrt(v);
      ++count;
    }
  return count ? sum / static_cast<double>(count) : 0.0;
}

}  // namespace lfsrecon::peers
