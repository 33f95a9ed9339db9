// lfsrecon knn INPUT -k K -o OUT [--method wspd|kdtree]
// OUT ending in .txt: one line per input element (file order) with its k neighbour indices
// (0-based element indices of the input file), nearest first; an empty line for an element dropped
// for non-finite coordinates. Any other extension: the binary layout below (little endian):
//   8 bytes  magic "LFSRKNN1"
//   u64      n   (input elements, dropped ones included)
//   u32      k
//   u32      reserved (0)
//   n*k u32  neighbour element indices, row by row (0xFFFFFFFF: none / dropped element)
//   n*k f64  squared distances matching the indices (+inf where there is none)
#include <cmath>
#include <cstring>
#include <limits>

#include "cli_common.hpp"
#include "lfsrecon/core/error.hpp"
#include "lfsrecon/io/atomic_file.hpp"
#include "lfsrecon/knn/knn.hpp"

namespace lfsrecon::cli {
namespace {

struct KnnArgs {
  SharedOptions shared;
  std::string input, output;
  std::size_t k = 16;
  std::string method = "wspd";
};

bool ends_with(const std::string& s, const std::string& suffix) {
  return s.size() >= suffix.size() && s.compare(s.size() - suffix.size(), suffix.size(), suffix) == 0;
}

void write_knn(const std::string& path, const KnnResult& knn, const ReadResult& input) {
  const std::uint64_t n_elements = input.source_index.size() + input.non_finite.size();
  // Element-indexed rows: map kept-point indices back to the file's element indices.
  std::vector<std::int64_t> row_of_element(n_elements, -1);
  for (std::size_t i = 0; i < input.source_index.size(); ++i) row_of_element[input.source_index[i]] = static_cast<std::int64_t>(i);
  const std::size_t k = knn.k;
  write_file_atomically(path, [&](AtomicFileWriter& out) {
    if (ends_with(path, ".txt")) {
      std::string line;
      for (std::uint64_t e = 0; e < n_elements; ++e) {
        line.clear();
        if (row_of_element[e] >= 0) {
          const auto nb = knn.neighbours(static_cast<std::size_t>(row_of_element[e]));
          for (std::size_t j = 0; j < k; ++j) {
            if (nb[j] == invalid_index) break;
            if (j) line += ' ';
            line += std::to_string(input.source_index[nb[j]]);
          }
        }
        line += '\n';
        out.write(line.data(), line.size());
      }
      return;
    }
    char header[24] = {'L', 'F', 'S', 'R', 'K', 'N', 'N', '1'};
    const std::uint32_t k32 = static_cast<std::uint32_t>(k), reserved = 0;
    std::memcpy(header + 8, &n_elements, 8);
    std::memcpy(header + 16, &k32, 4);
    std::memcpy(header + 20, &reserved, 4);
    out.write(header, sizeof header);
    std::vector<std::uint32_t> idx(k);
    for (std::uint64_t e = 0; e < n_elements; ++e) {
      std::fill(idx.begin(), idx.end(), invalid_index);
      if (row_of_element[e] >= 0) {
        const auto nb = knn.neighbours(static_cast<std::size_t>(row_of_element[e]));
        for (std::size_t j = 0; j < k; ++j)
          idx[j] = nb[j] == invalid_index ? invalid_index : static_cast<std::uint32_t>(input.source_index[nb[j]]);
      }
      out.write(idx.data(), k * sizeof(std::uint32_t));
    }
    std::vector<double> d(k);
    for (std::uint64_t e = 0; e < n_elements; ++e) {
      std::fill(d.begin(), d.end(), std::numeric_limits<double>::infinity());
      if (row_of_element[e] >= 0) {
        const auto dd = knn.distances2(static_cast<std::size_t>(row_of_element[e]));
        std::copy(dd.begin(), dd.end(), d.begin());
      }
      out.write(d.data(), k * sizeof(double));
    }
  });
}

}  // namespace

Subcommand register_knn(CLI::App& app) {
  auto args = std::make_shared<KnnArgs>();
  CLI::App* sub = app.add_subcommand("knn", "Exact k nearest neighbours of every input point");
  sub->add_option("INPUT", args->input, "Input point cloud (.ply .xyz .txt .pts .pwn .off .obj)")->required();
  sub->add_option("-k", args->k, "Neighbours per point")->check(CLI::Range(std::size_t{1}, std::size_t{1024}));
  sub->add_option("-o,--output", args->output,
                  "Output: .txt = text lines of 0-based neighbour indices, else binary (layout in the README)")
      ->required();
  sub->add_option("--method", args->method, "wspd (well-separated pair decomposition) or kdtree (nanoflann)")
      ->check(CLI::IsMember({"wspd", "kdtree"}));
  add_shared_options(*sub, args->shared);
  return {sub, [args] {
            return run_command("knn", args->shared, [&](RunReport& report) {
              check_writable(args->output);
              ReadResult input = report.stage("read", [&] { return read_point_cloud(args->input); });
              report.set_input_diagnostics(args->input, input);
              KnnOptions options;
              options.k = args->k;
              options.method = args->method == "kdtree" ? KnnMethod::kdtree : KnnMethod::wspd;
              KnnResult knn = report.stage("knn", [&] { return all_knn(input.cloud.view(), options); });
              report.fields()["k"] = args->k;
              report.fields()["method"] = args->method;
              report.stage("write", [&] { write_knn(args->output, knn, input); });
              double mean_nn = 0;
              std::size_t counted = 0;
              for (std::size_t i = 0; i < knn.size(); ++i) {
                const double d2 = knn.distances2(i)[0];
                if (std::isfinite(d2)) { mean_nn += std::sqrt(d2); ++counted; }
              }
              mean_nn = counted ? mean_nn / static_cast<double>(counted) : 0.0;
              report.fields()["mean_nn_distance"] = mean_nn;
              info(args->shared, "knn: " + std::to_string(input.cloud.size()) + " points, k = " + std::to_string(args->k) +
                                     ", mean nearest-neighbour distance " + std::to_string(mean_nn) + ", written to " + args->output);
            });
          }};
}

}  // namespace lfsrecon::cli
