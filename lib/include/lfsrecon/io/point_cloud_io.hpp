// Reading and writing point clouds and meshes: PLY (ascii, binary little/big endian), XYZ, OFF, OBJ.
// Format is chosen by file extension (case-insensitive). Every reader is hardened against hostile
// files: malformed input throws Error(parse) naming the file, the line or element, and what was
// expected; a header that announces more data than the file holds is refused before allocating.
// Writers write to a temporary file beside the target and rename it at the end, so a failure
// never leaves a partial file and never damages an existing one (Error(io)).
#pragma once
#include <cstdint>
#include <string>
#include <vector>

#include "lfsrecon/core/point_cloud.hpp"

namespace lfsrecon {

struct ReadOptions {
  /// Refuse inputs with more points than this (Error(resource)); 0 = no limit.
  std::size_t max_points = 0;
};

struct ReadResult {
  PointCloud cloud;                        ///< finite points only, in file order
  std::vector<std::uint64_t> source_index; ///< for each kept point, its element index in the file
  std::vector<std::uint64_t> non_finite;   ///< element indices of points dropped for NaN/Inf coordinates
  std::size_t faces_skipped = 0;           ///< face records present in the file (not read as points)
};

/// Reads the vertices of a .ply, .xyz (also .txt/.pts), .off or .obj file.
ReadResult read_point_cloud(const std::string& path, const ReadOptions& options = {});

enum class PlyEncoding { binary_little_endian, ascii };

/// Writes points (+ normals when present, + every extra property) as PLY.
void write_point_cloud_ply(const std::string& path, const PointCloud& cloud,
                           PlyEncoding encoding = PlyEncoding::binary_little_endian);

/// Writes a triangle mesh; format by extension: .ply (binary LE), .off, .obj.
void write_mesh(const std::string& path, const TriangleMesh& mesh);

/// Reads a triangle mesh (.ply, .off, .obj); polygons with more than 3 vertices are fan-triangulated.
TriangleMesh read_mesh(const std::string& path, const ReadOptions& options = {});

}  // namespace lfsrecon
