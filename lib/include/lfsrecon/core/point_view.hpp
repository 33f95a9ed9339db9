// A non-owning view over the caller's points: float or double, xyz interleaved or with any byte
// stride (so a struct-of-points array or an Eigen row-major n x 3 matrix is read in place).
// Nothing is copied; the caller keeps the memory alive while the view is used.
#pragma once
#include <Eigen/Core>
#include <cstddef>
#include <cstring>

#include "lfsrecon/core/error.hpp"

namespace lfsrecon {

enum class ScalarType : unsigned char { f32, f64 };

class PointView {
 public:
  PointView() = default;

  /// `stride_bytes` is the distance between consecutive points; 0 means tightly packed xyz.
  /// Throws Error(invalid_argument) when data is null with count > 0, or the stride is smaller
  /// than one xyz triple.
  PointView(const float* xyz, std::size_t count, std::size_t stride_bytes = 0)
      : PointView(xyz, count, stride_bytes, ScalarType::f32) {}
  PointView(const double* xyz, std::size_t count, std::size_t stride_bytes = 0)
      : PointView(xyz, count, stride_bytes, ScalarType::f64) {}

  /// From a row-major Eigen n x 3 matrix (or any Map over contiguous rows).
  template <typename Scalar>
  static PointView from_rows(const Eigen::Ref<const Eigen::Matrix<Scalar, Eigen::Dynamic, 3, Eigen::RowMajor>>& m) {
    return PointView(m.data(), static_cast<std::size_t>(m.rows()), static_cast<std::size_t>(m.outerStride()) * sizeof(Scalar));
  }

  [[nodiscard]] std::size_t size() const noexcept { return count_; }
  [[nodiscard]] bool empty() const noexcept { return count_ == 0; }
  [[nodiscard]] ScalarType scalar_type() const noexcept { return type_; }
  [[nodiscard]] std::size_t stride_bytes() const noexcept { return stride_; }
  [[nodiscard]] const void* data() const noexcept { return base_; }

  /// Coordinate d (0..2) of point i, widened to double (exact for float input).
  [[nodiscard]] double coord(std::size_t i, int d) const noexcept {
    const unsigned char* p = base_ + i * stride_;
    if (type_ == ScalarType::f32) {
      float v;
      std::memcpy(&v, p + static_cast<std::size_t>(d) * sizeof(float), sizeof v);
      return static_cast<double>(v);
    }
    double v;
    std::memcpy(&v, p + static_cast<std::size_t>(d) * sizeof(double), sizeof v);
    return v;
  }

  [[nodiscard]] Eigen::Vector3d point(std::size_t i) const noexcept {
    return {coord(i, 0), coord(i, 1), coord(i, 2)};
  }

 private:
  PointView(const void* data, std::size_t count, std::size_t stride, ScalarType type)
      : base_(static_cast<const unsigned char*>(data)), count_(count), type_(type) {
    const std::size_t scalar = type == ScalarType::f32 ? sizeof(float) : sizeof(double);
    stride_ = stride == 0 ? 3 * scalar : stride;
    if (count > 0 && data == nullptr) throw Error(ErrorCode::invalid_argument, "PointView: null data with a non-zero point count");
    if (stride_ < 3 * scalar) throw Error(ErrorCode::invalid_argument, "PointView: stride smaller than one xyz triple");
  }

  const unsigned char* base_ = nullptr;
  std::size_t count_ = 0;
  std::size_t stride_ = 3 * sizeof(double);
  ScalarType type_ = ScalarType::f64;
};

}  // namespace lfsrecon
