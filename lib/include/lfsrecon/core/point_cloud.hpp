// Owned point data as produced by the readers and the samplers: xyz as doubles (interleaved),
// optional normals, and extra per-vertex scalar properties carried through to writers.
#pragma once
#include <cstdint>
#include <string>
#include <vector>

#include "lfsrecon/core/point_view.hpp"
#include "lfsrecon/core/types.hpp"

namespace lfsrecon {

/// Storage type of a per-vertex property when written to PLY.
enum class PropertyType : unsigned char { i8, u8, i16, u16, i32, u32, f32, f64 };

/// One named per-vertex scalar: values.size() equals the number of points.
struct VertexProperty {
  std::string name;
  PropertyType type = PropertyType::f32;
  std::vector<double> values;
};

struct PointCloud {
  std::vector<double> xyz;      ///< 3 * size(), interleaved x y z
  std::vector<float> normals;   ///< empty, or 3 * size()
  std::vector<VertexProperty> properties;  ///< extra per-vertex scalars (written by the PLY writer)

  [[nodiscard]] std::size_t size() const noexcept { return xyz.size() / 3; }
  [[nodiscard]] bool has_normals() const noexcept { return !normals.empty(); }
  [[nodiscard]] PointView view() const { return PointView(xyz.data(), size()); }
};

/// A triangle mesh: vertices as interleaved doubles, triangles as index triplets.
struct TriangleMesh {
  std::vector<double> vertices;    ///< 3 * vertex_count()
  std::vector<index_t> triangles;  ///< 3 * triangle_count()

  [[nodiscard]] std::size_t vertex_count() const noexcept { return vertices.size() / 3; }
  [[nodiscard]] std::size_t triangle_count() const noexcept { return triangles.size() / 3; }
};

}  // namespace lfsrecon
