// Reading and writing point clouds and meshes: PLY (ascii, binary little/big endian), XYZ, OFF, OBJ.
// Format is chosen by file extension (case-insensitive). Every reader is hardened against hostile
// files: malformed input throws Error(parse) naming the file, the line (text) or element index
// (binary), and what was expected; a header that announces more data than the file holds is refused
// before allocating, so memory stays proportional to the file size. Open/read failures (missing
// file, a directory) throw Error(io). A leading UTF-8 byte-order mark and CRLF line ends are accepted.
// Writers write to a temporary file beside the target and rename it at the end, so a failure
// never leaves a partial file and never damages an existing one (Error(io)).
// Binary PLY may carry trailing bytes after the last element (ignored); ascii PLY may not.
// Cost: O(file size), one thread, no per-point allocation. Files are read with one read(), except
// large binary PLY files with a plain vertex layout (x/y/z float or double, float normals, no other
// vertex property), which are streamed through a 256 KiB buffer straight into the output arrays.
// Thread-safety: all functions are reentrant; distinct files may be read/written concurrently.
#pragma once
#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "lfsrecon/core/point_cloud.hpp"
#include "lfsrecon/io/atomic_file.hpp"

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

enum class PointCloudFormat { ply, xyz, off, obj };

/// Format from the extension: .ply, .xyz/.txt/.pts/.pwn, .off, .obj (case-insensitive).
/// Throws Error(parse) naming the path for any other extension.
PointCloudFormat format_from_path(const std::string& path);

/// Reads the vertices of a .ply, .xyz (also .txt/.pts/.pwn), .off or .obj file.
/// PLY: x/y/z of any scalar type are required, nx/ny/nz (float) are optional, every other scalar
/// vertex property becomes a VertexProperty (its PLY type kept); list properties and other elements
/// are skipped. XYZ: 3 columns (x y z) or 6 (x y z nx ny nz); other column counts keep x y z only; all
/// data lines must have the same count; `#` starts a comment; a lone integer first line (.pts point
/// count) is skipped. OFF/NOFF/COFF/CNOFF...: vertices (+ normals for N variants); faces are counted.
/// OBJ: `v` lines; `f` lines are counted; everything else is ignored.
/// Points with a NaN/Inf coordinate are dropped and their element indices listed in non_finite.
ReadResult read_point_cloud(const std::string& path, const ReadOptions& options = {});

/// Same as read_point_cloud on a file holding `bytes`; `name_for_messages` prefixes error messages.
ReadResult read_point_cloud_from_memory(std::string_view bytes, const std::string& name_for_messages,
                                        PointCloudFormat format, const ReadOptions& options = {});

enum class PlyEncoding { binary_little_endian, ascii };

/// Writes points (+ normals when present, + every extra property) as PLY. xyz are written as double,
/// normals as float, properties with their PropertyType (integer types: rounded to nearest and clamped
/// to the type's range, NaN -> 0); ascii uses shortest round-trip decimal, so both encodings read back
/// bit-identically. Throws Error(invalid_argument) for inconsistent sizes or a bad property name.
void write_point_cloud_ply(const std::string& path, const PointCloud& cloud,
                           PlyEncoding encoding = PlyEncoding::binary_little_endian);

/// Writes a triangle mesh; format by extension: .ply (binary LE), .off, .obj.
/// Throws Error(invalid_argument) for an index out of range or another extension.
void write_mesh(const std::string& path, const TriangleMesh& mesh);

/// Reads a triangle mesh (.ply, .off, .obj); polygons with more than 3 vertices are fan-triangulated,
/// faces with fewer than 3 are dropped. A vertex index out of range or a non-finite vertex coordinate
/// is Error(parse). max_points limits the vertex count.
TriangleMesh read_mesh(const std::string& path, const ReadOptions& options = {});

/// Same as read_mesh on a file holding `bytes` (PointCloudFormat::xyz is refused with Error(parse)).
TriangleMesh read_mesh_from_memory(std::string_view bytes, const std::string& name_for_messages,
                                   PointCloudFormat format, const ReadOptions& options = {});

}  // namespace lfsrecon
