// PLY reader (ascii, binary_little_endian, binary_big_endian) for point clouds and triangle meshes.
// The header is parsed into elements/properties; for binary files the minimum size of every element
// (fixed part + list counts) is checked against the bytes that follow the header before anything is
// allocated, so a lying header costs nothing. Vertex decoding has tight loops specialised for
// float/double xyz (+ float normals) at fixed offsets, with an SSE2 kernel for the common
// `float x y z nx ny nz` record; other layouts go through a per-property switch.
// Lists (faces etc.) are walked with bounds checks on every count. Cost O(file size), one thread.
#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <bit>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <limits>
#include <optional>
#include <type_traits>
#include <unordered_set>

#if defined(__SSE2__)
#include <emmintrin.h>
#endif

#include "io_detail.hpp"

namespace lfsrecon::detail {
namespace {

enum class PlyType : unsigned char { i8, u8, i16, u16, i32, u32, f32, f64 };

std::size_t type_size(PlyType t) {
  switch (t) {
    case PlyType::i8: case PlyType::u8: return 1;
    case PlyType::i16: case PlyType::u16: return 2;
    case PlyType::i32: case PlyType::u32: case PlyType::f32: return 4;
    case PlyType::f64: return 8;
  }
  return 1;
}

bool is_integer(PlyType t) { return t != PlyType::f32 && t != PlyType::f64; }

std::optional<PlyType> parse_type(std::string_view s) {
  if (s == "char" || s == "int8") return PlyType::i8;
  if (s == "uchar" || s == "uint8") return PlyType::u8;
  if (s == "short" || s == "int16") return PlyType::i16;
  if (s == "ushort" || s == "uint16") return PlyType::u16;
  if (s == "int" || s == "int32") return PlyType::i32;
  if (s == "uint" || s == "uint32") return PlyType::u32;
  if (s == "float" || s == "float32") return PlyType::f32;
  if (s == "double" || s == "float64") return PlyType::f64;
  return std::nullopt;
}

PropertyType to_property_type(PlyType t) { return static_cast<PropertyType>(static_cast<unsigned char>(t)); }

enum class Encoding { ascii, little, big };

struct Property {
  std::string name;
  bool is_list = false;
  PlyType type = PlyType::f32;        // scalar type, or the list's item type
  PlyType count_type = PlyType::u8;   // list count type
};

struct Element {
  std::string name;
  std::uint64_t count = 0;
  std::vector<Property> props;
  bool has_lists = false;
  std::size_t fixed_size = 0;  // bytes of scalars + list counts (the minimum record size)
};

struct Header {
  Encoding encoding = Encoding::ascii;
  std::vector<Element> elements;
  std::size_t body_offset = 0;
  std::uint64_t lines = 0;  // header lines, so ascii body lines continue the numbering
};

Header parse_header(std::string_view bytes, const std::string& name) {
  const std::size_t bom = bytes.size() - strip_bom(bytes).size();
  LineReader lines(bytes.substr(bom));
  Header h;
  std::string_view line;
  auto where = [&] { return name + ": line " + std::to_string(lines.line) + ": "; };
  if (bytes.empty()) fail(ErrorCode::parse, name + ": empty file, expected a PLY header starting with 'ply'");
  if (!lines.next(line) || line != "ply")
    fail(ErrorCode::parse, name + ": line 1: expected 'ply' (not a PLY file), found " + found_text(line, false));
  bool have_format = false, ended = false;
  std::unordered_set<std::string> names;  // property names of the current element
  std::size_t names_of = 0;               // which element `names` belongs to (1-based count)
  while (lines.next(line)) {
    Tokens tok{line};
    std::string_view kw;
    if (!tok.next(kw)) continue;
    if (kw == "comment" || kw == "obj_info") continue;
    if (kw == "end_header") {
      if (!tok.empty()) fail(ErrorCode::parse, where() + "unexpected text after 'end_header'");
      ended = true;
      break;
    }
    if (kw == "format") {
      std::string_view enc, ver;
      if (!tok.next(enc) || !tok.next(ver))
        fail(ErrorCode::parse, where() + "expected 'format <ascii|binary_little_endian|binary_big_endian> 1.0'");
      if (enc == "ascii") h.encoding = Encoding::ascii;
      else if (enc == "binary_little_endian") h.encoding = Encoding::little;
      else if (enc == "binary_big_endian") h.encoding = Encoding::big;
      else
        fail(ErrorCode::parse, where() + "unknown format '" + shown(enc) +
                                   "', expected ascii, binary_little_endian or binary_big_endian");
      if (ver != "1.0" && ver != "1") fail(ErrorCode::parse, where() + "unsupported PLY version '" + shown(ver) + "', expected 1.0");
      have_format = true;
      continue;
    }
    if (kw == "element") {
      std::string_view ename, count;
      Element e;
      if (!tok.next(ename) || !tok.next(count) || !parse_u64(count, e.count) || !tok.empty())
        fail(ErrorCode::parse, where() + "expected 'element <name> <non-negative count>'");
      e.name = std::string(ename);
      h.elements.push_back(std::move(e));
      continue;
    }
    if (kw == "property") {
      if (h.elements.empty()) fail(ErrorCode::parse, where() + "'property' before any 'element'");
      Element& e = h.elements.back();
      Property p;
      std::string_view t1, pname;
      if (!tok.next(t1)) fail(ErrorCode::parse, where() + "expected 'property <type> <name>'");
      if (t1 == "list") {
        std::string_view ct, it;
        if (!tok.next(ct) || !tok.next(it) || !tok.next(pname) || !tok.empty())
          fail(ErrorCode::parse, where() + "expected 'property list <count type> <item type> <name>'");
        const auto c = parse_type(ct);
        const auto i = parse_type(it);
        if (!c || !is_integer(*c))
          fail(ErrorCode::parse, where() + "expected an integer list count type, found '" + shown(ct) + "'");
        if (!i) fail(ErrorCode::parse, where() + "unknown property type '" + shown(it) + "'");
        p.is_list = true;
        p.count_type = *c;
        p.type = *i;
        e.has_lists = true;
        e.fixed_size += type_size(*c);
      } else {
        if (!tok.next(pname) || !tok.empty()) fail(ErrorCode::parse, where() + "expected 'property <type> <name>'");
        const auto t = parse_type(t1);
        if (!t) fail(ErrorCode::parse, where() + "unknown property type '" + shown(t1) + "'");
        p.type = *t;
        e.fixed_size += type_size(*t);
      }
      p.name = std::string(pname);
      // A set, not a scan: a hostile header with millions of properties must stay linear.
      if (h.elements.size() != names_of) {
        names.clear();
        names_of = h.elements.size();
      }
      if (!names.insert(p.name).second)
        fail(ErrorCode::parse, where() + "duplicate property '" + shown(p.name) + "' in element '" + shown(e.name) + "'");
      e.props.push_back(std::move(p));
      continue;
    }
    fail(ErrorCode::parse, where() + "unknown header keyword '" + shown(kw) + "'");
  }
  if (!ended) fail(ErrorCode::parse, name + ": header has no 'end_header' line (file truncated or not PLY)");
  if (!have_format) fail(ErrorCode::parse, name + ": header has no 'format' line");
  h.body_offset = bom + static_cast<std::size_t>(lines.p - (bytes.data() + bom));
  h.lines = lines.line;
  return h;
}

// ---------------------------------------------------------------------------------------------
// Binary scalar access.

template <typename T>
T load(const unsigned char* p, bool swap) {
  using U = std::conditional_t<sizeof(T) == 1, std::uint8_t,
            std::conditional_t<sizeof(T) == 2, std::uint16_t, std::conditional_t<sizeof(T) == 4, std::uint32_t, std::uint64_t>>>;
  U u;
  std::memcpy(&u, p, sizeof u);
  if (swap) {
    if constexpr (sizeof(T) == 2) u = static_cast<U>(__builtin_bswap16(u));
    else if constexpr (sizeof(T) == 4) u = __builtin_bswap32(u);
    else if constexpr (sizeof(T) == 8) u = __builtin_bswap64(u);
  }
  T v;
  std::memcpy(&v, &u, sizeof v);
  return v;
}

double load_as_double(const unsigned char* p, PlyType t, bool swap) {
  switch (t) {
    case PlyType::i8: return load<std::int8_t>(p, swap);
    case PlyType::u8: return load<std::uint8_t>(p, swap);
    case PlyType::i16: return load<std::int16_t>(p, swap);
    case PlyType::u16: return load<std::uint16_t>(p, swap);
    case PlyType::i32: return load<std::int32_t>(p, swap);
    case PlyType::u32: return load<std::uint32_t>(p, swap);
    case PlyType::f32: return static_cast<double>(load<float>(p, swap));
    case PlyType::f64: return load<double>(p, swap);
  }
  return 0;
}

/// Integer list count; false if negative.
bool load_count(const unsigned char* p, PlyType t, bool swap, std::uint64_t& out) {
  switch (t) {
    case PlyType::i8: { const auto v = load<std::int8_t>(p, swap); if (v < 0) return false; out = static_cast<std::uint64_t>(v); return true; }
    case PlyType::u8: out = load<std::uint8_t>(p, swap); return true;
    case PlyType::i16: { const auto v = load<std::int16_t>(p, swap); if (v < 0) return false; out = static_cast<std::uint64_t>(v); return true; }
    case PlyType::u16: out = load<std::uint16_t>(p, swap); return true;
    case PlyType::i32: { const auto v = load<std::int32_t>(p, swap); if (v < 0) return false; out = static_cast<std::uint64_t>(v); return true; }
    case PlyType::u32: out = load<std::uint32_t>(p, swap); return true;
    default: return false;
  }
}

// ---------------------------------------------------------------------------------------------
// What we extract from the vertex element.

struct VertexLayout {
  int x = -1, y = -1, z = -1, nx = -1, ny = -1, nz = -1;  // property indices
  std::vector<int> extras;                                  // scalar properties kept as VertexProperty
};

VertexLayout vertex_layout(const Element& e, const std::string& name, bool want_extras) {
  VertexLayout L;
  for (std::size_t i = 0; i < e.props.size(); ++i) {
    const Property& p = e.props[i];
    const int ii = static_cast<int>(i);
    if (p.is_list) continue;
    if (p.name == "x") L.x = ii;
    else if (p.name == "y") L.y = ii;
    else if (p.name == "z") L.z = ii;
    else if (p.name == "nx" || p.name == "normal_x") L.nx = ii;
    else if (p.name == "ny" || p.name == "normal_y") L.ny = ii;
    else if (p.name == "nz" || p.name == "normal_z") L.nz = ii;
    else if (want_extras) L.extras.push_back(ii);
  }
  for (const auto& [idx, axis] : {std::pair{L.x, "x"}, std::pair{L.y, "y"}, std::pair{L.z, "z"}})
    if (idx < 0) fail(ErrorCode::parse, name + ": element 'vertex' has no scalar property '" + std::string(axis) + "'");
  if (L.nx < 0 || L.ny < 0 || L.nz < 0) {
    // Partial normals are not normals: keep whichever exist as ordinary properties.
    for (int* n : {&L.nx, &L.ny, &L.nz})
      if (*n >= 0) {
        if (want_extras) L.extras.push_back(*n);
        *n = -1;
      }
    std::sort(L.extras.begin(), L.extras.end());
  }
  return L;
}

const Element* find_element(const Header& h, std::string_view n) {
  for (const Element& e : h.elements)
    if (e.name == n) return &e;
  return nullptr;
}

std::string plural_elem(const Element& e) { return quoted(e.name); }

// ---------------------------------------------------------------------------------------------
// Binary body.

struct BinaryBody {
  const unsigned char* begin;
  const unsigned char* end;
  bool swap;
  const std::string& name;
};

/// Refuses a header whose elements cannot fit in the bytes after it (before any allocation).
void check_binary_size(const Header& h, std::uint64_t avail, const std::string& name) {
  std::uint64_t used = 0;
  for (const Element& e : h.elements) {
    std::uint64_t bytes = 0;
    if (e.fixed_size == 0) continue;
    const bool overflow = __builtin_mul_overflow(e.count, static_cast<std::uint64_t>(e.fixed_size), &bytes);
    if (overflow || bytes > avail - used) {
      const std::uint64_t first_missing = (avail - used) / e.fixed_size;
      fail(ErrorCode::parse, name + ": " + shown(e.name) + " " + std::to_string(first_missing) +
                                 ": file truncated: the header announces " + std::to_string(e.count) + " " +
                                 plural_elem(e) + " elements of " + (e.has_lists ? "at least " : "") +
                                 std::to_string(e.fixed_size) + " bytes, but only " + std::to_string(avail - used) +
                                 " bytes of data remain");
    }
    used += bytes;
  }
}

/// Walks one record with list properties from `p`; calls on_scalar(prop index, ptr) and
/// on_list(prop index, count, items ptr). Returns the pointer after the record.
template <typename OnScalar, typename OnList>
const unsigned char* walk_record(const Element& e, std::uint64_t index, const unsigned char* p, const BinaryBody& b,
                                 OnScalar&& on_scalar, OnList&& on_list) {
  for (std::size_t k = 0; k < e.props.size(); ++k) {
    const Property& pr = e.props[k];
    const std::size_t remaining = static_cast<std::size_t>(b.end - p);
    if (!pr.is_list) {
      const std::size_t s = type_size(pr.type);
      if (remaining < s)
        fail(ErrorCode::parse, b.name + ": " + shown(e.name) + " " + std::to_string(index) + ": file ends inside property '" +
                                   shown(pr.name) + "' (truncated data)");
      on_scalar(k, p);
      p += s;
      continue;
    }
    const std::size_t cs = type_size(pr.count_type);
    if (remaining < cs)
      fail(ErrorCode::parse, b.name + ": " + shown(e.name) + " " + std::to_string(index) +
                                 ": file ends before the count of list '" + shown(pr.name) + "' (truncated data)");
    std::uint64_t n = 0;
    if (!load_count(p, pr.count_type, b.swap, n))
      fail(ErrorCode::parse, b.name + ": " + shown(e.name) + " " + std::to_string(index) + ": negative count for list '" +
                                 shown(pr.name) + "'");
    p += cs;
    const std::uint64_t item = type_size(pr.type);
    if (n > (remaining - cs) / item)
      fail(ErrorCode::parse, b.name + ": " + shown(e.name) + " " + std::to_string(index) + ": list '" + shown(pr.name) +
                                 "' announces " + std::to_string(n) + " items but only " + std::to_string(remaining - cs) +
                                 " bytes remain (bad list count or truncated data)");
    on_list(k, n, p);
    p += n * item;
  }
  return p;
}

/// Fails unless the `e.count` fixed-size records of `e` fit between p and the end of the body.
/// check_binary_size alone cannot promise it: it counts list elements at their minimum size, so
/// after a list element the remaining bytes must be checked again (found by fuzz_read_ply).
void require_fixed_records(const Element& e, const unsigned char* p, const BinaryBody& b) {
  const std::uint64_t remaining = p <= b.end ? static_cast<std::uint64_t>(b.end - p) : 0;
  std::uint64_t bytes = 0;
  if (__builtin_mul_overflow(e.count, static_cast<std::uint64_t>(e.fixed_size), &bytes) || bytes > remaining) {
    const std::uint64_t first_missing = e.fixed_size ? remaining / e.fixed_size : 0;
    fail(ErrorCode::parse, b.name + ": " + shown(e.name) + " " + std::to_string(first_missing) +
                               ": file truncated: the header announces " + std::to_string(e.count) + " " + plural_elem(e) +
                               " elements of " + std::to_string(e.fixed_size) + " bytes, but only " +
                               std::to_string(remaining) + " bytes of data remain");
  }
}

const unsigned char* skip_element(const Element& e, const unsigned char* p, const BinaryBody& b) {
  if (!e.has_lists) {
    require_fixed_records(e, p, b);
    return p + e.count * e.fixed_size;
  }
  for (std::uint64_t i = 0; i < e.count; ++i)
    p = walk_record(e, i, p, b, [](std::size_t, const unsigned char*) {},
                    [](std::size_t, std::uint64_t, const unsigned char*) {});
  return p;
}

struct Offsets {
  std::size_t x, y, z, nx, ny, nz;
};

#if defined(__SSE2__)
/// Records ahead of the one being decoded whose output lines are requested from memory: the output
/// (44 bytes a point, 44 MB for the benchmark's 1M points) is written with ordinary stores, each line
/// first read from memory; asking for them ~1000 records (~44 KiB) early lets that traffic overlap
/// the decoding. Measured on the benchmark's file (shared, loaded machine): no prefetch 19 ms median,
/// 1024 14 ms; 512 and 2048 within the noise of 1024.
constexpr std::size_t kOutputPrefetch = 1024;

/// The scanner layout `float x y z nx ny nz` (24-byte records, native byte order), four records per
/// step: six 16-byte loads are shuffled into the twelve coordinates and the twelve normal
/// components, the coordinates widened two at a time. The scalar loop costs ~35 instructions a
/// point, which the memory traffic of the output cannot hide; this costs ~12. Stores everything,
/// kept or not; returns whether a coordinate of the m records is NaN/Inf (the caller redoes those).
/// `ahead`: the outputs of the kOutputPrefetch records after these lie inside the vectors' capacity.
bool decode_xyzn_f32_sse2(const unsigned char* in, std::size_t m, double* xd, float* nd, std::uint64_t* sd,
                          std::uint64_t first, bool ahead) {
  const __m128i exp = _mm_set1_epi32(0x7f800000);
  __m128i bad = _mm_setzero_si128();
  __m128i idx = _mm_set_epi64x(static_cast<long long>(first + 1), static_cast<long long>(first));
  const __m128i two = _mm_set1_epi64x(2);
  std::size_t j = 0;
  for (; j + 4 <= m; j += 4, in += 96, xd += 12, nd += 12, sd += 4) {
    if (ahead) {
      // Integer addresses: the targets lie past size() (reserved, not yet elements); a prefetch
      // never faults. 96 + 48 + 32 output bytes per step: two lines, one, one (half of it redundant).
      constexpr std::size_t d = kOutputPrefetch;
      const auto ax = reinterpret_cast<std::uintptr_t>(xd) + 3 * sizeof(double) * d,
                 an = reinterpret_cast<std::uintptr_t>(nd) + 3 * sizeof(float) * d,
                 as = reinterpret_cast<std::uintptr_t>(sd) + sizeof(std::uint64_t) * d;
      __builtin_prefetch(reinterpret_cast<const void*>(ax), 1);
      __builtin_prefetch(reinterpret_cast<const void*>(ax + 64), 1);
      __builtin_prefetch(reinterpret_cast<const void*>(an), 1);
      __builtin_prefetch(reinterpret_cast<const void*>(as), 1);
    }
    const auto* f = reinterpret_cast<const float*>(in);
    const __m128 v0 = _mm_loadu_ps(f), v1 = _mm_loadu_ps(f + 4), v2 = _mm_loadu_ps(f + 8);    // records 0, 1
    const __m128 v3 = _mm_loadu_ps(f + 12), v4 = _mm_loadu_ps(f + 16), v5 = _mm_loadu_ps(f + 20);  // records 2, 3
    // v0 = x0 y0 z0 nx0 | v1 = ny0 nz0 x1 y1 | v2 = z1 nx1 ny1 nz1 (and v3..v5 likewise for 2, 3).
    const __m128 c0 = _mm_shuffle_ps(v0, _mm_shuffle_ps(v0, v1, _MM_SHUFFLE(2, 2, 2, 2)), _MM_SHUFFLE(2, 0, 1, 0));
    const __m128 c1 = _mm_shuffle_ps(_mm_shuffle_ps(v1, v2, _MM_SHUFFLE(0, 0, 3, 3)), v3, _MM_SHUFFLE(1, 0, 2, 0));
    const __m128 c2 = _mm_shuffle_ps(_mm_shuffle_ps(v3, v4, _MM_SHUFFLE(2, 2, 2, 2)),
                                     _mm_shuffle_ps(v4, v5, _MM_SHUFFLE(0, 0, 3, 3)), _MM_SHUFFLE(2, 0, 2, 0));
    const __m128 n0 = _mm_shuffle_ps(_mm_shuffle_ps(v0, v1, _MM_SHUFFLE(0, 0, 3, 3)),
                                     _mm_shuffle_ps(v1, v2, _MM_SHUFFLE(1, 1, 1, 1)), _MM_SHUFFLE(2, 0, 2, 0));
    const __m128 n1 = _mm_shuffle_ps(v2, _mm_shuffle_ps(v3, v4, _MM_SHUFFLE(0, 0, 3, 3)), _MM_SHUFFLE(2, 0, 3, 2));
    const __m128 n2 = _mm_shuffle_ps(_mm_shuffle_ps(v4, v5, _MM_SHUFFLE(1, 1, 1, 1)), v5, _MM_SHUFFLE(3, 2, 2, 0));
    // c0 = x0 y0 z0 x1 | c1 = y1 z1 x2 y2 | c2 = z2 x3 y3 z3; n0..n2 the normals in the same order.
    for (const __m128 c : {c0, c1, c2}) {
      const __m128i e = _mm_and_si128(_mm_castps_si128(c), exp);
      bad = _mm_or_si128(bad, _mm_cmpeq_epi32(e, exp));
    }
    _mm_storeu_pd(xd, _mm_cvtps_pd(c0));
    _mm_storeu_pd(xd + 2, _mm_cvtps_pd(_mm_movehl_ps(c0, c0)));
    _mm_storeu_pd(xd + 4, _mm_cvtps_pd(c1));
    _mm_storeu_pd(xd + 6, _mm_cvtps_pd(_mm_movehl_ps(c1, c1)));
    _mm_storeu_pd(xd + 8, _mm_cvtps_pd(c2));
    _mm_storeu_pd(xd + 10, _mm_cvtps_pd(_mm_movehl_ps(c2, c2)));
    _mm_storeu_ps(nd, n0);
    _mm_storeu_ps(nd + 4, n1);
    _mm_storeu_ps(nd + 8, n2);
    _mm_storeu_si128(reinterpret_cast<__m128i*>(sd), idx);
    idx = _mm_add_epi64(idx, two);
    _mm_storeu_si128(reinterpret_cast<__m128i*>(sd + 2), idx);
    idx = _mm_add_epi64(idx, two);
  }
  bool any_bad = _mm_movemask_epi8(bad) != 0;
  for (; j < m; ++j, in += 24, xd += 3, nd += 3, ++sd) {
    std::uint32_t u[6];
    std::memcpy(u, in, sizeof u);
    for (int d = 0; d < 3; ++d) {
      any_bad |= (u[d] & 0x7f800000u) == 0x7f800000u;
      xd[d] = static_cast<double>(std::bit_cast<float>(u[d]));
    }
    std::memcpy(nd, u + 3, 3 * sizeof(float));
    *sd = first + j;
  }
  return any_bad;
}
#endif

/// The tight loop: coordinates of type C at fixed offsets, optional float normals. The outputs grow
/// by one block of B points at a time and the block is decoded in place: resize() zero-fills only
/// those few KiB (L1-resident, overwritten at once), never the whole output, and no staging copy is
/// needed. The block is first decoded without a branch, stores unconditional and a non-finite test
/// OR-ed over the block; only a block holding a NaN/Inf coordinate (rare) is decoded again, this
/// time compacting the kept points and listing the dropped ones.
template <typename C, bool Normals, bool Swap>
void decode_fixed(const unsigned char* base, std::size_t n, std::size_t stride, const Offsets& o, ReadResult& r,
                  std::uint64_t first_index) {
  using U = std::conditional_t<sizeof(C) == 4, std::uint32_t, std::uint64_t>;
  // All exponent bits set: Inf or NaN, whatever the sign and payload (float -> double keeps it).
  constexpr U kExp = static_cast<U>(sizeof(C) == 4 ? 0x7f800000u : 0x7ff0000000000000u);
  constexpr std::size_t B = 512;
  // Locals, not o.x...: a store through sd (uint64_t) may alias a size_t, so the offsets would be
  // reloaded for every point.
  const std::size_t ox = o.x, oy = o.y, oz = o.z, onx = o.nx, ony = o.ny, onz = o.nz;
#if defined(__SSE2__)
  constexpr bool kCanSimd = std::is_same_v<C, float> && Normals && !Swap;
  const bool simd = kCanSimd && stride == 24 && ox == 0 && oy == 4 && oz == 8 && onx == 12 && ony == 16 && onz == 20;
#endif
  std::vector<double>& xyz = r.cloud.xyz;
  std::vector<float>& nrm = r.cloud.normals;
  std::vector<std::uint64_t>& src = r.source_index;
  for (std::size_t start = 0; start < n; start += B) {
    const std::size_t m = n - start < B ? n - start : B;
    const std::size_t k0 = src.size();
    xyz.resize(3 * (k0 + m));
    if constexpr (Normals) nrm.resize(3 * (k0 + m));
    src.resize(k0 + m);
    double* xd = xyz.data() + 3 * k0;
    float* nd = Normals ? nrm.data() + 3 * k0 : nullptr;
    std::uint64_t* sd = src.data() + k0;
    const unsigned char* blk = base + start * stride;
    const std::uint64_t first = first_index + start;
    bool any_bad = false;
#if defined(__SSE2__)
    if (simd) {
      const std::size_t reach = k0 + m + kOutputPrefetch;
      const bool ahead = reach <= src.capacity() && 3 * reach <= xyz.capacity() && 3 * reach <= nrm.capacity();
      any_bad = decode_xyzn_f32_sse2(blk, m, xd, nd, sd, first, ahead);
    } else
#endif
    {
      U bad = 0;
      for (std::size_t j = 0; j < m; ++j) {
        const unsigned char* p = blk + j * stride;
        const U ux = load<U>(p + ox, Swap), uy = load<U>(p + oy, Swap), uz = load<U>(p + oz, Swap);
        bad |= static_cast<U>((ux & kExp) == kExp) | static_cast<U>((uy & kExp) == kExp) |
               static_cast<U>((uz & kExp) == kExp);
        xd[3 * j] = static_cast<double>(std::bit_cast<C>(ux));
        xd[3 * j + 1] = static_cast<double>(std::bit_cast<C>(uy));
        xd[3 * j + 2] = static_cast<double>(std::bit_cast<C>(uz));
        if constexpr (Normals) {
          nd[3 * j] = load<float>(p + onx, Swap);
          nd[3 * j + 1] = load<float>(p + ony, Swap);
          nd[3 * j + 2] = load<float>(p + onz, Swap);
        }
        sd[j] = first + j;
      }
      any_bad = bad != 0;
    }
    if (!any_bad) [[likely]] continue;
    std::size_t k = 0;
    for (std::size_t j = 0; j < m; ++j) {
      const unsigned char* p = blk + j * stride;
      const double x = static_cast<double>(load<C>(p + ox, Swap));
      const double y = static_cast<double>(load<C>(p + oy, Swap));
      const double z = static_cast<double>(load<C>(p + oz, Swap));
      if (!(std::isfinite(x) && std::isfinite(y) && std::isfinite(z))) {
        r.non_finite.push_back(first + j);
        continue;
      }
      xd[3 * k] = x;
      xd[3 * k + 1] = y;
      xd[3 * k + 2] = z;
      if constexpr (Normals) {
        nd[3 * k] = load<float>(p + onx, Swap);
        nd[3 * k + 1] = load<float>(p + ony, Swap);
        nd[3 * k + 2] = load<float>(p + onz, Swap);
      }
      sd[k] = first + j;
      ++k;
    }
    xyz.resize(3 * (k0 + k));
    if constexpr (Normals) nrm.resize(3 * (k0 + k));
    src.resize(k0 + k);
  }
}

/// Layouts served by the tight loop: no lists, x/y/z all float or all double, normals float or absent.
struct FastLayout {
  bool ok = false;
  bool doubles = false;
  bool normals = false;
  Offsets o{};
};

FastLayout fast_layout(const Element& e, const VertexLayout& L) {
  FastLayout f;
  if (e.has_lists) return f;
  auto type = [&](int idx) { return e.props[static_cast<std::size_t>(idx)].type; };
  const PlyType tx = type(L.x);
  if (tx != type(L.y) || tx != type(L.z) || (tx != PlyType::f32 && tx != PlyType::f64)) return f;
  f.normals = L.nx >= 0;
  if (f.normals && (type(L.nx) != PlyType::f32 || type(L.ny) != PlyType::f32 || type(L.nz) != PlyType::f32)) return f;
  std::vector<std::size_t> off(e.props.size());
  std::size_t acc = 0;
  for (std::size_t k = 0; k < e.props.size(); ++k) {
    off[k] = acc;
    acc += type_size(e.props[k].type);
  }
  auto at = [&](int idx) { return idx < 0 ? std::size_t{0} : off[static_cast<std::size_t>(idx)]; };
  f.o = Offsets{at(L.x), at(L.y), at(L.z), at(L.nx), at(L.ny), at(L.nz)};
  f.doubles = tx == PlyType::f64;
  f.ok = true;
  return f;
}

void decode_fast(const FastLayout& f, bool swap, const unsigned char* base, std::size_t n, std::size_t stride,
                 ReadResult& r, std::uint64_t first_index) {
  const int sel = (f.doubles ? 4 : 0) + (f.normals ? 2 : 0) + (swap ? 1 : 0);
  switch (sel) {
    case 0: decode_fixed<float, false, false>(base, n, stride, f.o, r, first_index); break;
    case 1: decode_fixed<float, false, true>(base, n, stride, f.o, r, first_index); break;
    case 2: decode_fixed<float, true, false>(base, n, stride, f.o, r, first_index); break;
    case 3: decode_fixed<float, true, true>(base, n, stride, f.o, r, first_index); break;
    case 4: decode_fixed<double, false, false>(base, n, stride, f.o, r, first_index); break;
    case 5: decode_fixed<double, false, true>(base, n, stride, f.o, r, first_index); break;
    case 6: decode_fixed<double, true, false>(base, n, stride, f.o, r, first_index); break;
    default: decode_fixed<double, true, true>(base, n, stride, f.o, r, first_index); break;
  }
}

void decode_binary_vertices(const Element& e, const VertexLayout& L, const unsigned char* p, const BinaryBody& b,
                            ReadResult& r) {
  const std::size_t n = static_cast<std::size_t>(e.count);
  const bool normals = L.nx >= 0;
  for (int ex : L.extras) {
    const Property& pr = e.props[static_cast<std::size_t>(ex)];
    r.cloud.properties.push_back({pr.name, to_property_type(pr.type), {}});
    r.cloud.properties.back().values.resize(n);
  }
  std::size_t kept = 0;
  const FastLayout fast = fast_layout(e, L);
  if (fast.ok) {
    r.cloud.xyz.reserve(3 * n);
    if (normals) r.cloud.normals.reserve(3 * n);
    r.source_index.reserve(n);
    const std::size_t stride = e.fixed_size;
    decode_fast(fast, b.swap, p, n, stride, r, 0);
    kept = r.source_index.size();
    const std::uint64_t* src = r.source_index.data();
    std::vector<std::size_t> off(e.props.size());
    std::size_t acc = 0;
    for (std::size_t k = 0; k < e.props.size(); ++k) {
      off[k] = acc;
      acc += type_size(e.props[k].type);
    }
    // Extras are rare: a second, simple pass over the kept records.
    for (std::size_t j = 0; j < L.extras.size(); ++j) {
      const Property& pr = e.props[static_cast<std::size_t>(L.extras[j])];
      const std::size_t po = off[static_cast<std::size_t>(L.extras[j])];
      double* vals = r.cloud.properties[j].values.data();
      for (std::size_t k = 0; k < kept; ++k) vals[k] = load_as_double(p + src[k] * stride + po, pr.type, b.swap);
    }
  } else {
    // General layout: any scalar types, lists inside the vertex element.
    std::vector<int> role(e.props.size(), -1);  // 0..2 xyz, 3..5 normal, 6+j extra j
    role[static_cast<std::size_t>(L.x)] = 0;
    role[static_cast<std::size_t>(L.y)] = 1;
    role[static_cast<std::size_t>(L.z)] = 2;
    if (normals) {
      role[static_cast<std::size_t>(L.nx)] = 3;
      role[static_cast<std::size_t>(L.ny)] = 4;
      role[static_cast<std::size_t>(L.nz)] = 5;
    }
    for (std::size_t j = 0; j < L.extras.size(); ++j) role[static_cast<std::size_t>(L.extras[j])] = 6 + static_cast<int>(j);
    std::vector<double> vals(6 + L.extras.size());
    r.cloud.xyz.resize(3 * n);
    if (normals) r.cloud.normals.resize(3 * n);
    r.source_index.resize(n);
    for (std::size_t i = 0; i < n; ++i) {
      p = walk_record(e, i, p, b,
                      [&](std::size_t k, const unsigned char* q) {
                        if (role[k] >= 0) vals[static_cast<std::size_t>(role[k])] = load_as_double(q, e.props[k].type, b.swap);
                      },
                      [](std::size_t, std::uint64_t, const unsigned char*) {});
      if (!(std::isfinite(vals[0]) && std::isfinite(vals[1]) && std::isfinite(vals[2]))) {
        r.non_finite.push_back(i);
        continue;
      }
      for (int d = 0; d < 3; ++d) r.cloud.xyz[3 * kept + d] = vals[static_cast<std::size_t>(d)];
      if (normals)
        for (int d = 0; d < 3; ++d) r.cloud.normals[3 * kept + d] = static_cast<float>(vals[3 + static_cast<std::size_t>(d)]);
      for (std::size_t j = 0; j < L.extras.size(); ++j) r.cloud.properties[j].values[kept] = vals[6 + j];
      r.source_index[kept] = i;
      ++kept;
    }
  }
  r.cloud.xyz.resize(3 * kept);
  if (normals) r.cloud.normals.resize(3 * kept);
  r.source_index.resize(kept);
  for (auto& prop : r.cloud.properties) prop.values.resize(kept);
}

// ---------------------------------------------------------------------------------------------
// Ascii body: a token stream; line numbers continue from the header.

struct AsciiBody {
  const char* begin;
  const char* p;
  const char* end;
  std::uint64_t line;
  const std::string& name;

  /// Next whitespace-separated token; empty at end of file.
  std::string_view next() {
    while (p < end && (is_blank(*p) || *p == '\n')) {
      if (*p == '\n') ++line;
      ++p;
    }
    const char* b = p;
    while (p < end && !is_blank(*p) && *p != '\n') ++p;
    return {b, static_cast<std::size_t>(p - b)};
  }

  [[noreturn]] void expected(std::string_view what, const Property& pr, const Element& e, std::uint64_t index,
                             std::string_view tok) const {
    // At end of file after a final newline, name the last line rather than the empty one after it.
    const std::uint64_t at = tok.empty() && p == end && p > begin && p[-1] == '\n' ? line - 1 : line;
    fail(ErrorCode::parse, name + ": line " + std::to_string(at) + ": expected " + std::string(what) + " for property '" +
                               shown(pr.name) + "' of " + shown(e.name) + " " + std::to_string(index) + ", found " +
                               found_text(tok, tok.empty()));
  }

  double number(const Property& pr, const Element& e, std::uint64_t index) {
    const std::string_view t = next();
    double v;
    if (t.empty() || !parse_double(t, v)) expected("a number", pr, e, index, t);
    // A float property holds a float: round like the binary encoding would, so both agree bit for bit.
    if (pr.type == PlyType::f32 && !pr.is_list) v = static_cast<double>(static_cast<float>(v));
    return v;
  }

  std::uint64_t count(const Property& pr, const Element& e, std::uint64_t index) {
    const std::string_view t = next();
    std::uint64_t v;
    if (t.empty() || !parse_u64(t, v)) expected("a non-negative integer list count", pr, e, index, t);
    // Each item needs at least two bytes ("0 "): a larger count cannot be satisfied by this file.
    if (v > static_cast<std::uint64_t>(end - p) / 2 + 1)
      fail(ErrorCode::parse, name + ": line " + std::to_string(line) + ": list '" + shown(pr.name) + "' of " + shown(e.name) +
                                 " " + std::to_string(index) + " announces " + std::to_string(v) +
                                 " items, more than the rest of the file holds");
    return v;
  }

  /// Walks one record; on_scalar(k, value), on_list_item(k, item index, value).
  template <typename OnScalar, typename OnItem, typename OnListBegin>
  void record(const Element& e, std::uint64_t index, OnScalar&& on_scalar, OnListBegin&& on_list_begin, OnItem&& on_item) {
    for (std::size_t k = 0; k < e.props.size(); ++k) {
      const Property& pr = e.props[k];
      if (!pr.is_list) {
        on_scalar(k, number(pr, e, index));
        continue;
      }
      const std::uint64_t n = count(pr, e, index);
      on_list_begin(k, n);
      for (std::uint64_t j = 0; j < n; ++j) on_item(k, j, number(pr, e, index));
    }
  }

  void skip_element(const Element& e) {
    if (e.props.empty()) return;  // nothing to read, however large the count
    for (std::uint64_t i = 0; i < e.count; ++i)
      record(e, i, [](std::size_t, double) {}, [](std::size_t, std::uint64_t) {}, [](std::size_t, std::uint64_t, double) {});
  }

  void expect_end() {
    const std::string_view t = next();
    if (!t.empty())
      fail(ErrorCode::parse, name + ": line " + std::to_string(line) + ": unexpected data '" + shown(t) +
                                 "' after the last element (the header announces fewer elements than the file holds)");
  }
};

/// Ascii size sanity: every scalar needs at least 2 bytes ("0 "), so a count beyond that is a lie.
void check_ascii_size(const Header& h, std::size_t body_bytes, const std::string& name) {
  const std::string first_line = std::to_string(h.lines + 1);
  std::uint64_t need = 0;
  for (const Element& e : h.elements) {
    std::uint64_t per = 0, total = 0;
    per = e.props.size();  // a list needs at least its count token
    if (__builtin_mul_overflow(e.count, per, &total) || __builtin_add_overflow(need, total, &need) ||
        need > body_bytes / 2 + 1)
      fail(ErrorCode::parse, name + ": line " + first_line + ": file truncated: the header announces " + std::to_string(e.count) + " '" + shown(e.name) +
                                 "' elements, more than the " + std::to_string(body_bytes) + " bytes of data can hold");
  }
}

void ascii_vertices(AsciiBody& body, const Element& e, const VertexLayout& L, ReadResult& r) {
  const bool normals = L.nx >= 0;
  // Grow as we read, but reserve what the size check guarantees is plausible.
  r.cloud.xyz.reserve(3 * static_cast<std::size_t>(e.count));
  r.source_index.reserve(static_cast<std::size_t>(e.count));
  if (normals) r.cloud.normals.reserve(3 * static_cast<std::size_t>(e.count));
  std::vector<int> role(e.props.size(), -1);
  role[static_cast<std::size_t>(L.x)] = 0;
  role[static_cast<std::size_t>(L.y)] = 1;
  role[static_cast<std::size_t>(L.z)] = 2;
  if (normals) {
    role[static_cast<std::size_t>(L.nx)] = 3;
    role[static_cast<std::size_t>(L.ny)] = 4;
    role[static_cast<std::size_t>(L.nz)] = 5;
  }
  for (std::size_t j = 0; j < L.extras.size(); ++j) {
    role[static_cast<std::size_t>(L.extras[j])] = 6 + static_cast<int>(j);
    const Property& pr = e.props[static_cast<std::size_t>(L.extras[j])];
    r.cloud.properties.push_back({pr.name, to_property_type(pr.type), {}});
  }
  std::vector<double> vals(6 + L.extras.size());
  for (std::uint64_t i = 0; i < e.count; ++i) {
    body.record(
        e, i, [&](std::size_t k, double v) { if (role[k] >= 0) vals[static_cast<std::size_t>(role[k])] = v; },
        [](std::size_t, std::uint64_t) {}, [](std::size_t, std::uint64_t, double) {});
    if (!(std::isfinite(vals[0]) && std::isfinite(vals[1]) && std::isfinite(vals[2]))) {
      r.non_finite.push_back(i);
      continue;
    }
    r.cloud.xyz.insert(r.cloud.xyz.end(), {vals[0], vals[1], vals[2]});
    if (normals)
      r.cloud.normals.insert(r.cloud.normals.end(),
                             {static_cast<float>(vals[3]), static_cast<float>(vals[4]), static_cast<float>(vals[5])});
    for (std::size_t j = 0; j < L.extras.size(); ++j) r.cloud.properties[j].values.push_back(vals[6 + j]);
    r.source_index.push_back(i);
  }
}

const Element& vertex_element(const Header& h, const std::string& name, const ReadOptions& options) {
  const Element* v = find_element(h, "vertex");
  if (!v) fail(ErrorCode::parse, name + ": the header has no 'vertex' element");
  check_point_limit(name, v->count, options);
  return *v;
}

std::size_t count_faces(const Header& h) {
  std::size_t n = 0;
  for (const Element& e : h.elements)
    if (e.name == "face") n += static_cast<std::size_t>(e.count);
  return n;
}

/// The face list property: vertex_indices / vertex_index, else the first list.
int face_list(const Element& e, const std::string& name) {
  int first = -1;
  for (std::size_t k = 0; k < e.props.size(); ++k) {
    if (!e.props[k].is_list) continue;
    if (e.props[k].name == "vertex_indices" || e.props[k].name == "vertex_index") { first = static_cast<int>(k); break; }
    if (first < 0) first = static_cast<int>(k);
  }
  if (first < 0) fail(ErrorCode::parse, name + ": element 'face' has no list property (expected 'vertex_indices')");
  if (!is_integer(e.props[static_cast<std::size_t>(first)].type))
    fail(ErrorCode::parse, name + ": face list '" + shown(e.props[static_cast<std::size_t>(first)].name) +
                               "' must have an integer item type");
  return first;
}

}  // namespace

ReadResult read_ply_points(std::string_view bytes, const std::string& name, const ReadOptions& options) {
  const Header h = parse_header(bytes, name);
  const Element& ve = vertex_element(h, name, options);
  const VertexLayout L = vertex_layout(ve, name, true);
  ReadResult r;
  r.faces_skipped = count_faces(h);
  if (h.encoding == Encoding::ascii) {
    check_ascii_size(h, bytes.size() - h.body_offset, name);
    AsciiBody body{bytes.data() + h.body_offset, bytes.data() + h.body_offset, bytes.data() + bytes.size(), h.lines + 1, name};
    for (const Element& e : h.elements) {
      if (&e == &ve) ascii_vertices(body, e, L, r);
      else body.skip_element(e);
    }
    body.expect_end();
    return r;
  }
  const auto* base = reinterpret_cast<const unsigned char*>(bytes.data());
  const bool file_big = h.encoding == Encoding::big;
  const BinaryBody b{base + h.body_offset, base + bytes.size(), file_big != (std::endian::native == std::endian::big), name};
  check_binary_size(h, static_cast<std::uint64_t>(b.end - b.begin), name);
  const unsigned char* p = b.begin;
  for (const Element& e : h.elements) {
    if (&e == &ve) {
      if (!e.has_lists) require_fixed_records(e, p, b);
      decode_binary_vertices(e, L, p, b, r);
      // The vertex element was walked (lists) or has a fixed size checked above.
      if (e.has_lists) {
        p = skip_element(e, p, b);
      } else {
        p += e.count * e.fixed_size;
      }
    } else {
      p = skip_element(e, p, b);
    }
  }
  return r;
}

namespace {

/// pread of exactly n bytes at off; false at a premature end of file. Throws Error(io) on failure.
bool pread_all(int fd, unsigned char* buf, std::size_t n, std::uint64_t off, const std::string& path) {
  std::size_t done = 0;
  while (done < n) {
    const ssize_t r = ::pread(fd, buf + done, n - done, static_cast<off_t>(off + done));
    if (r < 0) {
      if (errno == EINTR) continue;
      fail(ErrorCode::io, path + ": read error: " + std::strerror(errno));
    }
    if (r == 0) return false;
    done += static_cast<std::size_t>(r);
  }
  return true;
}

}  // namespace

ReadResult read_ply_file(const std::string& path, const ReadOptions& options) {
  auto whole_file = [&] {
    const FileBytes bytes = read_file_bytes(path);
    return read_ply_points(bytes.view(), path, options);
  };
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) return whole_file();  // reports the open error
  struct Closer {
    int fd;
    ~Closer() { ::close(fd); }
  } closer{fd};
  struct stat st {};
  // Small or special files: the in-memory reader is as fast and simpler.
  if (::fstat(fd, &st) != 0 || !S_ISREG(st.st_mode) || st.st_size < (1 << 20)) return whole_file();
  const auto file_size = static_cast<std::uint64_t>(st.st_size);
  // The header, if it fits in the first 64 KiB.
  constexpr std::size_t kPrefix = 1 << 16;
  std::vector<unsigned char> prefix(kPrefix);
  if (!pread_all(fd, prefix.data(), kPrefix, 0, path)) return whole_file();
  const std::string_view pv(reinterpret_cast<const char*>(prefix.data()), kPrefix);
  if (pv.find("\nend_header") == std::string_view::npos) return whole_file();
  const Header h = parse_header(pv, path);
  if (h.encoding == Encoding::ascii || h.body_offset > kPrefix) return whole_file();
  const Element* ve = find_element(h, "vertex");
  if (!ve) return whole_file();
  std::uint64_t offset = h.body_offset;
  for (const Element& e : h.elements) {
    if (&e == ve) break;
    if (e.has_lists) return whole_file();
    offset += e.count * e.fixed_size;  // bounded by the size check below before it matters
  }
  const VertexLayout L = vertex_layout(*ve, path, true);
  const FastLayout fast = fast_layout(*ve, L);
  if (!fast.ok || !L.extras.empty()) return whole_file();
  // Streaming: the vertex records go through a cache-sized buffer instead of a file-sized one,
  // which saves writing (and later re-reading) the whole file in memory.
  check_point_limit(path, ve->count, options);
  check_binary_size(h, file_size - h.body_offset, path);
  const bool swap = (h.encoding == Encoding::big) != (std::endian::native == std::endian::big);
  ReadResult r;
  r.faces_skipped = count_faces(h);
  const std::size_t n = static_cast<std::size_t>(ve->count), stride = ve->fixed_size;
  r.cloud.xyz.reserve(3 * n);
  if (fast.normals) r.cloud.normals.reserve(3 * n);
  r.source_index.reserve(n);
  const std::size_t per_chunk = std::max<std::size_t>(1, (std::size_t{1} << 18) / stride);
  std::vector<unsigned char> buf(per_chunk * stride);
  for (std::size_t start = 0; start < n; start += per_chunk) {
    const std::size_t m = std::min(per_chunk, n - start);
    if (!pread_all(fd, buf.data(), m * stride, offset + start * stride, path))
      fail(ErrorCode::parse, path + ": vertex " + std::to_string(start) + ": file truncated while reading");
    decode_fast(fast, swap, buf.data(), m, stride, r, start);
  }
  offset += static_cast<std::uint64_t>(n) * stride;
  // Elements after the vertices: fixed-size ones are covered by the size check; lists are walked.
  bool lists_after = false;
  for (const Element* e = ve + 1; e != h.elements.data() + h.elements.size(); ++e) lists_after |= e->has_lists;
  if (lists_after) {
    const std::size_t rest = static_cast<std::size_t>(file_size - offset);
    std::vector<unsigned char> tail(rest + 1);
    if (!pread_all(fd, tail.data(), rest, offset, path))
      fail(ErrorCode::parse, path + ": file truncated while reading");
    const BinaryBody b{tail.data(), tail.data() + rest, swap, path};
    const unsigned char* q = b.begin;
    for (const Element* e = ve + 1; e != h.elements.data() + h.elements.size(); ++e) q = skip_element(*e, q, b);
  }
  return r;
}

TriangleMesh read_ply_mesh(std::string_view bytes, const std::string& name, const ReadOptions& options) {
  const Header h = parse_header(bytes, name);
  const Element& ve = vertex_element(h, name, options);
  const VertexLayout L = vertex_layout(ve, name, false);
  const Element* fe = find_element(h, "face");
  const int fl = fe ? face_list(*fe, name) : -1;
  TriangleMesh m;
  std::vector<index_t> poly;
  std::uint64_t nv = ve.count;
  auto add_index = [&](double v, const Element& e, std::uint64_t face, const std::string& where) {
    if (!(v >= 0 && v < static_cast<double>(nv) && v == std::floor(v))) {
      char buf[32];
      const auto res = std::to_chars(buf, buf + sizeof buf, v);
      fail(ErrorCode::parse, where + "vertex index " + std::string(buf, res.ptr) + " of " + shown(e.name) + " " +
                                 std::to_string(face) + " is not an index below the vertex count " + std::to_string(nv));
    }
    poly.push_back(static_cast<index_t>(v));
  };
  auto check_vertex = [&](std::uint64_t i, const std::string& where) {
    const double* q = m.vertices.data() + 3 * i;
    if (!(std::isfinite(q[0]) && std::isfinite(q[1]) && std::isfinite(q[2])))
      fail(ErrorCode::parse, where + "vertex " + std::to_string(i) + " has a non-finite coordinate");
  };
  if (h.encoding == Encoding::ascii) {
    check_ascii_size(h, bytes.size() - h.body_offset, name);
    AsciiBody body{bytes.data() + h.body_offset, bytes.data() + h.body_offset, bytes.data() + bytes.size(), h.lines + 1, name};
    for (const Element& e : h.elements) {
      if (&e == &ve) {
        m.vertices.resize(3 * static_cast<std::size_t>(e.count));
        for (std::uint64_t i = 0; i < e.count; ++i) {
          double* q = m.vertices.data() + 3 * i;
          body.record(
              e, i,
              [&](std::size_t k, double v) {
                const int kk = static_cast<int>(k);
                if (kk == L.x) q[0] = v; else if (kk == L.y) q[1] = v; else if (kk == L.z) q[2] = v;
              },
              [](std::size_t, std::uint64_t) {}, [](std::size_t, std::uint64_t, double) {});
          check_vertex(i, name + ": line " + std::to_string(body.line) + ": ");
        }
      } else if (&e == fe) {
        for (std::uint64_t i = 0; i < e.count; ++i) {
          poly.clear();
          body.record(
              e, i, [](std::size_t, double) {}, [](std::size_t, std::uint64_t) {},
              [&](std::size_t k, std::uint64_t, double v) {
                if (static_cast<int>(k) == fl) add_index(v, e, i, name + ": line " + std::to_string(body.line) + ": ");
              });
          fan_triangulate(poly, m.triangles);
        }
      } else {
        body.skip_element(e);
      }
    }
    body.expect_end();
    return m;
  }
  const auto* base = reinterpret_cast<const unsigned char*>(bytes.data());
  const bool file_big = h.encoding == Encoding::big;
  const BinaryBody b{base + h.body_offset, base + bytes.size(), file_big != (std::endian::native == std::endian::big), name};
  check_binary_size(h, static_cast<std::uint64_t>(b.end - b.begin), name);
  const unsigned char* p = b.begin;
  for (const Element& e : h.elements) {
    if (&e == &ve) {
      m.vertices.resize(3 * static_cast<std::size_t>(e.count));
      for (std::uint64_t i = 0; i < e.count; ++i) {
        double* q = m.vertices.data() + 3 * i;
        p = walk_record(
            e, i, p, b,
            [&](std::size_t k, const unsigned char* s) {
              const int kk = static_cast<int>(k);
              if (kk == L.x) q[0] = load_as_double(s, e.props[k].type, b.swap);
              else if (kk == L.y) q[1] = load_as_double(s, e.props[k].type, b.swap);
              else if (kk == L.z) q[2] = load_as_double(s, e.props[k].type, b.swap);
            },
            [](std::size_t, std::uint64_t, const unsigned char*) {});
        check_vertex(i, name + ": ");
      }
    } else if (&e == fe) {
      for (std::uint64_t i = 0; i < e.count; ++i) {
        poly.clear();
        p = walk_record(
            e, i, p, b, [](std::size_t, const unsigned char*) {},
            [&](std::size_t k, std::uint64_t n, const unsigned char* items) {
              if (static_cast<int>(k) != fl) return;
              const PlyType t = e.props[k].type;
              const std::size_t s = type_size(t);
              for (std::uint64_t j = 0; j < n; ++j) add_index(load_as_double(items + j * s, t, b.swap), e, i, name + ": ");
            });
        fan_triangulate(poly, m.triangles);
      }
    } else {
      p = skip_element(e, p, b);
    }
  }
  return m;
}

}  // namespace lfsrecon::detail
