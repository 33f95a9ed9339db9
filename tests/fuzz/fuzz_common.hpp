// Shared body of the reader fuzz targets: run the point-cloud reader and the mesh reader on the
// input, accept lfsrecon::Error (the documented failure), and trap on any broken output invariant.
#pragma once
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <string_view>

#include "lfsrecon/core/error.hpp"
#include "lfsrecon/io/point_cloud_io.hpp"

namespace lfsrecon_fuzz {

inline void check(bool ok) {
  if (!ok) __builtin_trap();
}

inline void run(const std::uint8_t* data, std::size_t size, lfsrecon::PointCloudFormat format, bool mesh) {
  const std::string_view bytes(reinterpret_cast<const char*>(data), size);
  try {
    const lfsrecon::ReadResult r = lfsrecon::read_point_cloud_from_memory(bytes, "fuzz-input", format);
    const std::size_t n = r.cloud.size();
    check(r.cloud.xyz.size() == 3 * n);
    check(r.source_index.size() == n);
    check(r.cloud.normals.empty() || r.cloud.normals.size() == 3 * n);
    for (const auto& p : r.cloud.properties) check(p.values.size() == n);
    for (double v : r.cloud.xyz) check(std::isfinite(v));
    for (std::size_t i = 1; i < n; ++i) check(r.source_index[i - 1] < r.source_index[i]);
    for (std::size_t i = 1; i < r.non_finite.size(); ++i) check(r.non_finite[i - 1] < r.non_finite[i]);
  } catch (const lfsrecon::Error&) {
  }
  if (!mesh) return;
  try {
    const lfsrecon::TriangleMesh m = lfsrecon::read_mesh_from_memory(bytes, "fuzz-input", format);
    check(m.vertices.size() % 3 == 0 && m.triangles.size() % 3 == 0);
    for (auto t : m.triangles) check(t < m.vertex_count());
  } catch (const lfsrecon::Error&) {
  }
}

}  // namespace lfsrecon_fuzz
