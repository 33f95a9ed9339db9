// Links against the installed lfsrecon and runs all-kNN on a small lattice of the caller's floats.
#include <lfsrecon/lfsrecon.hpp>

#include <cstdio>
#include <vector>

int main() {
  std::vector<float> xyz;
  for (int i = 0; i < 10; ++i)
    for (int j = 0; j < 10; ++j) xyz.insert(xyz.end(), {float(i), float(j), 0.0f});
  const lfsrecon::PointView view(xyz.data(), xyz.size() / 3);
  lfsrecon::KnnOptions options;
  options.k = 4;
  const lfsrecon::KnnResult knn = lfsrecon::all_knn(view, options);
  // An interior lattice point has its 4 axis neighbours at squared distance 1.
  const auto d = knn.distances2(55);
  const bool ok = knn.size() == 100 && d[0] == 1.0 && d[3] == 1.0;
  std::printf("lfsrecon %s consumer: %s\n", std::string(lfsrecon::version()).c_str(), ok ? "ok" : "WRONG");
  return ok ? 0 : 1;
}
