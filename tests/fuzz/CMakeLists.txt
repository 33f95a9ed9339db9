# libFuzzer targets for the io readers (clang only). Each target links its own copy of the io sources
# compiled with -fsanitize=fuzzer-no-link,address,undefined, so the regular library keeps its flags.
# Two ways in:
#   * standalone (what tests/fuzz/run_fuzzers.sh does): cmake -S tests/fuzz -B build-fuzz
#       -DCMAKE_CXX_COMPILER=clang++
#   * from the top level: add_subdirectory(tests/fuzz) under LFSRECON_BUILD_FUZZERS (needs clang++ as
#     the project's compiler).
cmake_minimum_required(VERSION 3.25)
if(CMAKE_CURRENT_SOURCE_DIR STREQUAL CMAKE_SOURCE_DIR)
  project(lfsrecon_fuzz LANGUAGES CXX)
  find_package(Eigen3 3.4 REQUIRED NO_MODULE)
  get_filename_component(LFSRECON_FUZZ_ROOT ${CMAKE_CURRENT_SOURCE_DIR}/../.. ABSOLUTE)
else()
  set(LFSRECON_FUZZ_ROOT ${PROJECT_SOURCE_DIR})
endif()
if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  message(FATAL_ERROR "lfsrecon fuzzers need clang++ (libFuzzer); configure with -DCMAKE_CXX_COMPILER=clang++")
endif()

set(LFSRECON_FUZZ_SAN address,undefined)
file(GLOB LFSRECON_FUZZ_IO_SOURCES CONFIGURE_DEPENDS ${LFSRECON_FUZZ_ROOT}/lib/src/io/*.cpp)
add_library(lfsrecon_io_fuzz STATIC ${LFSRECON_FUZZ_IO_SOURCES})
target_include_directories(lfsrecon_io_fuzz PUBLIC ${LFSRECON_FUZZ_ROOT}/lib/include)
target_link_libraries(lfsrecon_io_fuzz PUBLIC Eigen3::Eigen)
target_compile_features(lfsrecon_io_fuzz PUBLIC cxx_std_20)
target_compile_options(lfsrecon_io_fuzz PRIVATE -Wall -Wextra -g -fno-omit-frame-pointer
                       -fsanitize=fuzzer-no-link,${LFSRECON_FUZZ_SAN} -fno-sanitize-recover=all)

foreach(fmt ply xyz off obj)
  add_executable(fuzz_read_${fmt} ${CMAKE_CURRENT_SOURCE_DIR}/fuzz_read_${fmt}.cpp)
  target_link_libraries(fuzz_read_${fmt} PRIVATE lfsrecon_io_fuzz)
  target_compile_options(fuzz_read_${fmt} PRIVATE -g -fno-omit-frame-pointer -fsanitize=fuzzer,${LFSRECON_FUZZ_SAN}
                         -fno-sanitize-recover=all)
  target_link_options(fuzz_read_${fmt} PRIVATE -fsanitize=fuzzer,${LFSRECON_FUZZ_SAN})
endforeach()
