// Writers: point clouds as PLY (binary little endian or ascii, with normals and extra properties),
// triangle meshes as PLY (binary LE), OFF and OBJ. All output goes through write_file_atomically.
// Ascii numbers use the shortest round-trip form (std::to_chars), so text output reads back exactly.
// Inputs are validated first (Error(invalid_argument)); cost O(points + triangles); reentrant.
#include <algorithm>
#include <bit>
#include <charconv>
#include <cmath>
#include <cstring>
#include <limits>
#include <vector>

#include "io_detail.hpp"

namespace lfsrecon {
namespace detail {

std::string lower_extension(const std::string& path);  // point_cloud_io.cpp

namespace {

const char* ply_type_name(PropertyType t) {
  switch (t) {
    case PropertyType::i8: return "char";
    case PropertyType::u8: return "uchar";
    case PropertyType::i16: return "short";
    case PropertyType::u16: return "ushort";
    case PropertyType::i32: return "int";
    case PropertyType::u32: return "uint";
    case PropertyType::f32: return "float";
    case PropertyType::f64: return "double";
  }
  return "double";
}

std::size_t property_size(PropertyType t) {
  switch (t) {
    case PropertyType::i8: case PropertyType::u8: return 1;
    case PropertyType::i16: case PropertyType::u16: return 2;
    case PropertyType::i32: case PropertyType::u32: case PropertyType::f32: return 4;
    case PropertyType::f64: return 8;
  }
  return 8;
}

/// Rounds to nearest and clamps into T's range; NaN becomes 0.
template <typename T>
T to_integer(double v) {
  if (std::isnan(v)) return 0;
  const double r = std::round(v);
  if (r <= static_cast<double>(std::numeric_limits<T>::min())) return std::numeric_limits<T>::min();
  if (r >= static_cast<double>(std::numeric_limits<T>::max())) return std::numeric_limits<T>::max();
  return static_cast<T>(r);
}

template <typename T>
void put(unsigned char*& p, T v) {
  if constexpr (std::endian::native == std::endian::big && sizeof(T) > 1) {
    unsigned char b[sizeof(T)];
    std::memcpy(b, &v, sizeof v);
    std::reverse(b, b + sizeof(T));
    std::memcpy(p, b, sizeof v);
  } else {
    std::memcpy(p, &v, sizeof v);
  }
  p += sizeof(T);
}

void put_property(unsigned char*& p, PropertyType t, double v) {
  switch (t) {
    case PropertyType::i8: put(p, to_integer<std::int8_t>(v)); break;
    case PropertyType::u8: put(p, to_integer<std::uint8_t>(v)); break;
    case PropertyType::i16: put(p, to_integer<std::int16_t>(v)); break;
    case PropertyType::u16: put(p, to_integer<std::uint16_t>(v)); break;
    case PropertyType::i32: put(p, to_integer<std::int32_t>(v)); break;
    case PropertyType::u32: put(p, to_integer<std::uint32_t>(v)); break;
    case PropertyType::f32: put(p, static_cast<float>(v)); break;
    case PropertyType::f64: put(p, v); break;
  }
}

/// Appends a number in shortest round-trip form (plus a separator) to a text buffer.
struct TextLine {
  char buf[4096];
  std::size_t n = 0;
  std::string spill;  // only for lines with very many properties

  template <typename T>
  void num(T v, char sep) {
    if (n + 64 > sizeof buf) {
      spill.append(buf, n);
      n = 0;
    }
    const auto r = std::to_chars(buf + n, buf + sizeof buf - 1, v);
    n = static_cast<std::size_t>(r.ptr - buf);
    buf[n++] = sep;
  }
  void flush(AtomicFileWriter& out) {
    if (!spill.empty()) {
      out.write(spill);
      spill.clear();
    }
    out.write(buf, n);
    n = 0;
  }
};

void text_property(TextLine& line, PropertyType t, double v, char sep) {
  switch (t) {
    case PropertyType::i8: line.num(static_cast<int>(to_integer<std::int8_t>(v)), sep); break;
    case PropertyType::u8: line.num(static_cast<int>(to_integer<std::uint8_t>(v)), sep); break;
    case PropertyType::i16: line.num(static_cast<int>(to_integer<std::int16_t>(v)), sep); break;
    case PropertyType::u16: line.num(static_cast<int>(to_integer<std::uint16_t>(v)), sep); break;
    case PropertyType::i32: line.num(to_integer<std::int32_t>(v), sep); break;
    case PropertyType::u32: line.num(to_integer<std::uint32_t>(v), sep); break;
    case PropertyType::f32: line.num(static_cast<float>(v), sep); break;
    case PropertyType::f64: line.num(v, sep); break;
  }
}

void validate_cloud(const std::string& path, const PointCloud& c) {
  auto bad = [&](const std::string& why) { fail(ErrorCode::invalid_argument, "cannot write '" + path + "': " + why); };
  if (c.xyz.size() % 3 != 0) bad("xyz size is not a multiple of 3");
  if (!c.normals.empty() && c.normals.size() != c.xyz.size()) bad("normals size differs from xyz size");
  const std::size_t n = c.size();
  for (std::size_t i = 0; i < c.properties.size(); ++i) {
    const VertexProperty& p = c.properties[i];
    if (p.values.size() != n)
      bad("property '" + shown(p.name) + "' has " + std::to_string(p.values.size()) + " values for " + std::to_string(n) + " points");
    if (p.name.empty()) bad("a property has an empty name");
    for (char ch : p.name)
      if (static_cast<unsigned char>(ch) <= ' ' || static_cast<unsigned char>(ch) >= 0x7f)
        bad("property name '" + shown(p.name) + "' contains a blank or non-printable character");
    for (const char* reserved : {"x", "y", "z", "nx", "ny", "nz"})
      if (p.name == reserved) bad("property name '" + p.name + "' collides with a coordinate or normal");
    for (std::size_t j = 0; j < i; ++j)
      if (c.properties[j].name == p.name) bad("duplicate property name '" + shown(p.name) + "'");
  }
}

void validate_mesh(const std::string& path, const TriangleMesh& m) {
  auto bad = [&](const std::string& why) { fail(ErrorCode::invalid_argument, "cannot write '" + path + "': " + why); };
  if (m.vertices.size() % 3 != 0) bad("vertex array size is not a multiple of 3");
  if (m.triangles.size() % 3 != 0) bad("triangle array size is not a multiple of 3");
  const std::size_t nv = m.vertex_count();
  for (std::size_t i = 0; i < m.triangles.size(); ++i)
    if (m.triangles[i] >= nv)
      bad("triangle " + std::to_string(i / 3) + " uses vertex " + std::to_string(m.triangles[i]) + " of " + std::to_string(nv));
}

}  // namespace
}  // namespace detail

void write_point_cloud_ply(const std::string& path, const PointCloud& cloud, PlyEncoding encoding) {
  using namespace detail;
  validate_cloud(path, cloud);
  const std::size_t n = cloud.size();
  const bool normals = cloud.has_normals();
  std::string header = "ply\nformat ";
  header += encoding == PlyEncoding::ascii ? "ascii" : "binary_little_endian";
  header += " 1.0\ncomment written by lfsrecon\nelement vertex " + std::to_string(n) +
            "\nproperty double x\nproperty double y\nproperty double z\n";
  if (normals) header += "property float nx\nproperty float ny\nproperty float nz\n";
  std::size_t record = 24 + (normals ? 12 : 0);
  for (const VertexProperty& p : cloud.properties) {
    header += std::string("property ") + ply_type_name(p.type) + " " + p.name + "\n";
    record += property_size(p.type);
  }
  header += "end_header\n";
  write_file_atomically(path, [&](AtomicFileWriter& out) {
    out.write(header);
    if (encoding == PlyEncoding::binary_little_endian) {
      // Records are encoded a block at a time and handed to the writer in one call: one call per
      // 36-byte record (an out-of-line buffered copy) took most of the write's CPU time.
      constexpr std::size_t kBlock = 1024;
      std::vector<unsigned char> buf(record * kBlock);
      for (std::size_t start = 0; start < n; start += kBlock) {
        const std::size_t end = std::min(n, start + kBlock);
        unsigned char* p = buf.data();
        for (std::size_t i = start; i < end; ++i) {
          for (int d = 0; d < 3; ++d) put(p, cloud.xyz[3 * i + d]);
          if (normals)
            for (int d = 0; d < 3; ++d) put(p, cloud.normals[3 * i + d]);
          for (const VertexProperty& pr : cloud.properties) put_property(p, pr.type, pr.values[i]);
        }
        out.write(buf.data(), static_cast<std::size_t>(p - buf.data()));
      }
      return;
    }
    TextLine line;
    const std::size_t np = cloud.properties.size();
    for (std::size_t i = 0; i < n; ++i) {
      for (int d = 0; d < 3; ++d) line.num(cloud.xyz[3 * i + d], d == 2 && !normals && np == 0 ? '\n' : ' ');
      if (normals)
        for (int d = 0; d < 3; ++d) line.num(cloud.normals[3 * i + d], d == 2 && np == 0 ? '\n' : ' ');
      for (std::size_t j = 0; j < np; ++j)
        text_property(line, cloud.properties[j].type, cloud.properties[j].values[i], j + 1 == np ? '\n' : ' ');
      if (line.n > sizeof line.buf / 2 || !line.spill.empty()) line.flush(out);
    }
    line.flush(out);
  });
}

void write_mesh(const std::string& path, const TriangleMesh& mesh) {
  using namespace detail;
  validate_mesh(path, mesh);
  const std::string ext = lower_extension(path);
  const std::size_t nv = mesh.vertex_count(), nt = mesh.triangle_count();
  if (ext == "ply") {
    const bool fits_int = nv <= static_cast<std::size_t>(std::numeric_limits<std::int32_t>::max());
    const std::string header = "ply\nformat binary_little_endian 1.0\ncomment written by lfsrecon\nelement vertex " +
                               std::to_string(nv) + "\nproperty double x\nproperty double y\nproperty double z\nelement face " +
                               std::to_string(nt) + "\nproperty list uchar " + (fits_int ? "int" : "uint") +
                               " vertex_indices\nend_header\n";
    write_file_atomically(path, [&](AtomicFileWriter& out) {
      out.write(header);
      // A block of records per writer call, as in write_point_cloud_ply.
      constexpr std::size_t kBlock = 1024;
      std::vector<unsigned char> buf(24 * kBlock);
      for (std::size_t start = 0; start < nv; start += kBlock) {
        unsigned char* p = buf.data();
        for (std::size_t i = start; i < std::min(nv, start + kBlock); ++i)
          for (int d = 0; d < 3; ++d) put(p, mesh.vertices[3 * i + d]);
        out.write(buf.data(), static_cast<std::size_t>(p - buf.data()));
      }
      for (std::size_t start = 0; start < nt; start += kBlock) {
        unsigned char* p = buf.data();
        for (std::size_t t = start; t < std::min(nt, start + kBlock); ++t) {
          put(p, std::uint8_t{3});
          for (int d = 0; d < 3; ++d) put(p, mesh.triangles[3 * t + d]);
        }
        out.write(buf.data(), static_cast<std::size_t>(p - buf.data()));
      }
    });
    return;
  }
  if (ext != "off" && ext != "obj")
    fail(ErrorCode::invalid_argument, "cannot write '" + path + "': unknown mesh extension, expected .ply, .off or .obj");
  const bool off = ext == "off";
  write_file_atomically(path, [&](AtomicFileWriter& out) {
    out.write(off ? "OFF\n" + std::to_string(nv) + " " + std::to_string(nt) + " 0\n" : std::string("# written by lfsrecon\n"));
    TextLine line;
    for (std::size_t i = 0; i < nv; ++i) {
      if (!off) line.buf[line.n++] = 'v', line.buf[line.n++] = ' ';
      for (int d = 0; d < 3; ++d) line.num(mesh.vertices[3 * i + d], d == 2 ? '\n' : ' ');
      if (line.n > sizeof line.buf / 2) line.flush(out);
    }
    for (std::size_t t = 0; t < nt; ++t) {
      line.buf[line.n++] = off ? '3' : 'f';
      line.buf[line.n++] = ' ';
      for (int d = 0; d < 3; ++d) line.num(mesh.triangles[3 * t + d] + (off ? 0u : 1u), d == 2 ? '\n' : ' ');
      if (line.n > sizeof line.buf / 2) line.flush(out);
    }
    line.flush(out);
  });
}

}  // namespace lfsrecon
