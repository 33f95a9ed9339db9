// Umbrella header: the whole public API of lfsrecon.
#pragma once
#include "lfsrecon/core/error.hpp"
#include "lfsrecon/core/parallel.hpp"
#include "lfsrecon/core/point_cloud.hpp"
#include "lfsrecon/core/point_view.hpp"
#include "lfsrecon/core/types.hpp"
#include "lfsrecon/io/point_cloud_io.hpp"
#include "lfsrecon/knn/knn.hpp"
