// Writers: point clouds as PLY (binary little endian or ascii, with normals and extra properties),
// triangle meshes as PLY (binary LE), OFF and OBJ. All output goes through write_file_atomically.
// Ascii numbers use the shortest round-trip form (std::to_chars), so text output reads back exactly.
// Inputs are validated first (Error(invalid_argument)); cost O(points + triangles); reentrant.
// Binary records are encoded in 256 KiB blocks; the next block is encoded on a TBB task (in the
// caller's arena) while the current one is written, so encoding overlaps the kernel's copy into the
// page cache. The bytes do not depend on the block size or on the thread count.
#include <algorithm>
#include <bit>
#include <charconv>
#include <cmath>
#include <cstring>
#include <limits>
#include <utility>
#include <vector>

#include <tbb/task_group.h>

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

/// Three values of T in file order (little endian): one copy on little-endian hosts.
template <typename T>
void put_array(unsigned char*& p, const T* v) {
  if constexpr (std::endian::native == std::endian::little) {
    std::memcpy(p, v, 3 * sizeof(T));
    p += 3 * sizeof(T);
  } else {
    for (int d = 0; d < 3; ++d) put(p, v[d]);
  }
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

/// Writes `count` records of `record` bytes: encode(first, last, dst) fills dst with records
/// [first, last) and returns the bytes it wrote. Block k is written while block k+1 is encoded on a
/// TBB task; in an arena with one thread the task runs in wait(), i.e. after the write (same bytes).
/// Two 256 KiB blocks stay within a core's L2, so the kernel copies from cache.
template <typename Encode>
void write_records(AtomicFileWriter& out, std::size_t count, std::size_t record, const Encode& encode) {
  if (count == 0) return;
  constexpr std::size_t kBlockBytes = std::size_t{256} << 10;
  const std::size_t per_block = std::max<std::size_t>(1, kBlockBytes / record);
  std::vector<unsigned char> buf[2] = {std::vector<unsigned char>(record * std::min(count, per_block)),
                                       std::vector<unsigned char>(count > per_block ? record * per_block : 0)};
  std::size_t len[2] = {encode(0, std::min(count, per_block), buf[0].data()), 0};
  int cur = 0;
  for (std::size_t start = 0; start < count; start += per_block, cur ^= 1) {
    const std::size_t next = start + per_block;
    tbb::task_group tasks;
    if (next < count)
      tasks.run([&, next, nxt = cur ^ 1] { len[nxt] = encode(next, std::min(count, next + per_block), buf[nxt].data()); });
    try {
      out.write(buf[cur].data(), len[cur]);
    } catch (...) {
      tasks.wait();  // the task uses this frame's buffers: let it finish before unwinding
      throw;
    }
    tasks.wait();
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
      // Blocks of records per writer call (one call per 36-byte record, an out-of-line buffered copy,
      // took most of the write's CPU time), encoded while the previous block is written.
      out.expect_size(header.size() + static_cast<std::uint64_t>(n) * record);
      // The encoder reads through local pointers (also what the task captures): stores through
      // unsigned char* may alias anything, so through `cloud` every vector's data pointer would be
      // reloaded after each store. (The loop is bound by reading the arrays from memory either way.)
      const double* xyz = cloud.xyz.data();
      const float* nrm = normals ? cloud.normals.data() : nullptr;
      std::vector<std::pair<PropertyType, const double*>> columns;
      for (const VertexProperty& pr : cloud.properties) columns.emplace_back(pr.type, pr.values.data());
      const std::pair<PropertyType, const double*>* col = columns.data();
      const std::size_t ncol = columns.size();
      write_records(out, n, record, [=](std::size_t first, std::size_t last, unsigned char* dst) {
        unsigned char* p = dst;
        for (std::size_t i = first; i < last; ++i) {
          put_array(p, xyz + 3 * i);
          if (nrm) put_array(p, nrm + 3 * i);
          for (std::size_t j = 0; j < ncol; ++j) put_property(p, col[j].first, col[j].second[i]);
        }
        return static_cast<std::size_t>(p - dst);
      });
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
      // Blocks of records, encoded while the previous block is written, as in write_point_cloud_ply.
      out.expect_size(header.size() + static_cast<std::uint64_t>(nv) * 24 + static_cast<std::uint64_t>(nt) * 13);
      const double* vertices = mesh.vertices.data();  // locals, not mesh.*: see write_point_cloud_ply
      const index_t* triangles = mesh.triangles.data();
      write_records(out, nv, 24, [=](std::size_t first, std::size_t last, unsigned char* dst) {
        unsigned char* p = dst;
        for (std::size_t i = first; i < last; ++i) put_array(p, vertices + 3 * i);
        return static_cast<std::size_t>(p - dst);
      });
      write_records(out, nt, 13, [=](std::size_t first, std::size_t last, unsigned char* dst) {
        unsigned char* p = dst;
        for (std::size_t t = first; t < last; ++t) {
          put(p, std::uint8_t{3});
          put_array(p, triangles + 3 * t);
        }
        return static_cast<std::size_t>(p - dst);
      });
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
