// Truth JSON: see truth_file.hpp.
#include "truth_file.hpp"

#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>

#include "lfsrecon/core/error.hpp"
#include "lfsrecon/io/atomic_file.hpp"

namespace lfsrecon::cli {

void write_truth_file(const std::string& path, const SurfaceSample& s, const std::string& sampling, std::uint64_t seed,
                      double noise, double outliers) {
  nlohmann::json j;
  j["shape"] = std::string(shape_name(s.shape.shape));
  j["a"] = s.shape.a;
  j["b"] = s.shape.b;
  j["c"] = s.shape.c;
  j["euler_characteristic"] = s.facts.euler_characteristic;
  j["boundary_loops"] = s.facts.boundary_loops;
  j["components"] = s.facts.components;
  j["orientable"] = s.facts.orientable;
  j["area"] = s.facts.area;
  j["points"] = s.cloud.size();
  j["spacing"] = s.spacing;
  j["poisson_radius"] = s.poisson_radius;
  j["sampling"] = sampling;
  j["seed"] = seed;
  j["noise"] = noise;
  j["outliers"] = outliers;
  const std::string text = j.dump(2) + "\n";
  write_file_atomically(path, [&](AtomicFileWriter& out) { out.write(text); });
}

ShapeParams read_truth_shape(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw Error(ErrorCode::io, path + ": cannot open the truth file");
  std::stringstream buffer;
  buffer << in.rdbuf();
  nlohmann::json j = nlohmann::json::parse(buffer.str(), nullptr, /*allow_exceptions=*/false);
  if (j.is_discarded() || !j.is_object()) throw Error(ErrorCode::parse, path + ": not a JSON object (expected a truth file from 'lfsrecon sample --truth')");
  for (const char* key : {"shape", "a", "b", "c"})
    if (!j.contains(key)) throw Error(ErrorCode::parse, path + ": missing key '" + key + "'");
  if (!j["shape"].is_string()) throw Error(ErrorCode::parse, path + ": key 'shape' must be a string");
  for (const char* key : {"a", "b", "c"})
    if (!j[key].is_number()) throw Error(ErrorCode::parse, path + ": key '" + key + "' must be a number");
  ShapeParams p{shape_from_name(j["shape"].get<std::string>()), j["a"].get<double>(), j["b"].get<double>(), j["c"].get<double>()};
  return normalized(p);
}

}  // namespace lfsrecon::cli
