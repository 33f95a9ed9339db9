cmake_minimum_required(VERSION 3.25)
project(lfsrecon VERSION 0.1.0 LANGUAGES CXX
        DESCRIPTION "Surface reconstruction with boundary from local feature size estimates")

# Defaults only when we are the top-level project: never override an embedding project's choices.
if(PROJECT_IS_TOP_LEVEL AND NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(LFSRECON_BUILD_TESTS "Build the GoogleTest suite" ${PROJECT_IS_TOP_LEVEL})
option(LFSRECON_BUILD_BENCH "Build the Google Benchmark suite" ${PROJECT_IS_TOP_LEVEL})
option(LFSRECON_BUILD_TOOLS "Build the lfsrecon command-line tool" ${PROJECT_IS_TOP_LEVEL})
option(LFSRECON_BUILD_FUZZERS "Build libFuzzer targets (needs clang)" OFF)
set(LFSRECON_SANITIZE "" CACHE STRING "Sanitizers for all our targets, e.g. address,undefined or thread")

include(GNUInstallDirs)
list(APPEND CMAKE_MODULE_PATH ${PROJECT_SOURCE_DIR}/cmake)
include(lfsrecon_flags)

find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(TBB REQUIRED)
find_package(nanoflann REQUIRED)

add_subdirectory(lib)
if(LFSRECON_BUILD_TOOLS)
  add_subdirectory(tools)
endif()
if(LFSRECON_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(LFSRECON_BUILD_BENCH)
  add_subdirectory(bench)
endif()
if(LFSRECON_BUILD_FUZZERS)
  add_subdirectory(tests/fuzz)
endif()

message(STATUS "lfsrecon ${PROJECT_VERSION}: build type ${CMAKE_BUILD_TYPE}, tests=${LFSRECON_BUILD_TESTS} "
               "bench=${LFSRECON_BUILD_BENCH} tools=${LFSRECON_BUILD_TOOLS} sanitize='${LFSRECON_SANITIZE}'")
