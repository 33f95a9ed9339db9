// Line-based readers: XYZ (x y z [nx ny nz] per line), OFF (and its C/N/ST variants) and OBJ (v/f).
// Lines end in LF or CRLF, '#' starts a comment, blank lines are ignored, a UTF-8 BOM is skipped.
// Numbers are parsed with std::from_chars; every malformed token is Error(parse) naming the file,
// the 1-based line and what was expected. Counts announced by OFF headers are checked against the
// remaining bytes before reserving memory. Cost O(file size), one thread; no per-point allocation.
#include <cmath>
#include <string>

#include "io_detail.hpp"

namespace lfsrecon::detail {
namespace {

std::string at_line(const std::string& name, std::uint64_t line) { return name + ": line " + std::to_string(line) + ": "; }

const char* axis_name(int k) {
  static const char* names[] = {"x", "y", "z", "nx", "ny", "nz"};
  return k < 6 ? names[k] : "extra column";
}

/// Next line holding a token after comment removal; false at end of file.
bool next_significant(LineReader& lr, std::string_view& line) {
  while (lr.next(line)) {
    line = strip_comment(line);
    Tokens t{line};
    std::string_view tok;
    if (t.next(tok)) return true;
  }
  return false;
}

// ---------------------------------------------------------------------------------------------
// OFF

struct OffHeader {
  bool normals = false;
  std::uint64_t nv = 0, nf = 0;
};

OffHeader parse_off_header(LineReader& lr, const std::string& name, const ReadOptions& options) {
  std::string_view line;
  if (!next_significant(lr, line)) fail(ErrorCode::parse, name + ": empty file, expected an 'OFF' header");
  Tokens t{line};
  std::string_view kw;
  t.next(kw);
  OffHeader h;
  std::uint64_t dummy;
  if (kw.size() >= 3 && kw.substr(kw.size() - 3) == "OFF") {
    std::string_view prefix = kw.substr(0, kw.size() - 3);
    if (prefix.substr(0, 2) == "ST") prefix.remove_prefix(2);
    if (!prefix.empty() && prefix[0] == 'C') prefix.remove_prefix(1);
    if (!prefix.empty() && prefix[0] == 'N') { h.normals = true; prefix.remove_prefix(1); }
    if (!prefix.empty() && (prefix[0] == '4' || prefix[0] == 'n'))
      fail(ErrorCode::parse, at_line(name, lr.line) + "'" + shown(kw) + "' (not 3-dimensional) is not supported, expected OFF, COFF, NOFF or STOFF");
    if (!prefix.empty())
      fail(ErrorCode::parse, at_line(name, lr.line) + "expected an OFF header keyword (OFF, COFF, NOFF, STOFF), found '" + shown(kw) + "'");
    if (t.empty()) {
      if (!next_significant(lr, line))
        fail(ErrorCode::parse, at_line(name, lr.line) + "expected the vertex and face counts, found end of file");
      t = Tokens{line};
    }
  } else if (parse_u64(kw, dummy)) {
    t = Tokens{line};  // the keyword is optional: this line already holds the counts
  } else {
    fail(ErrorCode::parse, at_line(name, lr.line) + "expected an 'OFF' header, found '" + shown(kw) + "'");
  }
  std::string_view a, b;
  if (!t.next(a) || !t.next(b) || !parse_u64(a, h.nv) || !parse_u64(b, h.nf))
    fail(ErrorCode::parse, at_line(name, lr.line) + "expected '<vertex count> <face count> [<edge count>]'");
  check_point_limit(name, h.nv, options);
  // A vertex line needs at least 6 bytes ("0 0 0\n"), a face line at least 2 ("0\n").
  const std::uint64_t rest = lr.remaining();
  if (h.nv > rest / 6 + 1 || h.nf > rest / 2 + 1 || h.nv * 6 + h.nf * 2 > rest + 8)
    fail(ErrorCode::parse, at_line(name, lr.line) + "file truncated: the header announces " + std::to_string(h.nv) +
                               " vertices and " + std::to_string(h.nf) + " faces, more than the remaining " +
                               std::to_string(rest) + " bytes can hold");
  return h;
}

/// Reads the vertex lines; calls add(index, xyz, normal).
template <typename Add>
void off_vertices(LineReader& lr, const OffHeader& h, const std::string& name, Add&& add) {
  std::string_view line, tok;
  const int need = h.normals ? 6 : 3;
  double v[6] = {0, 0, 0, 0, 0, 0};
  for (std::uint64_t i = 0; i < h.nv; ++i) {
    if (!next_significant(lr, line))
      fail(ErrorCode::parse, at_line(name, lr.line) + "expected vertex " + std::to_string(i) + " of " + std::to_string(h.nv) +
                                 ", found end of file (the header announces more vertices than the file holds)");
    Tokens t{line};
    for (int k = 0; k < need; ++k) {
      const bool have = t.next(tok);
      if (!have || !parse_double(tok, v[k]))
        fail(ErrorCode::parse, at_line(name, lr.line) + "expected a number for " + axis_name(k) + " of vertex " +
                                   std::to_string(i) + ", found " + (have ? quoted(tok) : std::string("end of line")));
    }
    add(i, v, v + 3);
  }
}

/// Reads the face lines; on_face(face index, poly) with validated integer indices.
template <typename OnFace>
void off_faces(LineReader& lr, const OffHeader& h, const std::string& name, bool check_range, OnFace&& on_face) {
  std::string_view line, tok;
  std::vector<index_t> poly;
  for (std::uint64_t i = 0; i < h.nf; ++i) {
    if (!next_significant(lr, line))
      fail(ErrorCode::parse, at_line(name, lr.line) + "expected face " + std::to_string(i) + " of " + std::to_string(h.nf) +
                                 ", found end of file (the header announces more faces than the file holds)");
    Tokens t{line};
    std::uint64_t k;
    t.next(tok);
    if (!parse_u64(tok, k))
      fail(ErrorCode::parse, at_line(name, lr.line) + "expected the vertex count of face " + std::to_string(i) + ", found '" +
                                 shown(tok) + "'");
    if (k > line.size())
      fail(ErrorCode::parse, at_line(name, lr.line) + "face " + std::to_string(i) + " announces " + std::to_string(k) +
                                 " vertices, more than the line holds");
    poly.clear();
    for (std::uint64_t j = 0; j < k; ++j) {
      std::uint64_t idx;
      const bool have = t.next(tok);
      if (!have || !parse_u64(tok, idx) || (check_range && idx >= h.nv))
        fail(ErrorCode::parse, at_line(name, lr.line) + "expected a vertex index below " + std::to_string(h.nv) + " in face " +
                                   std::to_string(i) + ", found " + (have ? quoted(tok) : std::string("end of line")));
      poly.push_back(static_cast<index_t>(idx));
    }
    on_face(i, poly);
  }
}

}  // namespace

ReadResult read_xyz_points(std::string_view bytes, const std::string& name, const ReadOptions& options) {
  LineReader lr(strip_bom(bytes));
  CloudBuilder cb;
  std::string_view line, tok;
  int columns = -1;
  std::uint64_t columns_line = 0, element = 0;
  bool first_data = true;
  double v[6] = {0, 0, 0, 0, 0, 0};
  while (lr.next(line)) {
    Tokens t{strip_comment(line), ','};
    int n = 0;
    std::string_view first_tok;
    while (t.next(tok)) {
      double d;
      if (!parse_double(tok, d))
        fail(ErrorCode::parse, at_line(name, lr.line) + "expected a number for " + axis_name(n) + " of point " +
                                   std::to_string(element) + ", found '" + shown(tok) + "'");
      if (n < 6) v[n] = d;
      if (n == 0) first_tok = tok;
      if (n < 1000000) ++n;
    }
    if (n == 0) continue;
    std::uint64_t count;
    if (first_data && n == 1 && parse_u64(first_tok, count)) {  // .pts files start with the point count
      first_data = false;
      continue;
    }
    first_data = false;
    if (columns < 0) {
      if (n < 3)
        fail(ErrorCode::parse, at_line(name, lr.line) + "expected at least 3 numbers (x y z) for point " +
                                   std::to_string(element) + ", found " + std::to_string(n));
      columns = n;
      columns_line = lr.line;
      cb.with_normals = n == 6;
    } else if (n != columns) {
      fail(ErrorCode::parse, at_line(name, lr.line) + "expected " + std::to_string(columns) + " numbers for point " +
                                 std::to_string(element) + " (as on line " + std::to_string(columns_line) + "), found " +
                                 std::to_string(n));
    }
    if (options.max_points != 0 && element + 1 > options.max_points) check_point_limit(name, element + 1, options);
    cb.add(element, v, v + 3);
    ++element;
  }
  check_point_limit(name, element, options);
  return std::move(cb.result);
}

ReadResult read_off_points(std::string_view bytes, const std::string& name, const ReadOptions& options) {
  LineReader lr(strip_bom(bytes));
  const OffHeader h = parse_off_header(lr, name, options);
  CloudBuilder cb;
  cb.with_normals = h.normals;
  cb.result.cloud.xyz.reserve(3 * static_cast<std::size_t>(h.nv));
  cb.result.source_index.reserve(static_cast<std::size_t>(h.nv));
  off_vertices(lr, h, name, [&](std::uint64_t i, const double* x, const double* n) { cb.add(i, x, n); });
  off_faces(lr, h, name, false, [](std::uint64_t, const std::vector<index_t>&) {});
  cb.result.faces_skipped = static_cast<std::size_t>(h.nf);
  return std::move(cb.result);
}

TriangleMesh read_off_mesh(std::string_view bytes, const std::string& name, const ReadOptions& options) {
  LineReader lr(strip_bom(bytes));
  const OffHeader h = parse_off_header(lr, name, options);
  TriangleMesh m;
  m.vertices.reserve(3 * static_cast<std::size_t>(h.nv));
  off_vertices(lr, h, name, [&](std::uint64_t i, const double* x, const double*) {
    if (!(std::isfinite(x[0]) && std::isfinite(x[1]) && std::isfinite(x[2])))
      fail(ErrorCode::parse, at_line(name, lr.line) + "vertex " + std::to_string(i) + " has a non-finite coordinate");
    m.vertices.insert(m.vertices.end(), {x[0], x[1], x[2]});
  });
  off_faces(lr, h, name, true, [&](std::uint64_t, const std::vector<index_t>& poly) { fan_triangulate(poly, m.triangles); });
  return m;
}

namespace {

/// Walks an OBJ file: on_vertex(index, xyz) for `v` lines, on_face(tokens after 'f') for `f` lines.
template <typename OnVertex, typename OnFace>
void walk_obj(std::string_view bytes, const std::string& name, const ReadOptions& options, OnVertex&& on_vertex,
              OnFace&& on_face) {
  LineReader lr(strip_bom(bytes));
  std::string_view line, tok;
  std::uint64_t element = 0;
  while (lr.next(line)) {
    Tokens t{strip_comment(line)};
    if (!t.next(tok)) continue;
    if (tok == "v") {
      double v[3];
      for (int k = 0; k < 3; ++k) {
        const bool have = t.next(tok);
        if (!have || !parse_double(tok, v[k]))
          fail(ErrorCode::parse, at_line(name, lr.line) + "expected a number for " + axis_name(k) + " of vertex " +
                                     std::to_string(element) + ", found " + (have ? quoted(tok) : std::string("end of line")));
      }
      if (options.max_points != 0 && element + 1 > options.max_points) check_point_limit(name, element + 1, options);
      on_vertex(element, v, lr.line);
      ++element;
    } else if (tok == "f") {
      on_face(t, element, lr.line);
    }
  }
  check_point_limit(name, element, options);
}

}  // namespace

ReadResult read_obj_points(std::string_view bytes, const std::string& name, const ReadOptions& options) {
  CloudBuilder cb;
  walk_obj(
      bytes, name, options, [&](std::uint64_t i, const double* v, std::uint64_t) { cb.add(i, v[0], v[1], v[2]); },
      [&](Tokens&, std::uint64_t, std::uint64_t) { ++cb.result.faces_skipped; });
  return std::move(cb.result);
}

TriangleMesh read_obj_mesh(std::string_view bytes, const std::string& name, const ReadOptions& options) {
  TriangleMesh m;
  std::vector<index_t> poly;
  // OBJ allows references to vertices defined later: those are checked once all vertices are known.
  std::vector<std::pair<std::uint64_t, std::int64_t>> forward;  // (line, resolved index)
  walk_obj(
      bytes, name, options,
      [&](std::uint64_t i, const double* v, std::uint64_t line) {
        if (!(std::isfinite(v[0]) && std::isfinite(v[1]) && std::isfinite(v[2])))
          fail(ErrorCode::parse, at_line(name, line) + "vertex " + std::to_string(i) + " has a non-finite coordinate");
        m.vertices.insert(m.vertices.end(), {v[0], v[1], v[2]});
      },
      [&](Tokens& t, std::uint64_t vertices_so_far, std::uint64_t line) {
        poly.clear();
        std::string_view tok;
        while (t.next(tok)) {
          const std::string_view head = tok.substr(0, tok.find('/'));
          std::int64_t idx;
          if (!parse_i64(head, idx) || idx == 0 || idx > 0xFFFFFFFFll)
            fail(ErrorCode::parse, at_line(name, line) +
                                       "expected a vertex reference (1-based index, or negative relative) in face, found '" +
                                       shown(tok) + "'");
          const std::int64_t resolved = idx > 0 ? idx - 1 : static_cast<std::int64_t>(vertices_so_far) + idx;
          if (resolved < 0)
            fail(ErrorCode::parse, at_line(name, line) + "relative vertex reference '" + shown(tok) +
                                       "' points before the first vertex");
          if (resolved >= static_cast<std::int64_t>(vertices_so_far)) forward.emplace_back(line, resolved);
          poly.push_back(static_cast<index_t>(resolved));
        }
        fan_triangulate(poly, m.triangles);
      });
  const auto nv = static_cast<std::int64_t>(m.vertex_count());
  for (const auto& [line, idx] : forward)
    if (idx >= nv)
      fail(ErrorCode::parse, at_line(name, line) + "vertex reference " + std::to_string(idx + 1) + " exceeds the " +
                                 std::to_string(nv) + " vertices of the file");
  return m;
}

}  // namespace lfsrecon::detail
