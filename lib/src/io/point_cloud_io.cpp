// Entry points of the io stage: choose the format from the extension, read the whole file once,
// and hand the bytes to the format's reader. See point_cloud_io.hpp for the contract.
#include "lfsrecon/io/point_cloud_io.hpp"

#include <cctype>

#include "io_detail.hpp"

namespace lfsrecon {
namespace detail {

std::string lower_extension(const std::string& path) {
  const auto slash = path.find_last_of('/');
  const auto dot = path.find_last_of('.');
  if (dot == std::string::npos || (slash != std::string::npos && dot < slash)) return {};
  std::string ext = path.substr(dot + 1);
  for (char& c : ext) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return ext;
}

}  // namespace detail

PointCloudFormat format_from_path(const std::string& path) {
  const std::string ext = detail::lower_extension(path);
  if (ext == "ply") return PointCloudFormat::ply;
  // .pwn: CGAL's "points with normals", the same six columns per line.
  if (ext == "xyz" || ext == "txt" || ext == "pts" || ext == "pwn") return PointCloudFormat::xyz;
  if (ext == "off") return PointCloudFormat::off;
  if (ext == "obj") return PointCloudFormat::obj;
  detail::fail(ErrorCode::parse, path + ": unknown file extension '" + detail::shown(ext) +
                                     "', expected .ply, .xyz, .txt, .pts, .pwn, .off or .obj");
}

ReadResult read_point_cloud_from_memory(std::string_view bytes, const std::string& name, PointCloudFormat format,
                                        const ReadOptions& options) {
  switch (format) {
    case PointCloudFormat::ply: return detail::read_ply_points(bytes, name, options);
    case PointCloudFormat::xyz: return detail::read_xyz_points(bytes, name, options);
    case PointCloudFormat::off: return detail::read_off_points(bytes, name, options);
    case PointCloudFormat::obj: return detail::read_obj_points(bytes, name, options);
  }
  detail::fail(ErrorCode::invalid_argument, name + ": unknown PointCloudFormat value");
}

TriangleMesh read_mesh_from_memory(std::string_view bytes, const std::string& name, PointCloudFormat format,
                                   const ReadOptions& options) {
  switch (format) {
    case PointCloudFormat::ply: return detail::read_ply_mesh(bytes, name, options);
    case PointCloudFormat::off: return detail::read_off_mesh(bytes, name, options);
    case PointCloudFormat::obj: return detail::read_obj_mesh(bytes, name, options);
    case PointCloudFormat::xyz: break;
  }
  detail::fail(ErrorCode::parse, name + ": not a mesh format, expected .ply, .off or .obj");
}

ReadResult read_point_cloud(const std::string& path, const ReadOptions& options) {
  const PointCloudFormat format = format_from_path(path);
  if (format == PointCloudFormat::ply) return detail::read_ply_file(path, options);
  const detail::FileBytes bytes = detail::read_file_bytes(path);
  return read_point_cloud_from_memory(bytes.view(), path, format, options);
}

TriangleMesh read_mesh(const std::string& path, const ReadOptions& options) {
  const PointCloudFormat format = format_from_path(path);
  const detail::FileBytes bytes = detail::read_file_bytes(path);
  return read_mesh_from_memory(bytes.view(), path, format, options);
}

}  // namespace lfsrecon
