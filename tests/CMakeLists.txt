# One GoogleTest executable per tests/test_<stage>.cpp, mirroring the library's stages.
find_package(GTest REQUIRED)
include(GoogleTest)

add_library(lfsrecon_test_helpers INTERFACE)
target_include_directories(lfsrecon_test_helpers INTERFACE ${CMAKE_CURRENT_SOURCE_DIR})

file(GLOB LFSRECON_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/test_*.cpp)
foreach(src ${LFSRECON_TEST_SOURCES})
  get_filename_component(name ${src} NAME_WE)
  add_executable(${name} ${src})
  lfsrecon_target_flags(${name})
  target_link_libraries(${name} PRIVATE lfsrecon::lfsrecon lfsrecon_test_helpers GTest::gtest GTest::gtest_main)
  target_compile_definitions(${name} PRIVATE
    LFSRECON_TEST_DATA_DIR="${CMAKE_CURRENT_SOURCE_DIR}/data"
    LFSRECON_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
    LFSRECON_CLI_PATH="$<$<TARGET_EXISTS:lfsrecon_cli>:$<TARGET_FILE:lfsrecon_cli>>")
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 600)
endforeach()
