// libFuzzer target: the XYZ point-cloud reader on arbitrary bytes (only lfsrecon::Error may escape).
#include "fuzz_common.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  lfsrecon_fuzz::run(data, size, lfsrecon::PointCloudFormat::xyz, false);
  return 0;
}
