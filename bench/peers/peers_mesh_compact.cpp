// Drops the vertices no triangle references from a mesh file and writes the rest (order kept),
// so that `lfsrecon eval --points` counts only the points a mesh really uses: lfsrecon's own
// output keeps every input point as a vertex, the peers write referenced points only.
// Usage: peers_mesh_compact IN.(ply|off|obj) OUT.(ply|off|obj); prints
// {"vertices_in":..,"vertices_out":..,"triangles":..}. O(V + F), one thread.
#include <iostream>
#include <vector>

#include "lfsrecon/core/point_cloud.hpp"
#include "lfsrecon/core/types.hpp"
#include "lfsrecon/io/point_cloud_io.hpp"

int main(int argc, char** argv) {
  if (argc != 3) {
    std::cerr << "peers_mesh_compact: error: usage: peers_mesh_compact IN OUT\n";
    return 1;
  }
  try {
    const lfsrecon::TriangleMesh in = lfsrecon::read_mesh(argv[1]);
    lfsrecon::TriangleMesh out;
    std::vector<lfsrecon::index_t> remap(in.vertex_count(), lfsrecon::invalid_index);
    std::vector<unsigned char> used(in.vertex_count(), 0);
    for (lfsrecon::index_t v : in.triangles) used[v] = 1;
    for (std::size_t v = 0; v < in.vertex_count(); ++v) {
      if (!used[v]) continue;
      remap[v] = static_cast<lfsrecon::index_t>(out.vertex_count());
      for (int c = 0; c < 3; ++c) out.vertices.push_back(in.vertices[3 * v + static_cast<std::size_t>(c)]);
    }
    out.triangles.reserve(in.triangles.size());
    for (lfsrecon::index_t v : in.triangles) out.triangles.push_back(remap[v]);
    lfsrecon::write_mesh(argv[2], out);
    std::cout << "{\"vertices_in\":" << in.vertex_count() << ",\"vertices_out\":" << out.vertex_count()
              << ",\"triangles\":" << out.triangle_count() << "}" << std::endl;
    return 0;
  } catch (const std::exception& e) {
    std::cerr << "peers_mesh_compact: error: " << e.what() << "\n";
    return 1;
  }
}
