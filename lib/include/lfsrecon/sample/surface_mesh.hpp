// Fine reference triangulations of the analytic test surfaces: a parameter grid with the correct
// identifications (sphere/ellipsoid: latitude-longitude rings closed by one vertex per pole; torus:
// doubly periodic grid; disk/saddle: rings around one centre vertex; annulus/cylinder: periodic
// strips with two boundary loops; hemisphere: rings from the pole to the equator; Möbius strip:
// periodic in phi with the twist, vertex (s, 2 pi) = (-s, 0)). The result is a valid 2-manifold
// mesh (with boundary where the shape has one), without duplicate vertices at seams, with the
// shape's Euler characteristic, boundary loop count and orientability; triangles are oriented
// along the shape's normal (consistently, except across the Möbius seam where no consistent
// orientation exists). Vertices lie exactly on the surface. O(resolution^2), pure, thread-safe.
#pragma once
#include "lfsrecon/core/point_cloud.hpp"
#include "lfsrecon/sample/surface.hpp"

namespace lfsrecon {

/// `resolution` (>= 3) is the number of grid steps across the shorter parameter direction (polar
/// angle, radius, tube angle, height, strip width); the periodic direction gets a step of similar
/// length. Throws Error(invalid_argument) for resolution < 3 or more than 2^31 vertices.
TriangleMesh triangulate_surface(const ShapeParams& shape, int resolution);

}  // namespace lfsrecon
